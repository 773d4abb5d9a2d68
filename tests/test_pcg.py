"""The compiled Jacobi CG (harness.isph.pcg.jacobi_cg) is scipy's cg with the diagonal
preconditioner, to round-off, on the PPE systems the solver hands over below
AMG_MIN unknowns: wall-bounded (non-singular) and with the walls solved in the
PPE (a null vector on part of the rows)."""
import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import cg

from harness.cases.cavity import CavityCase, cavity_layout
from harness.cases.isph_common import config_for, initial_state
from harness.isph import Solver, ppe
from harness.isph.pcg import jacobi_cg
from conftest import last_ppe_system


def _cavity_system(wall_pressure, n=20, steps=20):
    pos, vel, wall = cavity_layout(n)
    case = CavityCase(model="VISC-01", n=n, re=100.0, wall_pressure=wall_pressure)
    s = Solver(config_for(case, nu=0.01, u_ref=1.0), initial_state(pos, vel, wall),
               domain=(np.zeros(2), np.ones(2)), series_every=10**9)
    return last_ppe_system(s, steps)


def _scipy_cg(a, b, m, x0, rtol, atol, null, maxiter):
    """scipy's cg with the preconditioner m, projected off the null vector where
    there is one: (x, info, iterations)."""
    if null is not None:
        m = ppe._off_null(m, null)
    count = [0]
    x, info = cg(a, b, x0=x0, rtol=rtol, atol=atol, M=m, maxiter=maxiter,
                 callback=lambda _: count.__setitem__(0, count[0] + 1))
    return x, info, count[0]


def _scipy_jacobi(a, b, x0, rtol, atol, null=None, maxiter=None):
    """scipy's cg with the preconditioner the solver used before the compiled loop
    (the diagonal)."""
    return _scipy_cg(a, b, sp.diags(1.0 / a.diagonal()), x0, rtol, atol, null, maxiter)


def test_equals_scipy_cg_on_a_wall_bounded_cavity_ppe():
    """Adami's walls: the matrix is non-singular; from the solver's warm start."""
    c = _cavity_system("adami")
    a, rhs, x0 = c["a"], c["rhs"], c["x0"]
    assert a.shape[0] < ppe.AMG_MIN and c["singular"] is False
    ours, info, its = jacobi_cg(a, rhs, x0, rtol=1e-8)
    ref, ref_info, ref_its = _scipy_jacobi(a, rhs, x0, 1e-8, 0.0)
    assert info == ref_info == 0 and its == ref_its and its > 5
    # the same recurrence: only the dot products' summation order differs
    # (measured 2e-16)
    assert x0.any() and np.abs(ours - ref).max() <= 1e-11 * np.abs(ref).max()
    assert np.linalg.norm(rhs - a @ ours) <= 1e-8 * np.linalg.norm(rhs)


def test_equals_scipy_cg_with_a_null_vector_on_part_of_the_rows():
    """Walls solved in the PPE: A 1 = 0 on the coupled rows.  PressureSolver's
    answer (compiled loop) against the same construction on scipy's cg."""
    c = _cavity_system("ppe", steps=30)
    a, rhs, x0, null, absorb = c["a"], c["rhs"], c["x0"], c["singular"], c["absorb"]
    assert isinstance(null, np.ndarray) and (~null).any() and a.shape[0] < ppe.AMG_MIN
    solver = ppe.PressureSolver(rtol=1e-8)
    ours, ok = solver.solve(a, rhs, x0, 0, singular=null, absorb=absorb)
    # scipy: the same compatible, shifted system and the correction from x0
    shifted, b = ppe.compatible_system(a, rhs, null, absorb)
    r0 = b - shifted @ x0
    r0[null] -= r0[null].mean()
    dx, info, its = _scipy_jacobi(shifted, r0, None, 0.0, 1e-8 * np.linalg.norm(b), null)
    ref = x0 + dx
    ref[null] -= ref[null].mean()
    assert ok and info == 0 and solver.last_iterations == its and its > 5
    # measured 6e-12: round-off along 76 iterations of a nearly singular system
    assert np.abs(ours - ref).max() <= 1e-10 * np.abs(ref).max()


