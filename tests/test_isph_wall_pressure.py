"""Wall pressures in the PPE: Adami's extrapolation lagging one solve, and the
``wall_pressure_sweeps`` that remove the lag (SolverConfig, case field)."""
import numpy as np
import pytest
import scipy.sparse as sp

from harness.cases.base import CaseError
from harness.cases.hydrostatic import HydrostaticCase, hydrostatic_pressure, tank_layout
from harness.cases.isph_common import initial_state
from harness.cases.taylor_green import TaylorGreenCase
from harness.isph import Solver, SolverConfig, ppe
from harness.kernels import kernel_constants, kernel_id, support_radius
from harness.neighbours import find_neighbours
from conftest import last_ppe_system


def one_step_pressure_error(n, sweeps, wall_pressure="adami"):
    """max |p - rho g depth| / (rho g H) after one step from p = 0 at rest (g = 1)."""
    pos, wall = tank_layout(n)
    cfg = SolverConfig(model="VISC-03", dx=1 / n, nu=0.01, gravity=(0.0, -1.0),
                       wall_pressure_sweeps=sweeps, wall_pressure=wall_pressure)
    s = Solver(cfg, initial_state(pos, np.zeros_like(pos), wall),
               domain=(np.zeros(2), np.ones(2)))
    s.step()
    p, y = s.state.pressure[s.fluid], s.state.pos[s.fluid, 1]
    return np.abs((p - p.mean()) - (y.mean() - y)).max(), p.mean()


def test_sweeps_iterate_towards_the_wall_consistent_pressure():
    """From p = 0 the first PPE sees wall pressures holding only the gravity term.
    Each sweep re-extrapolates them from the last solve: a fixed-point iteration
    whose limit is the hydrostatic pressure, so the error must fall with every
    sweep (measured 0.44, 0.41, 0.38, 0.33, 0.25, 0.13 for 0, 1, 2, 4, 8, 16 at
    n = 20; the smooth mode converges slowly, about 0.93 per sweep.  With the walls
    at u_w in div u* (wall_prediction = "fixed", before 2026-12-17) it was faster,
    0.43 ... 0.085: that div u* carried the wall-normal gradient a second time, which
    speeds the way from p = 0 but leaves a fixed point that is not hydrostatic,
    tests/test_isph_wall_prediction.py)."""
    errors = []
    for k in (0, 1, 2, 4, 8, 16):
        err, mean = one_step_pressure_error(20, k)
        errors.append(err)
        if k:
            assert abs(mean) < 1e-12  # the level is pinned with sweeps
    assert all(b < a for a, b in zip(errors, errors[1:]))
    assert errors[-1] < 0.5 * errors[0]


def test_one_sweep_lets_the_impulsive_start_find_the_hydrostatic_pressure():
    """The hydrostatic suite's failing case, in small: from p = 0 with the CFL step
    the lagged walls leave a transient that is still 2.1 % of rho g H at t = 1
    (VISC-03, n = 40; 2.4 % at n = 60; 1.9 and 2.7 % with the walls at u_w in
    div u*, before 2026-12-17). One sweep brings it to 0.12 % (0.40 % before).
    The bounds: half the lagged value above, 5 times the swept value below."""
    lagged = HydrostaticCase(model="VISC-03", n=40, start="impulsive").run()
    swept = HydrostaticCase(model="VISC-03", n=40, start="impulsive",
                            wall_pressure_sweeps=1).run()
    assert lagged["pressure_error_max"] > 0.01
    assert swept["pressure_error_max"] < 0.006


def bottom_row_error_series(n, wall_pressure="adami", t_end=1.0):
    """From p = 0 at rest with the CFL step (the hydrostatic case's configuration):
    every step's mean of p - rho g depth over the fluid rows below y = 0.1, relative
    to rho g H, with both sides' means removed (the tank is closed)."""
    from harness.cases.isph_common import config_for

    case = HydrostaticCase(model="VISC-03", n=n, start="impulsive", wall_pressure=wall_pressure)
    pos, wall = tank_layout(n)
    cfg = config_for(case, nu=case.nu, u_ref=1.0, gravity=(0.0, -1.0))
    s = Solver(cfg, initial_state(pos, np.zeros_like(pos), wall),
               domain=(np.zeros(2), np.ones(2)))
    out = []
    while s.state.t < t_end - 0.5 * s.dt:
        s.step()
        p, y = s.state.pressure[s.fluid], s.state.pos[s.fluid, 1]
        err = (p - p.mean()) - (y.mean() - y)
        out.append(err[y < 0.1].mean())
    return np.array(out)


def test_the_lagged_walls_impulsive_start_is_a_damped_oscillation_of_the_column():
    """Why the hydrostatic gate fails from the impulsive start with the lagged walls,
    and why it cannot be made to pass by resolution at the CFL step: the error is
    the column's pressure gradient off by a factor that oscillates about 1, a damped
    oscillation of the lagged iteration with about 30, 40 and 47-50 steps per
    period at n = 20, 40, 60 (and the same number of steps at half the step), whose
    amplitude falls by about 1/n per step.  At the CFL step (dt ~ 1/n) that is
    about e^{-3t} whatever n, so at t = 1 the error is about 2 % times a cosine of
    an n-dependent phase (measured 1.3, 2.1, 2.4 % at n = 20, 40, 60; scratch runs,
    docs/verification-flows.md).  Asserted: the bottom rows' error changes sign
    (a relaxation would not) and every swing is smaller than the one before; with
    the walls solved in the PPE the same start has no swing above 1 % after the
    first step."""
    e = bottom_row_error_series(20)
    crossings = np.flatnonzero(np.sign(e[1:]) != np.sign(e[:-1]))
    assert len(crossings) >= 3, e
    swings = [np.abs(seg).max() for seg in np.split(e, crossings + 1)]
    assert all(b < a for a, b in zip(swings, swings[1:])), swings
    assert swings[1] > 0.05, swings       # a real oscillation, not round-off
    solved = bottom_row_error_series(20, wall_pressure="ppe")
    assert np.abs(solved[1:]).max() < 0.01, np.abs(solved).max()


def test_ppe_rows_annihilate_a_constant_with_the_walls():
    """Why pinning the level changes nothing: A 1 equals the wall term of a
    constant, row by row, so A (P_f + c) = -b + wall_term(P + c): wall data
    shifted by c give the fluid solution shifted by c."""
    n = 16
    pos, wall = tank_layout(n)
    h = 1.3 / n
    nb = find_neighbours(pos, support_radius("cubic", h))
    vol = np.full(len(pos), 1.0 / n**2)
    a, coupling, rows = ppe.assemble(pos, vol, wall, kernel_constants(kernel_id("cubic"), h, 2),
                                     (0.01 * h) ** 2, nb, np.zeros(2))
    ones = np.ones(len(pos))
    lhs, rhs = a @ ones[rows], ppe.wall_term(coupling, ones)
    assert np.abs(lhs - rhs).max() < 1e-10 * np.abs(a.diagonal()).max()
    assert np.abs(lhs).max() > 1.0  # the rows next to the walls do couple to them


def test_bad_sweeps_are_clear_errors():
    with pytest.raises(ValueError, match="wall_pressure_sweeps must be an integer >= 0"):
        SolverConfig(model="VISC-01", dx=0.1, nu=0.01, wall_pressure_sweeps=-1)
    with pytest.raises(ValueError, match="wall_pressure_sweeps must be an integer"):
        SolverConfig(model="VISC-01", dx=0.1, nu=0.01, wall_pressure_sweeps=True)
    for bad in (1.5, True, -1):
        with pytest.raises(CaseError, match="wall_pressure_sweeps"):
            HydrostaticCase(model="VISC-01", n=20, wall_pressure_sweeps=bad)
    with pytest.raises(CaseError, match="no walls"):
        TaylorGreenCase(model="VISC-01", n=20, wall_pressure_sweeps=1)