def test_the_null_projection_is_scipys_and_changes_the_iterates():
    """The projection itself: on a system whose right-hand side has a part along the
    null vector e (1 on the first block, 0 on the second), the first iterates of
    the compiled loop with null = mask equal scipy's cg with the projected diagonal
    preconditioner, and differ from those without the projection (so the
    comparison can tell).  Left alone, the part along e (eigenvalue eps) is what
    the projection keeps out of z."""
    rng = np.random.default_rng(7)
    m = 40
    t = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(m, m)).tolil()
    t[0, 0] = t[m - 1, m - 1] = 1.0            # Neumann ends: t 1 = 0
    t = sp.csr_matrix(t) @ sp.diags(rng.uniform(1.0, 2.0, m))
    t = 0.5 * (t + t.T)                         # symmetric, still t 1 = 0 (columns scaled)
    t = t - sp.diags(np.asarray(t.sum(axis=1)).ravel())
    a = sp.block_diag([t, sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(m, m))]).tocsr()
    a = a + sp.identity(2 * m, format="csr") * (1e-10 * a.diagonal().mean())
    null = np.r_[np.ones(m, bool), np.zeros(m, bool)]
    assert np.abs(a @ null.astype(float)).max() < 1e-9
    b = rng.standard_normal(2 * m) + 3.0 * null
    for k in (1, 3, 6):
        ours, info, its = jacobi_cg(a, b, rtol=1e-14, maxiter=k, null=null)
        ref, ref_info, ref_its = _scipy_jacobi(a, b, None, 1e-14, 0.0, null, maxiter=k)
        plain, _, _ = _scipy_jacobi(a, b, None, 1e-14, 0.0, None, maxiter=k)
        assert its == ref_its == k and info == ref_info == k
        assert np.abs(ours - ref).max() <= 1e-12 * np.abs(ref).max()
        assert np.abs(ours - plain).max() > 1e-3 * np.abs(plain).max()


def test_mismatched_shapes_are_refused_not_read_out_of_bounds():
    a = sp.identity(6, format="csr")
    with pytest.raises(ValueError, match="do not match"):
        jacobi_cg(a, np.ones(6), np.zeros(4))
    with pytest.raises(ValueError, match="bool mask"):
        jacobi_cg(a, np.ones(6), null=np.array([0, 1]))


def test_stops_at_maxiter_with_scipys_info_and_returns_zero_for_a_zero_source():
    a = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(50, 50), format="csr")
    b = np.random.default_rng(3).standard_normal(50)
    x, info, its = jacobi_cg(a, b, rtol=1e-14, maxiter=4)
    assert info == 4 and its == 4
    y, ref_info = cg(a, b, rtol=1e-14, maxiter=4, M=sp.diags(1.0 / a.diagonal()))
    assert ref_info == 4 and np.abs(x - y).max() <= 1e-12 * np.abs(y).max()
    z, info, its = jacobi_cg(a, np.zeros(50), rtol=1e-8)
    assert info == 0 and its == 0 and not z.any()


def test_solves_a_3d_laplacian_to_the_tolerance():
    """Not only the 2D systems: the 7-point Laplacian on 10^3 with Dirichlet walls
    (SPD, condition ~ 50), against a direct solve."""
    n = 10
    t = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(n, n))
    eye = sp.identity(n)
    a = (sp.kron(sp.kron(t, eye), eye) + sp.kron(sp.kron(eye, t), eye)
         + sp.kron(sp.kron(eye, eye), t)).tocsr()
    b = np.random.default_rng(5).standard_normal(n**3)
    x, info, its = jacobi_cg(a, b, rtol=1e-10)
    exact = sp.linalg.spsolve(a.tocsc(), b)
    assert info == 0 and 10 < its < 200
    assert np.abs(x - exact).max() <= 1e-8 * np.abs(exact).max()


@pytest.mark.parametrize("n", [12, 20])
def test_a_periodic_run_below_amg_min_solves_every_step_to_the_tolerance(n, ppe_solves):
    """Taylor-Green (periodic: A 1 = 0 on every row) through the compiled loop: every
    step's PPE iterates and meets rtol = 1e-8 (the recorded residual is the true one,
    |rhs - A x| / |rhs|, not CG's recurrence; 1e-7 leaves room for their drift)."""
    from harness.cases.taylor_green import TaylorGreenCase

    r = TaylorGreenCase(model="VISC-03", n=n, t_end=0.05).run()
    assert n * n < ppe.AMG_MIN and len(ppe_solves) >= r["steps"] and min(ppe_solves) > 0
    assert r["ppe_residual_max"] <= 1e-7


def _scipy_amg(a, b, ml, x0, rtol, atol, null=None, maxiter=None):
    """scipy's cg with the same V-cycle as a LinearOperator (multigrid.VCycle, itself
    checked against pyamg's own cycle in tests/test_isph.py)."""
    from harness.isph.multigrid import VCycle

    return _scipy_cg(a, b, VCycle(ml, fine=a), x0, rtol, atol, null, maxiter)