def test_sweeps_keep_the_amg_hierarchy_count_every_solve_and_resume_exactly(tmp_path,
                                                                           monkeypatch,
                                                                           ppe_solves):
    """Above AMG_MIN unknowns a sweep reuses the step's hierarchy (rebuilt every
    amg_every steps, not on every solve), the ppe_iterations series counts every
    solve of a step, and a run with sweeps resumed from a checkpoint equals the
    uninterrupted one."""
    n = 48
    assert n * n > ppe.AMG_MIN
    pos, wall = tank_layout(n)
    builds = []
    real = ppe._amg_hierarchy
    monkeypatch.setattr(ppe, "_amg_hierarchy", lambda a, m: builds.append(1) or real(a, m))
    solves = ppe_solves
    cfg = SolverConfig(model="VISC-01", dx=1 / n, nu=0.01, gravity=(0.0, -1.0), dt=2e-3,
                       amg_every=5, wall_pressure_sweeps=2)

    def state():
        return initial_state(pos, np.zeros_like(pos), wall)
    full = Solver(cfg, state(), domain=(np.zeros(2), np.ones(2)))
    for _ in range(20):
        full.step()
    assert len(builds) == 4 and len(solves) == 60
    per_step = [sum(solves[3 * k:3 * k + 3]) for k in range(20)]
    assert full.state.series["ppe_iterations"] == per_step
    assert full.state.ppe_iterations == sum(solves)   # every sweep's solve counted

    ck = tmp_path / "ck.npz"
    first = Solver(cfg, state(), domain=(np.zeros(2), np.ones(2)), checkpoint=ck,
                   checkpoint_every=10)
    first.run(10 * first.dt)
    second = Solver.resume(cfg, state(), ck, domain=(np.zeros(2), np.ones(2)),
                           checkpoint_every=10)
    second.run(20 * second.dt)
    assert second.state.step == 20
    assert np.array_equal(full.state.pos, second.state.pos)
    assert np.array_equal(full.state.pressure, second.state.pressure)
    assert second.state.ppe_iterations == full.state.ppe_iterations


def test_sweeps_need_the_level_blind_gradient():
    with pytest.raises(ValueError, match="needs pressure_gradient = 'corrected'"):
        SolverConfig(model="VISC-01", dx=0.1, nu=0.01, wall_pressure_sweeps=1,
                     pressure_gradient="symmetric")


def test_walls_solved_with_the_ppe_find_the_hydrostatic_pressure_at_once():
    """wall_pressure = "ppe": the walls next to the fluid are unknowns of the PPE
    (harness.isph.ppe.wall_rows), so there is no lagged extrapolation to converge.
    One step from p = 0 (n = 20, CFL step) leaves 0.31 % of rho g H (what is left is
    the first step's density term), against 44 % with the lagged walls; and the
    hydrostatic suite's failing case, the impulsive start at n = 40 to t = 1, ends
    2.6e-5 off, the same as the start from rest, against 2.1 % lagged.  Bounds:
    3x the one-step value, 0.3 (two thirds of the lagged one) and 1e-3 (the
    hydrostatic gate is 2e-2; measured 2.6e-5)."""
    solved, _ = one_step_pressure_error(20, 0, "ppe")
    lagged, _ = one_step_pressure_error(20, 0)
    assert solved < 0.01 and lagged > 0.3
    impulsive = HydrostaticCase(model="VISC-03", n=40, start="impulsive",
                                wall_pressure="ppe").run()
    assert impulsive["pressure_error_max"] < 1e-3
    assert impulsive["spurious_velocity"] < 1e-3