def test_amg_cg_is_scipys_cg_with_the_v_cycle_on_a_cavity_ppe_above_amg_min():
    """The compiled CG with one V-cycle per iteration (amg_cg, PressureSolver's path
    above AMG_MIN) against scipy's cg with the same cycle: the same iteration count
    and the same solution to round-off, from the solver's warm start; the
    hierarchy is an older matrix's (5 steps earlier), as between rebuilds."""
    import pyamg

    from harness.isph.multigrid import Hierarchy
    from harness.isph.pcg import amg_cg

    pos, vel, wall = cavity_layout(50)
    s = Solver(config_for(CavityCase(model="VISC-01", n=50, re=100.0), nu=0.01, u_ref=1.0),
               initial_state(pos, vel, wall), series_every=10**9)
    old = last_ppe_system(s, 5)["a"]
    c = last_ppe_system(s, 5)
    a, rhs, x0 = c["a"], c["rhs"], c["x0"]
    assert a.shape[0] > ppe.AMG_MIN and c["singular"] is False and x0.any()
    ml = pyamg.ruge_stuben_solver(old, interpolation="direct")
    ours, info, its = amg_cg(a, rhs, Hierarchy(ml), x0, rtol=1e-10)
    ref, ref_info, ref_its = _scipy_amg(a, rhs, ml, x0, 1e-10, 0.0)
    assert info == ref_info == 0 and its == ref_its and its >= 4
    assert np.abs(ours - ref).max() <= 1e-11 * np.abs(ref).max()
    assert np.linalg.norm(rhs - a @ ours) <= 1e-10 * np.linalg.norm(rhs)
    with pytest.raises(ValueError, match="does not match the hierarchy"):
        amg_cg(a[:-1, :-1], rhs[:-1], Hierarchy(ml))


def test_amg_cg_projects_off_a_null_vector_as_scipys_cg_does():
    """Taylor-Green 50^2 (periodic: A 1 = 0), the shifted compatible system the
    solver builds: the compiled loop with null = all rows against scipy's cg with the
    projected V-cycle, iterate by iterate for the first few, and to the tolerance."""
    import pyamg

    from harness.cases.taylor_green import TaylorGreenCase
    from harness.isph.multigrid import Hierarchy
    from harness.isph.pcg import amg_cg

    case = TaylorGreenCase(model="VISC-03", n=50, t_end=0.05)
    cfg = case.config()
    s = Solver(cfg, case.initial_flow(cfg), series_every=10**9)
    c = last_ppe_system(s, 3)
    assert c["singular"] is True and c["a"].shape[0] > ppe.AMG_MIN
    null = np.ones(c["a"].shape[0], dtype=bool)
    a, b = ppe.compatible_system(c["a"], c["rhs"], null)
    ml = pyamg.ruge_stuben_solver(a, interpolation="direct")
    for k in (1, 3):
        ours, info, its = amg_cg(a, b, Hierarchy(ml), rtol=1e-14, maxiter=k, null=null)
        ref, ref_info, ref_its = _scipy_amg(a, b, ml, None, 1e-14, 0.0, null, maxiter=k)
        assert its == ref_its == k and info == ref_info == k
        assert np.abs(ours - ref).max() <= 1e-11 * np.abs(ref).max()
    ours, info, its = amg_cg(a, b, Hierarchy(ml), rtol=1e-8, null=null)
    ref, ref_info, ref_its = _scipy_amg(a, b, ml, None, 1e-8, 0.0, null)
    assert info == ref_info == 0 and abs(its - ref_its) <= 1
    assert np.abs(ours - ref).max() <= 1e-6 * np.abs(ref).max()


def test_the_parallel_sparse_product_equals_the_serial_one_and_scipys():
    """Above PARALLEL_ROWS rows the V-cycle's and CG's products run on numba's threads,
    one row per thread: the same sums in the same order as the serial loop (bit for
    bit), and scipy's to round-off; a 2D Laplacian of 100^2 rows."""
    import numba

    from harness.isph import multigrid

    n = 100
    t = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(n, n))
    a = (sp.kron(t, sp.identity(n)) + sp.kron(sp.identity(n), t)).tocsr()
    a.data *= np.random.default_rng(2).uniform(0.5, 1.5, a.nnz)
    assert a.shape[0] >= multigrid.PARALLEL_ROWS
    v = np.random.default_rng(3).standard_normal(n * n)
    arrays = multigrid.csr_arrays(a)
    assert arrays[0].dtype == arrays[1].dtype == np.uint32
    serial, parallel = np.empty(n * n), np.empty(n * n)
    multigrid._product_serial(*arrays, v, serial)
    old = numba.get_num_threads()
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    try:
        multigrid.product(*arrays, v, parallel)
    finally:
        numba.set_num_threads(old)
    assert np.array_equal(serial, parallel)
    assert np.abs(serial - a @ v).max() <= 1e-14 * np.abs(a @ v).max()