def test_the_ppe_with_solved_walls_is_symmetric_singular_and_exact_for_hydrostatics():
    """The joint matrix (fluid rows: Eq. 14; solved walls: Eq. 27 weighted with the
    PPE's pair weights) is symmetric, annihilates a constant (no Dirichlet value
    anywhere: the solver treats it as singular, like a periodic box), and the
    hydrostatic pressure satisfies every row: Eq. 14 is exact for a linear field on
    the lattice (the walls continue it), and Eq. 27's condition is exact for
    P = rho g depth whatever its weights.  A wrong sign of the wall rows' gravity
    term would leave residuals of order rho g dx on them."""
    n = 16
    pos, wall = tank_layout(n)
    h = 1.3 / n
    nb = find_neighbours(pos, support_radius("cubic", h) + 0.2 / n)
    vol = np.full(len(pos), 1.0 / n**2)
    kc = kernel_constants(kernel_id("cubic"), h, 2)
    eta2 = (0.01 * h) ** 2
    g = np.array([0.0, -1.0])
    solved, wall_rhs = ppe.wall_rows(pos, vol, wall, 1.0, g, kc, eta2, nb, np.zeros(2))
    # every wall particle within the kernel support of the fluid, and no other
    near = np.zeros(len(pos), dtype=bool)
    fluid_pos = pos[~wall]
    for i in np.flatnonzero(wall):
        near[i] = (np.linalg.norm(fluid_pos - pos[i], axis=1) < 2 * h).any()
    assert np.array_equal(solved, near) and 0 < solved.sum() < wall.sum()
    a, coupling, rows = ppe.assemble(pos, vol, wall, kc, eta2, nb, np.zeros(2), solved)
    assert coupling.nnz == 0   # every wall the fluid sees is an unknown
    assert abs(a - a.T).max() == 0.0
    assert np.abs(a @ np.ones(a.shape[0])).max() < 1e-10 * a.diagonal().max()
    p = hydrostatic_pressure(pos)
    rhs = np.zeros(rows.size)
    wall_row = wall[rows]
    rhs[wall_row] = wall_rhs[rows[wall_row]]
    residual = a @ p[rows] - rhs
    assert np.abs(rhs).max() > 1.0       # the gravity terms are not trivially zero
    assert np.abs(residual).max() < 1e-9 * np.abs(rhs).max()
    # the solver's fixed set also holds walls the fluid does not reach this step:
    # their rows are decoupled (P_w = 0), so the numbering stays the same
    more = solved.copy()
    more[np.flatnonzero(wall & ~solved)[:5]] = True
    a2, _, rows2 = ppe.assemble(pos, vol, wall, kc, eta2, nb, np.zeros(2), more)
    lone = ~solved[rows2] & wall[rows2]
    assert lone.sum() == 5
    assert a2[lone][:, ~lone].nnz == 0 and a2[~lone][:, lone].nnz == 0
    assert np.allclose(a2.diagonal()[lone], a.diagonal()[:(~wall).sum()].mean())
    # solved as singular on the coupled rows only: the lone walls come out at 0 and
    # the rest as with the set of coupled walls alone
    rhs2 = np.zeros(rows2.size)
    rhs2[wall[rows2]] = wall_rhs[rows2[wall[rows2]]]
    x2, ok = ppe.PressureSolver(rtol=1e-10).solve(a2, rhs2, np.zeros(rows2.size), 0,
                                                  singular=~lone)
    x1, ok1 = ppe.PressureSolver(rtol=1e-10).solve(a, rhs, np.zeros(rows.size), 0,
                                                   singular=True)
    assert ok and ok1 and np.abs(x2[lone]).max() < 1e-12
    assert np.abs(x2[~lone] - x1).max() < 1e-7 * np.abs(x1).max()


def test_solved_walls_take_no_sweeps_and_taylor_green_no_walls():
    with pytest.raises(ValueError, match="wall_pressure must be one of adami, ppe"):
        SolverConfig(model="VISC-01", dx=0.1, nu=0.01, wall_pressure="dirichlet")
    with pytest.raises(ValueError, match="with wall_pressure = 'ppe' the walls are solved"):
        SolverConfig(model="VISC-01", dx=0.1, nu=0.01, wall_pressure="ppe",
                     wall_pressure_sweeps=1)
    with pytest.raises(CaseError, match="wall_pressure = 'dirichlet'"):
        HydrostaticCase(model="VISC-01", n=20, wall_pressure="dirichlet")
    with pytest.raises(CaseError, match="wall_pressure_sweeps"):
        HydrostaticCase(model="VISC-01", n=20, wall_pressure="ppe", wall_pressure_sweeps=1)
    with pytest.raises(CaseError, match="no walls"):
        TaylorGreenCase(model="VISC-01", n=20, wall_pressure="ppe")


def _chain(n, end_weight):
    """A symmetric chain Laplacian (A 1 = 0, unit weights) whose last node hangs on
    by ``end_weight``: a solved wall at the edge of the fluid's kernel support."""
    w = np.ones(n - 1)
    w[-1] = end_weight
    a = np.zeros((n, n))
    for k, c in enumerate(w):
        a[k, k] += c
        a[k + 1, k + 1] += c
        a[k, k + 1] -= c
        a[k + 1, k] -= c
    return sp.csr_matrix(a)


def test_the_incompatible_source_goes_to_the_absorbing_rows_not_to_a_weak_wall_row():
    """A singular PPE's source must sum to zero.  Spread evenly over every row, the
    excess also lands on a weakly coupled wall row, whose pressure then jumps by
    excess / weight (the cavity with solved walls, n = 50, step 7: a wall at 1.7e3
    among pressures within +-1.5).  Spread over the fluid rows only (absorb), the
    wall row keeps its condition P_w = P_f.  The chain's end weight 1e-4 stands for
    such a wall; the default must show the jump (> 10 x the fluid's pressure range;
    measured 40 x) for the test to show why absorb exists."""
    n = 40
    a = _chain(n, 1e-4)
    rhs = np.random.default_rng(3).normal(size=n) + 0.2   # sums to about 8, not 0
    rhs[-1] = 0.0                                           # the wall row: P_w - P_f = 0
    fluid = np.ones(n, dtype=bool)
    fluid[-1] = False
    spread_all, ok1 = ppe.PressureSolver(rtol=1e-12).solve(a, rhs, np.zeros(n), 0,
                                                           singular=True)
    absorbed, ok2 = ppe.PressureSolver(rtol=1e-12).solve(a, rhs, np.zeros(n), 0,
                                                         singular=True, absorb=fluid)
    assert ok1 and ok2
    span = np.ptp(absorbed[:-1])
    # what is left is the 1e-10 d diagonal shift's 1e-10 d P_w / weight: 1.8e-7 span
    assert abs(absorbed[-1] - absorbed[-2]) < 1e-6 * span
    assert abs(spread_all[-1] - spread_all[-2]) > 10 * span
    with pytest.raises(ValueError, match="absorb selects none"):
        ppe.PressureSolver().solve(a, rhs, np.zeros(n), 0, singular=True,
                                   absorb=np.zeros(n, dtype=bool))


def test_a_singular_solve_converges_from_a_warm_start_off_zero_mean():
    """CG on a singular PPE runs with a preconditioner projected off the null vector
    (ppe._off_null), so it cannot remove a residual along that vector: it has to
    start from the projected residual.  The warm start is the last step's pressure,
    of zero mean on the last step's null rows; when the set of coupled walls
    changes, its mean on this step's rows is not zero, and on the shifted matrix
    (a + 1e-10 d I) the initial residual has a part 1e-10 d sum(x0) along the null
    vector.  A first version without the start's projection stalled in the cavity
    with solved walls (n = 50, step 7: 1.1e-7 against rtol 1e-8 after 2000
    iterations).  Here x0 = 1e6 everywhere on a 70 x 70 periodic Laplacian
    (AMG-preconditioned) must converge to the tolerance and match the cold start."""
    m = 70
    one = sp.diags([np.full(m - 1, -1.0), np.full(m - 1, -1.0)], [-1, 1], shape=(m, m),
                   format="lil")
    one[0, m - 1] = one[m - 1, 0] = -1.0
    one.setdiag(2.0)
    one = one.tocsr()
    a = (sp.kron(one, sp.identity(m)) + sp.kron(sp.identity(m), one)).tocsr()
    assert a.shape[0] >= ppe.AMG_MIN
    rhs = np.random.default_rng(5).normal(size=a.shape[0])
    solver = ppe.PressureSolver(rtol=1e-8, maxiter=300)
    warm, ok = solver.solve(a, rhs, np.full(a.shape[0], 1e6), 0, singular=True)
    cold, ok_cold = ppe.PressureSolver(rtol=1e-8).solve(a, rhs, np.zeros(a.shape[0]), 0,
                                                        singular=True)
    assert ok and ok_cold and solver.last_residual < 1e-8
    assert np.abs(warm - cold).max() < 1e-5 * np.abs(cold).max()


def test_the_cycle_projected_off_the_constant_saves_iterations_with_solved_walls():
    """A cavity PPE with solved walls (n = 50, Re = 100, the system of step 30, as the
    solver hands it over: a null-vector mask on the coupled rows, the fluid rows
    absorbing, lone walls decoupled).  PressureSolver's CG with its V-cycle projected
    off the constant must need clearly fewer iterations than CG with the same V-cycle
    unprojected on the same shifted, compatible system (measured 11 against 18 here,
    12-14 against 21-23 on systems captured later in the run; bound 0.8x), and both
    must solve it: the lone walls at P = 0, the rest agreeing to the tolerance
    (measured 1.8e-9 relative)."""
    from scipy.sparse.linalg import cg

    from harness.cases.cavity import CavityCase, cavity_layout
    from harness.cases.isph_common import config_for
    from harness.isph.multigrid import VCycle

    n = 50
    pos, vel, wall = cavity_layout(n)
    case = CavityCase(model="VISC-04", n=n, re=100.0, wall_pressure="ppe")
    s = Solver(config_for(case, nu=0.01, u_ref=1.0), initial_state(pos, vel, wall),
               domain=(np.zeros(2), np.ones(2)), series_every=10**9)
    captured = last_ppe_system(s, 30)
    a, rhs, x0 = captured["a"], captured["rhs"], captured["x0"]
    null, absorb = captured["singular"], captured["absorb"]
    assert isinstance(null, np.ndarray) and (~null).any() and not absorb.all()
    ours = ppe.PressureSolver(rtol=1e-8)
    x, ok = ours.solve(a, rhs, x0, 0, singular=null, absorb=absorb)
    assert ok and np.abs(x[~null]).max() < 1e-12
    shifted, b = ppe.compatible_system(a, rhs, null, absorb)
    plain = [0]
    y, info = cg(shifted, b, x0=x0, rtol=1e-8, M=VCycle(ppe._amg_hierarchy(shifted,
                                                                            "ruge_stuben"),
                                                        fine=shifted),
                 callback=lambda _: plain.__setitem__(0, plain[0] + 1))
    y[null] -= y[null].mean()
    assert info == 0
    assert ours.last_iterations <= 0.8 * plain[0]
    assert np.abs(x - y).max() < 1e-5 * np.abs(x).max()


def test_a_run_with_solved_walls_resumes_with_its_wall_set_and_equals_the_uninterrupted_run(
        tmp_path):
    """wall_pressure = "ppe": the set of solved walls is fixed at the start and grows
    when the fluid comes nearer, so after 100 steps of the n = 20 cavity it is not the
    set the checkpoint's positions give (measured: 10 walls differ).  Found anew on
    resume, it changed the matrix and the preconditioner, and the resumed run ended
    2e-9 off in pressure after 200 steps.  The checkpoint now carries the set (and the
    skin of the next neighbour search, which sets the order of every sum): the resumed
    run is the uninterrupted one, bit for bit (the uninterrupted run here writes no
    checkpoint; its step 100 is a renumbering step, after which it searches afresh as
    the resumed run does; see test_a_killed_run_resumes_bit_for_bit_from_any_checkpoint
    for checkpoints between renumberings)."""
    from harness.cases.cavity import cavity_layout, reflect_into, wall_geometry
    from harness.isph import FlowState

    n, steps = 20, 200
    cfg = SolverConfig(model="VISC-04", dx=1 / n, nu=0.01, u_ref=1.0, wall_pressure="ppe",
                       amg_every=10)
    kw = dict(domain=(np.zeros(2), np.ones(2)), constraint=reflect_into(False),
              wall_geometry=wall_geometry(False))

    def state():
        pos, vel, wall = cavity_layout(n)
        return initial_state(pos, vel, wall)

    full = Solver(cfg, state(), **kw)
    for _ in range(steps):
        full.step()
    ck = tmp_path / "ck.npz"
    Solver(cfg, state(), checkpoint=ck, checkpoint_every=steps // 2, **kw).run(
        steps // 2 * full.dt)
    carried = FlowState.load(ck)
    assert carried.ppe_walls is not None and carried.ppe_walls.sum() > 0
    fresh = FlowState.load(ck)
    fresh.ppe_walls = None
    anew = Solver(cfg, fresh, **kw).state.ppe_walls
    assert (anew ^ carried.ppe_walls).any()        # the case this test is about
    resumed = Solver.resume(cfg, state(), ck, checkpoint_every=steps // 2, **kw)
    assert np.array_equal(resumed.state.ppe_walls, carried.ppe_walls)
    resumed.run(steps * resumed.dt)
    a, b = full.state, resumed.state
    assert b.step == steps
    assert np.array_equal(a.ppe_walls, b.ppe_walls)
    assert np.array_equal(a.pos, b.pos)
    assert np.array_equal(a.velocity, b.velocity)
    assert np.array_equal(a.pressure, b.pressure)
