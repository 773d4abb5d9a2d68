"""Exactness, consistency and convergence of the Laplacian models and gradients.

Derivation behind the expected values (see harness/operators.py): with the
regularised pair weight w_ij and M_i = sum_j w_ij x x^T,
* VISC-01 of a quadratic field on a symmetric lattice is exactly
  -tr(M)/d * tr(H) (the odd moments vanish by symmetry);
* VISC-03 and VISC-04 are exact for quadratics there, and equal each other;
* VISC-03 is exact for linear fields on any layout;
* on an affine image of a lattice (centrosymmetric, not isotropic) VISC-03 gives
  (d M / tr M) : H and VISC-04 M^{-1} : Q : H, exact only for an isotropic H;
* Eq. 16 as printed tends to -2 lap u in 2D and -2.5 lap u in 3D.
"""
import numpy as np
import pytest

from harness import operators as op
from conftest import make_lattice

MODELS = list(op.MODELS)


def run(model, pos, f, dx, h, inside, dim=2, kernel="cubic", eta=None):
    return op.laplacian(model, pos, f, dx**dim, h, targets=inside, kernel=kernel,
                        eta=eta)[inside]


def quad_field(pos):
    # H = diag(2, 6[, 4]) + off-diagonal xy term: lap = 8 (2D), 12 (3D)
    f = pos[:, 0] ** 2 + 3 * pos[:, 1] ** 2 + pos[:, 0] * pos[:, 1]
    if pos.shape[1] == 3:
        f = f + 2 * pos[:, 2] ** 2 - pos[:, 1] * pos[:, 2]
    return f, (8.0 if pos.shape[1] == 2 else 12.0)


@pytest.mark.parametrize("model", op.ALL_MODELS)
@pytest.mark.parametrize("dim,n", [(2, 20), (3, 8)])
@pytest.mark.parametrize("amplitude", [0.0, 1.0])
def test_constant_field_gives_zero(model, dim, n, amplitude):
    pos, inside, dx, h = make_lattice(n, dim, amplitude=amplitude)
    lap = run(model, pos, np.full(len(pos), 3.7), dx, h, inside, dim)
    assert np.abs(lap).max() < 1e-9  # differences of equal numbers: round-off only


@pytest.mark.parametrize("dim,n", [(2, 24), (3, 8)])
@pytest.mark.parametrize("amplitude", [0.3, 1.0])
def test_visc03_exact_for_linear_fields_on_disordered_particles(dim, n, amplitude):
    pos, inside, dx, h = make_lattice(n, dim, amplitude=amplitude, seed=11)
    g = np.array([2.0, -3.0, 0.5])[:dim]
    lap = run("VISC-03", pos, pos @ g + 1.0, dx, h, inside, dim)
    # scale: a 'typical' second difference |g|/dx; round-off is ~1e-13 of it
    assert np.abs(lap).max() < 1e-9 * np.linalg.norm(g) / dx
    # the uncorrected model is not exact there: the test can fail
    lap01 = run("VISC-01", pos, pos @ g + 1.0, dx, h, inside, dim)
    assert np.abs(lap01).max() > 1e-2 * np.linalg.norm(g) / dx


@pytest.mark.parametrize("dim,n", [(2, 20), (3, 8)])
@pytest.mark.parametrize("model", ["VISC-03", "VISC-04"])
def test_corrected_models_exact_for_quadratics_on_lattice(model, dim, n):
    pos, inside, dx, h = make_lattice(n, dim)
    f, exact = quad_field(pos)
    lap = run(model, pos, f, dx, h, inside, dim)
    assert np.abs(lap - exact).max() < 1e-9 * exact


@pytest.mark.parametrize("dim,n", [(2, 20), (3, 8)])
def test_visc01_on_lattice_is_the_lattice_moment_times_lap(dim, n):
    pos, inside, dx, h = make_lattice(n, dim)
    f, exact = quad_field(pos)
    lap = run("VISC-01", pos, f, dx, h, inside, dim)
    trace = op.moment_trace(pos, dx**dim, h, targets=inside)[inside]
    assert np.allclose(lap, -trace / dim * exact, rtol=1e-10)
    # and that moment is -d up to the lattice-sum error (about 1 % at h = 1.3 dx)
    assert np.abs(-trace / dim - 1).max() < 0.03


@pytest.mark.parametrize("kernel,c,excess", [("cubic", 1.3, 1.04e-2), ("cubic", 2.0, -1.03e-3),
                                               ("wendland2", 1.3, -2.62e-2),
                                               ("wendland2", 2.0, -9.5e-4)])
def test_visc01_lattice_sum_on_a_quadratic_against_h(kernel, c, excess):
    """VISC-01's Laplacian of a quadratic on a 2D lattice is -tr(M)/2 times the exact one
    (test above), independent of n.  The values of suites/poiseuille_h2.toml's comment:
    +1.04 % at h = 1.3 dx (the Poiseuille plateau of poiseuille.toml), -0.10 % at
    h = 2.0 dx with the cubic spline, -0.095 % with Wendland C2 (-2.6 % at 1.3 dx).
    Bounds: each within 3 % of its own value, the sign included."""
    for n in (20, 40):
        pos, inside, dx, h = make_lattice(n, 2, c=c, kernel=kernel)
        trace = op.moment_trace(pos, dx**2, h, kernel=kernel, targets=inside)[inside]
        got = -trace / 2 - 1
        assert np.allclose(got, excess, rtol=0.03), (n, got.min(), got.max())


@pytest.mark.parametrize("dim,n", [(2, 20), (3, 8)])
def test_visc03_equals_visc04_on_uniform_lattice(dim, n):
    # Section 4.4: identical on a uniform distribution, for any field
    pos, inside, dx, h = make_lattice(n, dim)
    f = (pos**4).sum(1) + np.sin(3 * pos[:, 0])
    a = run("VISC-03", pos, f, dx, h, inside, dim)
    b = run("VISC-04", pos, f, dx, h, inside, dim)
    assert np.abs(a - b).max() < 1e-10 * np.abs(a).max()


def test_visc03_and_visc04_differ_on_disordered_particles():
    pos, inside, dx, h = make_lattice(20, 2, amplitude=1.0)
    f = (pos**4).sum(1)
    a = run("VISC-03", pos, f, dx, h, inside)
    b = run("VISC-04", pos, f, dx, h, inside)
    assert np.abs(a - b).max() > 1e-2 * np.abs(a).max()


def test_printed_eq16_does_not_converge_to_the_laplacian():
    """Eq. 16 as printed tends to -2 lap u (2D); the consistent form to lap u.

    Uses h = 3 dx so the lattice sums approximate their integrals (error
    ~2e-3 measured), making the limiting factor visible.
    """
    pos, inside, dx, h = make_lattice(30, 2, c=3.0)
    f, exact = quad_field(pos)
    printed = run("VISC-02-printed", pos, f, dx, h, inside)
    consistent = run("VISC-02", pos, f, dx, h, inside)
    assert np.abs(printed / exact + 2.0).max() < 0.02
    assert np.abs(consistent / exact - 1.0).max() < 0.01


def test_printed_eq16_in_3d_tends_to_minus_five_halves():
    pos, inside, dx, h = make_lattice(10, 3, c=2.5)
    f, exact = quad_field(pos)
    printed = run("VISC-02-printed", pos, f, dx, h, inside, 3)
    assert np.abs(printed / exact + 2.5).max() < 0.03


def test_eq17_prefactor_unity_only_with_minus_kappa_over_H():
    """Section 4.4: the prefactor must be unity on a lattice.

    H_bb = sum_j w_ij r^2 is about -d; the printed H_bb^{-1}/kappa is then
    about -1/4 in 2D, while -kappa/H_bb is 1 to the lattice-sum error.
    """
    pos, inside, dx, h = make_lattice(20, 2)
    hbb = op.moment_trace(pos, dx**2, h, targets=inside)[inside]
    printed = 1.0 / (2 * hbb)
    consistent = -2.0 / hbb
    assert np.abs(printed + 0.25).max() < 0.01
    assert np.abs(consistent - 1.0).max() < 0.03


@pytest.mark.parametrize("dim,n", [(2, 16), (3, 7)])
@pytest.mark.parametrize("model", MODELS)
def test_vector_fields_component_wise(model, dim, n):
    # viscous term of a velocity field: each component is the scalar Laplacian
    pos, inside, dx, h = make_lattice(n, dim, amplitude=0.5)
    u = np.stack([np.sin(2 * pos[:, a]) * pos[:, (a + 1) % dim] for a in range(dim)], 1)
    vec = op.laplacian(model, pos, u, dx**dim, h, targets=inside)
    for a in range(dim):
        sc = op.laplacian(model, pos, u[:, a], dx**dim, h, targets=inside)
        assert np.allclose(vec[inside, a], sc[inside], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("dim,n", [(2, 16), (3, 7)])
def test_viscous_term_of_a_quadratic_velocity_field(dim, n):
    pos, inside, dx, h = make_lattice(n, dim)
    x, y = pos[:, 0], pos[:, 1]
    u = np.zeros((len(pos), dim))
    u[:, 0] = x**2 + y**2  # lap = 4
    u[:, 1] = x * y        # lap = 0
    if dim == 3:
        u[:, 2] = pos[:, 2] ** 2  # lap = 2
    expect = np.array([4.0, 0.0, 2.0])[:dim]
    for model in ("VISC-03", "VISC-04"):
        lap = op.laplacian(model, pos, u, dx**dim, h, targets=inside)[inside]
        assert np.abs(lap - expect).max() < 1e-9


@pytest.mark.parametrize("model", ["VISC-03", "VISC-04"])
def test_uniform_convergence_second_order_in_dx(model):
    # non-polynomial field: error of the corrected models is O(h^2) at fixed h/dx
    errs = []
    for n in (20, 40, 80):
        pos, inside, dx, h = make_lattice(n, 2)
        f = np.sin(2 * pos[:, 0]) * np.cos(pos[:, 1])
        exact = -5 * f[inside]
        lap = run(model, pos, f, dx, h, inside)
        errs.append(np.sqrt(np.mean((lap - exact) ** 2) / np.mean(exact**2)))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 1.8), (errs, orders)


@pytest.mark.parametrize("model", ["VISC-01", "VISC-02"])
def test_uncorrected_models_converge_as_h_over_dx_grows(model):
    """On a lattice their error is the lattice-sum error of the kernel moment.

    It does not shrink with dx at fixed h/dx (a plateau: 1.0e-2 for VISC-01,
    1.1e-1 for VISC-02 at h = 1.3 dx, cubic spline), but it does as h/dx
    grows, non-monotonically (aliasing of the piecewise-cubic kernel): at
    h/dx >= 2 it is below a fifth of the h = 1.3 dx value.  eta is made
    negligible so its own ~(eta/dx)^2 bias does not set the floor.
    """
    errs = {}
    for c in (1.3, 2.0, 3.0, 4.0):
        pos, inside, dx, hh = make_lattice(int(round(c / 0.06)), 2, c=c)
        f, exact = quad_field(pos)
        errs[c] = np.abs(run(model, pos, f, dx, hh, inside, eta=1e-6 * hh) / exact - 1).max()
    assert max(errs[2.0], errs[3.0], errs[4.0]) < 0.2 * errs[1.3], errs


def test_disordered_particles_first_order_term_and_visc03_correction():
    """Amplitude-1 disorder at fixed h/dx, f = sin(2x) cos(y).

    Taylor: VISC-01 keeps -2 g . sum_j w_ij x, with sum_j w_ij x ~ 1/h on a
    disordered layout, so its relative error grows like 1/dx (x4 from 20^2
    to 80^2; we ask > x2.5).  VISC-03 cancels that term; what is left is
    O(1) in the disorder (anisotropy of M and the O(h) error of the
    corrected gradient times sum w x), so it does not converge at fixed
    h/dx but stays bounded (< 0.3) and below VISC-01 from 40^2 on.
    """
    e3, e1 = [], []
    for n in (20, 40, 80):
        pos, inside, dx, h = make_lattice(n, 2, amplitude=1.0, seed=3)
        f = np.sin(2 * pos[:, 0]) * np.cos(pos[:, 1])
        exact = -5 * f[inside]
        for model, store in (("VISC-03", e3), ("VISC-01", e1)):
            lap = run(model, pos, f, dx, h, inside)
            store.append(np.sqrt(np.mean((lap - exact) ** 2) / np.mean(exact**2)))
    assert e1[2] / e1[0] > 2.5, e1
    assert max(e3) < 0.3, e3
    assert e3[1] < e1[1] / 5 and e3[2] < e1[2] / 5, (e1, e3)


@pytest.mark.parametrize("dim,n", [(2, 16), (3, 7)])
@pytest.mark.parametrize("amplitude", [0.0, 1.0])
def test_corrected_gradient_exact_for_linear_fields(dim, n, amplitude):
    pos, inside, dx, h = make_lattice(n, dim, amplitude=amplitude)
    g = np.array([1.5, -2.0, 0.25])[:dim]
    grad = op.gradient(pos, pos @ g + 4.0, dx**dim, h, targets=inside)[inside]
    assert np.abs(grad - g).max() < 1e-10


def test_plain_gradient_eq2_and_pressure_gradient_eq3_on_lattice():
    pos, inside, dx, h = make_lattice(20, 2)
    g = np.array([1.5, -2.0])
    f = pos @ g
    plain = op.gradient(pos, f, dx**2, h, corrected=False, targets=inside)[inside]
    pgrad = op.pressure_gradient(pos, f, dx**2, h, targets=inside)[inside]
    # the lattice sum -sum V F x x^T is I to about 1 % at h = 1.3 dx
    assert np.abs(plain - g).max() < 0.03 * np.abs(g).max()
    assert np.allclose(pgrad, plain, rtol=1e-10, atol=1e-10)  # sum_j V grad W = 0 on a lattice


def test_divergence_eq4_and_interpolation_eq1():
    pos, inside, dx, h = make_lattice(20, 2)
    u = np.stack([2 * pos[:, 0] + pos[:, 1], -0.5 * pos[:, 1]], 1)  # div = 1.5
    div = op.divergence(pos, u, dx**2, h, targets=inside)[inside]
    assert np.abs(div - 1.5).max() < 0.03 * 1.5
    f = 1.0 + pos[:, 0] - 2 * pos[:, 1]
    fi = op.interpolate(pos, f, dx**2, h, targets=inside)[inside]
    # Shepard sum of the cubic spline on a lattice is 1 to ~1e-3
    assert np.abs(fi / f[inside] - 1).max() < 5e-3


def _fused_layout(dim, periodic, kernel="cubic"):
    """Disordered particles (0.5 dx) for the one-pass operators: a padded lattice with
    its inner particles as targets, or a periodic unit box (every particle a target)
    with its periodic neighbour list."""
    from harness.kernels import support_radius
    from harness.neighbours import find_neighbours

    n = 10 if dim == 3 else 20
    if not periodic:
        pos, inside, dx, h = make_lattice(n, dim, kernel=kernel, amplitude=0.5)
        return pos, inside, dx, h, None
    from harness import particles

    dx = 1.0 / n
    h = 1.3 * dx
    pos, _ = particles.lattice(n, dim, pad=0)
    pos = particles.perturb(pos, dx, 0.5, 7) % 1.0
    nb = find_neighbours(pos, support_radius(kernel, h), period=(1.0,) * dim)
    inside = np.ones(len(pos), dtype=bool)
    inside[::7] = False          # a target subset, so the NaN rows are tested too
    return pos, inside, dx, h, nb


@pytest.mark.parametrize("periodic", [False, True])
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kernel", ["cubic", "wendland2"])
def test_the_ppe_assemblys_source_sums_equal_the_two_operators(dim, kernel, periodic):
    """The PPE fill's one pass (harness.isph.ppe.assemble with a velocity) gives Eq. 4's
    divergence and Eq. 1's sum of f = 1 as divergence() and interpolate() do, at the
    fluid rows (the targets; the rest are taken as walls) to round-off (the fused loop
    is compiled with other flags), and NaN elsewhere; on disordered particles, where
    neither is trivial."""
    from harness.isph import ppe
    from harness.kernels import kernel_constants, kernel_id, support_radius
    from harness.neighbours import find_neighbours

    pos, inside, dx, h, nb = _fused_layout(dim, periodic, kernel)
    if nb is None:
        nb = find_neighbours(pos, support_radius(kernel, h))
    rng = np.random.default_rng(3)
    u = rng.standard_normal((len(pos), dim))
    vol = dx**dim
    kc = kernel_constants(kernel_id(kernel), h, dim)
    per = np.zeros(dim) if nb.period is None else nb.period
    div, dens = ppe.assemble(pos, np.full(len(pos), vol), ~inside, kc, (0.01 * h) ** 2, nb,
                             per, velocity=u)[3:]
    div_ref = op.divergence(pos, u, vol, h, kernel=kernel, targets=inside, neighbours=nb)
    dens_ref = op.interpolate(pos, np.ones(len(pos)), vol, h, kernel=kernel, neighbours=nb)
    assert np.abs(div[inside] - div_ref[inside]).max() <= 1e-13 * np.abs(div_ref[inside]).max()
    assert np.abs(dens[inside] - dens_ref[inside]).max() <= 1e-14
    assert np.abs(dens[inside] - 1.0).max() > 1e-3       # disorder: not the lattice's 1
    assert np.isnan(div[~inside]).all() and np.isnan(dens[~inside]).all()
    with pytest.raises(ValueError, match="velocity"):
        ppe.assemble(pos, np.full(len(pos), vol), ~inside, kc, (0.01 * h) ** 2, nb, per,
                     velocity=u[:, :1])


@pytest.mark.parametrize("periodic", [False, True])
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("k", [1, 2, 3])
def test_gradient_and_concentration_gradient_in_one_pass_equal_the_two_gradients(dim, k,
                                                                                  periodic):
    """The shifting's one pass (gradient_and_concentration_gradient) gives the corrected
    gradient of the values and Eq. 2's gradient of f = 1 as gradient() does with
    corrected=True and corrected=False, at the targets (to round-off), NaN elsewhere;
    on disordered particles, where grad C is not zero."""
    pos, inside, dx, h, nb = _fused_layout(dim, periodic)
    rng = np.random.default_rng(4)
    u = rng.standard_normal((len(pos), k))
    vol = dx**dim
    grad_u, grad_c = op.gradient_and_concentration_gradient(pos, u[:, 0] if k == 1 else u,
                                                            vol, h, targets=inside,
                                                            neighbours=nb)
    ref_u = op.gradient(pos, u[:, 0] if k == 1 else u, vol, h, targets=inside, neighbours=nb)
    ref_c = op.gradient(pos, np.ones(len(pos)), vol, h, corrected=False, targets=inside,
                        neighbours=nb)
    assert grad_u.shape == ref_u.shape and grad_c.shape == (len(pos), dim)
    assert np.abs(grad_u[inside] - ref_u[inside]).max() <= 1e-12 * np.abs(ref_u[inside]).max()
    assert np.abs(grad_c[inside] - ref_c[inside]).max() <= 1e-12 * np.abs(ref_c[inside]).max()
    assert np.abs(ref_c[inside]).max() > 0.1    # disorder (a lattice: below 1e-12)
    assert np.isnan(grad_u[~inside]).all() and np.isnan(grad_c[~inside]).all()


@pytest.mark.parametrize("dim", [2, 3])
def test_corrected_divergence_is_exact_for_linear_fields(dim):
    """The trace of the corrected gradient (Eqs. 18-19): exact for a linear velocity
    on disordered particles, where Eq. 4 is off by a percent-sized lattice-sum error."""
    pos, inside, dx, h = make_lattice(12 if dim == 3 else 20, dim, amplitude=0.5)
    a = np.arange(1.0, dim * dim + 1).reshape(dim, dim) * [1, -1, 0.5][:dim]
    u = pos @ a.T + 0.3
    div = op.divergence(pos, u, dx**dim, h, targets=inside, corrected=True)[inside]
    assert np.abs(div - np.trace(a)).max() < 1e-9 * np.abs(a).max()
    plain = op.divergence(pos, u, dx**dim, h, targets=inside)[inside]
    assert np.abs(plain - np.trace(a)).max() > 1e-2 * np.abs(a).max()


def test_plain_divergence_of_a_shear_on_sliding_rows_is_not_zero():
    """u = (y, 0) is divergence-free.  On rows that slide past each other (row m moved
    by m s along x, as in a Couette flow), Eq. 4 gives sum_j V_j y_ij d_x W_ij, which
    does not vanish and does not shrink with dx (-0.0105 |du/dy| at s = 0.3 dx, n = 20
    and 40); the corrected divergence is zero."""
    worst = []
    for n in (20, 40):
        pos, inside, dx, h = make_lattice(n, 2)
        row = np.round(pos[:, 1] / dx - 0.5)
        pos[:, 0] += 0.3 * dx * row
        u = np.stack([pos[:, 1], np.zeros(len(pos))], 1)
        plain = op.divergence(pos, u, dx**2, h, targets=inside)[inside]
        corr = op.divergence(pos, u, dx**2, h, targets=inside, corrected=True)[inside]
        assert np.abs(corr).max() < 1e-9
        worst.append(np.abs(plain).min())
    assert worst[0] > 0.005
    assert worst[1] == pytest.approx(worst[0], rel=1e-6)


def test_targets_only_evaluates_selected_particles():
    pos, inside, dx, h = make_lattice(12, 2, amplitude=0.5)
    f = (pos**4).sum(1)
    full = op.laplacian("VISC-03", pos, f, dx**2, h)
    part = op.laplacian("VISC-03", pos, f, dx**2, h, targets=inside)
    assert np.allclose(part[inside], full[inside], rtol=1e-13)
    assert np.isnan(part[~inside]).all()


def test_passing_neighbours_equals_building_them():
    from harness.kernels import support_radius
    from harness.neighbours import find_neighbours
    pos, inside, dx, h = make_lattice(12, 2, amplitude=0.5)
    f = (pos**4).sum(1)
    nb = find_neighbours(pos, support_radius("cubic", h))
    for model in MODELS:
        a = op.laplacian(model, pos, f, dx**2, h, neighbours=nb)
        b = op.laplacian(model, pos, f, dx**2, h)
        assert np.array_equal(a, b)
    short = find_neighbours(pos, h)
    with pytest.raises(ValueError, match="smaller than the kernel support"):
        op.laplacian("VISC-01", pos, f, dx**2, h, neighbours=short)


def test_unknown_model_and_bad_shapes():
    pos = np.random.default_rng(0).random((10, 2))
    with pytest.raises(ValueError, match="unknown viscosity model 'VISC-9'.*VISC-01"):
        op.laplacian("VISC-9", pos, np.zeros(10), 0.01, 0.1)
    with pytest.raises(ValueError, match="to match pos"):
        op.laplacian("VISC-01", pos, np.zeros(9), 0.01, 0.1)
    with pytest.raises(ValueError, match="k >= 1"):
        op.interpolate(pos, np.zeros((10, 0)), 0.01, 0.1)
    with pytest.raises(ValueError, match="positive"):
        op.laplacian("VISC-01", pos, np.zeros(10), 0.01, -1.0)
    assert op.MODELS == ("VISC-01", "VISC-02", "VISC-03", "VISC-04")


@pytest.mark.parametrize("kernel", ["wendland2", "quintic"])
def test_other_kernels_keep_the_exactness_properties(kernel):
    pos, inside, dx, h = make_lattice(16, 2, c=1.3, kernel=kernel, amplitude=1.0)
    g = np.array([1.0, 2.0])
    lap = run("VISC-03", pos, pos @ g, dx, h, inside, kernel=kernel)
    assert np.abs(lap).max() < 1e-9 / dx


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("amplitude", [0.0, 0.5])
def test_periodic_box_without_ghosts(model, amplitude):
    """A periodic lattice (no padding) gives the same Laplacian as a padded one."""
    from harness import particles
    from harness.kernels import support_radius
    from harness.neighbours import find_neighbours

    n = 24
    dx, h = 1.0 / n, 1.3 / n
    pos, _ = particles.lattice(n, 2, pad=0)
    pos = particles.perturb(pos, dx, amplitude, seed=5) % 1.0
    f = np.sin(2 * np.pi * pos[:, 0]) * np.cos(2 * np.pi * pos[:, 1])
    nb = find_neighbours(pos, support_radius("cubic", h), period=(1.0, 1.0))
    per = op.laplacian(model, pos, f, dx**2, h, neighbours=nb)
    # the same particles plus explicit periodic images, evaluated on the originals
    shifts = np.array([(a, b) for a in (-1, 0, 1) for b in (-1, 0, 1)], dtype=float)
    big = np.concatenate([pos + s for s in shifts])
    fb = np.tile(f, len(shifts))
    mine = np.zeros(len(big), dtype=bool)
    mine[4 * len(pos):5 * len(pos)] = True  # the (0, 0) shift
    ref = op.laplacian(model, big, fb, dx**2, h, targets=mine)[mine]
    assert np.allclose(per, ref, rtol=1e-10, atol=1e-10 * np.abs(ref).max())


def _taylor_green_mode_scale(model, n, amplitude=0.0, seed=1, h_factor=1.3):
    """lap u projected on -8 pi^2 u for the Taylor-Green mode on a periodic n^2 box:
    the factor by which the model's viscous term speeds up the decay (the Taylor-Green
    case's end-of-run diagnostic, here on the lattice or a perturbed one)."""
    from harness import particles
    from harness.cases.taylor_green import viscous_term_error

    dx, h = 1.0 / n, h_factor / n
    pos, _ = particles.lattice(n, 2, pad=0)
    if amplitude:
        pos = particles.perturb(pos, dx, amplitude, seed=seed) % 1.0
    return 1.0 + viscous_term_error(model, pos, dx**2, h)


def test_visc01_keeps_its_lattice_sum_excess_on_the_taylor_green_mode():
    """Why VISC-01's Taylor-Green errors on the lattice level off (docs/verification-flows.md).

    On the lattice at h = 1.3 dx VISC-01's viscous term of the Taylor-Green mode is
    too strong by the lattice-sum error, and that does not fall with n: measured
    +0.61, +0.94, +1.00, +1.02 % at 50^2, 100^2, 150^2, 200^2, towards the 1.04 % of
    its quadratic-field plateau (test above), while VISC-03's error falls at second
    order (-0.43, -0.11, -0.048, -0.027 %).  The excess depends on the layout, not
    on n: disorder of +-0.3 dx (amplitude 0.6) at 100^2 takes it to -1.3 and -0.5 %
    (two seeds; VISC-03: -0.01 %).  So VISC-01's decay rate
    on the lattice carries a bias near +1 % that the rest of the scheme can offset
    but resolution cannot remove.  Bounds: VISC-01 between 0.8 and 1.2 % at 100^2
    and 200^2 and not smaller at 200^2; VISC-03 at least 3.5 times smaller at 200^2
    than at 100^2 (4 for second order); the disordered VISC-01 below +0.5 % for both
    seeds."""
    v1 = {n: _taylor_green_mode_scale("VISC-01", n) - 1 for n in (100, 200)}
    v3 = {n: _taylor_green_mode_scale("VISC-03", n) - 1 for n in (100, 200)}
    assert 0.008 < v1[100] < 0.012 and 0.008 < v1[200] < 0.012, v1
    assert v1[200] >= v1[100], v1
    assert abs(v3[100]) > 3.5 * abs(v3[200]), v3
    for seed in (1, 2):
        assert _taylor_green_mode_scale("VISC-01", 100, amplitude=0.6, seed=seed) - 1 < 0.005


def test_visc01_lattice_sum_excess_falls_at_h_2_dx():
    """The wider kernel of suites/taylor_green_h2.toml.  At h = 2.0 dx VISC-01's
    excess on the Taylor-Green mode falls with n instead of levelling off near +1 %
    (h = 1.3 dx, test above): measured -1.10, -0.35, -0.21, -0.165 % at 50^2, 100^2,
    150^2, 200^2, levelling off near -0.1 % by 400^2 (-0.131, -0.118 % at 300^2 and
    400^2).  h = 1.2 ... 1.8 dx all level off at 0.6-1.6 % (docs/verification-flows.md).
    Bounds: its magnitude falls at every step from 50^2 to 200^2, at least 2.5 times
    from 50^2 to 100^2, and is below 0.3 % from 150^2 on, a third of the h = 1.3 dx
    floor; below that VISC-01 has a floor of its own, which the test does not claim
    away."""
    e = {n: abs(_taylor_green_mode_scale("VISC-01", n, h_factor=2.0) - 1)
         for n in (50, 100, 150, 200)}
    assert e[50] > 2.5 * e[100] and e[100] > e[150] > e[200], e
    assert e[150] < 0.003 and e[200] < 0.003, e


def test_every_form_of_the_volume_reaches_the_loops_as_one_type():
    """A scalar, a writable array, np.broadcast_to's read-only view and a strided
    slice are the same volume to the caller, and must be one argument type to numba:
    each further type is another compile of every pair loop (about 12 s each on the
    CI machine), paid again in every fresh clone.  The type is checked where the
    loops get it (_prepare), not by counting compiled signatures, which earlier
    tests in the same process may already have added."""
    import numba

    pos, _, dx, h = make_lattice(8, amplitude=0.3)
    n = len(pos)
    forms = [dx * dx, np.full(n, dx * dx), np.broadcast_to(np.float64(dx * dx), (n,)),
             np.full(2 * n, dx * dx)[::2]]
    types = {numba.typeof(op._prepare(pos, pos[:, 0], vol, h, "cubic", None, None,
                                      None)[3]) for vol in forms}
    assert types == {numba.typeof(np.zeros(n))}
    results = [op.laplacian("VISC-03", pos, pos[:, 0], vol, h) for vol in forms]
    assert all(np.array_equal(results[0], r) for r in results[1:])


def _deformed_lattice(dim, deform, n=14):
    """A lattice of n^dim sites mapped by the matrix ``deform`` (volume kept):
    centrosymmetric about every site, so the odd moments of the pair weights
    vanish there, but not isotropic.  Returns (pos, volume, h, targets)."""
    dx = 1.0 / n
    h = 1.3 * dx
    pad = int(np.ceil(op.support_radius("cubic", h) / dx * np.abs(deform).max())) + 2
    from harness import particles
    pos, inside = particles.lattice(n, dim, pad)
    return pos @ deform.T, dx**dim, h, np.flatnonzero(inside)


def _moments(pos, vol, h, i, dim):
    """Per Taylor, about particle i: VISC-01/03's M = sum w x x^T and VISC-04's
    M4 = sum q r^2 x x^T and Q = sum q x x x x, q = V F / (r^2 + eta^2),
    w = q r^2 (the weights of harness.operators, written out in NumPy)."""
    from harness.kernels import f_c, kernel_constants, kernel_id
    kc = kernel_constants(kernel_id("cubic"), h, dim)
    x = pos - pos[i]
    r2 = (x * x).sum(1)
    near = (r2 > 0) & (r2 < op.support_radius("cubic", h) ** 2)
    x, r2 = x[near], r2[near]
    q = vol * np.array([f_c(kc, np.sqrt(v)) for v in r2]) / (r2 + (op.ETA_FACTOR * h) ** 2)
    m = np.einsum("j,ja,jb->ab", q * r2, x, x)
    quartic = np.einsum("j,ja,jb,jc,jd->abcd", q, x, x, x, x)
    return m, quartic


# the deformations: a stretch along an axis, a stretch along a diagonal, a shear
DEFORMATIONS = {
    2: [np.diag([1.1, 1 / 1.1]),
        np.array([[1.1, 0.1], [0.1, 1.0]]) / np.sqrt(1.1 - 0.01),
        np.array([[1.0, 0.15], [0.0, 1.0]])],
    3: [np.diag([1.1, 1.0, 1 / 1.1]),
        np.array([[1.0, 0.15, 0.0], [0.0, 1.0, 0.1], [0.0, 0.0, 1.0]])],
}


@pytest.mark.parametrize("dim,k", [(2, 0), (2, 1), (2, 2), (3, 0), (3, 1)])
def test_corrected_models_on_a_deformed_lattice_follow_their_taylor_closed_forms(dim, k):
    """Off a lattice of cubic symmetry VISC-03 and VISC-04 are exact for a quadratic
    only if its Hessian H is isotropic.  Taylor about a particle whose neighbours sit
    symmetrically (any affine image of a lattice), with u_i - u_j = -(g.x + x^T H x/2):
    * VISC-01 = 2 sum w u_ij = -M : H;
    * VISC-03 = -d/tr M (2 sum w u_ij + 2 g.b), b = sum w x = 0: (d M / tr M) : H,
      i.e. the error (d M / tr M - I) : H, zero for H ~ I;
    * VISC-04 = -2 M4^{-1} : sum q x x u_ij = M4^{-1}_ab Q_abcd H_cd, exact for H ~ I
      because Q_abcc = M4_ab.
    A flow's strain leaves such layouts, and the Taylor-Green mode's Hessian has an
    off-diagonal part (d^2 u / dx dy = 4 pi^2 v), which these errors see.  For a
    pure d^2/dx dy Hessian VISC-01 and VISC-03 are off by 1.8-1.9 % of |H_xy| and
    VISC-04 by 1.0-1.1 % on the 2D diagonal stretch and shear, 1.05 and 0.67 % on the
    3D shear, and exact on the axis-aligned stretches (scratch runs)."""
    deform = DEFORMATIONS[dim][k]
    pos, vol, h, targets = _deformed_lattice(dim, deform)
    i = targets[len(targets) // 2]
    m, quartic = _moments(pos, vol, h, i, dim)
    mhat = dim * m / np.trace(m)
    rng = np.random.default_rng(5 + k)
    a = rng.normal(size=(dim, dim))
    hess = a + a.T                                   # an anisotropic Hessian
    g = rng.normal(size=dim)
    for hess_k, anisotropic in ((hess, True), (2.0 * np.eye(dim), False)):
        f = 0.5 * np.einsum("ja,ab,jb->j", pos, hess_k, pos) + pos @ g + 1.0
        lap = {mod: op.laplacian(mod, pos, f, vol, h, targets=np.array([i]))[i]
               for mod in ("VISC-01", "VISC-03", "VISC-04")}
        predicted = {"VISC-01": -np.sum(m * hess_k),   # w = q r^2: M is VISC-01's moment too
                     "VISC-03": np.sum(mhat * hess_k),
                     "VISC-04": np.einsum("ab,abcd,cd->", np.linalg.inv(m), quartic, hess_k)}
        scale = np.abs(hess_k).max()
        for mod in lap:
            assert abs(lap[mod] - predicted[mod]) < 1e-9 * scale, (mod, lap[mod], predicted[mod])
        err03 = abs(lap["VISC-03"] - np.trace(hess_k)) / scale
        err04 = abs(lap["VISC-04"] - np.trace(hess_k)) / scale
        if anisotropic:
            # the deformation's size, 0.1-0.15, leaves errors of 1e-3 to 1e-2: not round-off
            assert err03 > 1e-3 and err04 > 1e-4, (err03, err04)
        else:
            assert err03 < 1e-9 and err04 < 1e-9, (err03, err04)


def _third_moment(pos, vol, h, i, dim):
    """VISC-04's M = sum q r^2 x x^T and T = sum q x x x about particle i (q as in
    :func:`_moments`), with the neighbours found by distance."""
    from harness.kernels import f_c, kernel_constants, kernel_id
    kc = kernel_constants(kernel_id("cubic"), h, dim)
    x = pos - pos[i]
    r2 = (x * x).sum(1)
    near = (r2 > 0) & (r2 < op.support_radius("cubic", h) ** 2)
    x, r2 = x[near], r2[near]
    v = np.broadcast_to(vol, (len(pos),))[near]
    q = v * np.array([f_c(kc, np.sqrt(s)) for s in r2]) / (r2 + (op.ETA_FACTOR * h) ** 2)
    return np.einsum("j,ja,jb->ab", q * r2, x, x), np.einsum("j,ja,jb,jc->abc", q, x, x, x)


def _graded_lattice(n, dim, eps=0.3):
    """A padded lattice mapped by x -> x + eps sin(2 pi x) / (2 pi) on every axis: a
    smooth, monotone grading of the spacing by +-eps, with the volumes to match."""
    pos, inside, dx, h = make_lattice(n, dim)
    graded = pos + eps * np.sin(2 * np.pi * pos) / (2 * np.pi)
    vol = dx**dim * np.prod(1 + eps * np.cos(2 * np.pi * pos), axis=1)
    return graded, vol, inside, dx, h


@pytest.mark.parametrize("dim,n,layout", [(2, 24, "disordered"), (2, 24, "graded"),
                                          (3, 8, "disordered"), (3, 8, "graded")])
def test_visc04_of_a_linear_field_is_its_first_order_term_on_any_layout(dim, n, layout):
    """VISC-04 = -2 M^{-1} : sum_j q x x (u_i - u_j); for u = g . x + c the difference is
    -g . x exactly, so VISC-04 = 2 M^{-1}_ab T_abc g_c with T = sum q x x x: the
    first-order Taylor term, which VISC-03 removes with the corrected gradient and
    VISC-04 keeps.  It vanishes where the neighbourhood is centrosymmetric (a lattice
    and its affine images), not on disordered or graded particles."""
    if layout == "disordered":
        pos, inside, dx, h = make_lattice(n, dim, amplitude=0.5, seed=4)
        vol = np.full(len(pos), dx**dim)
    else:
        pos, vol, inside, dx, h = _graded_lattice(n, dim)
    g = np.array([1.5, -2.0, 0.7])[:dim]
    f = pos @ g + 0.3
    rows = np.flatnonzero(inside)[:: max(1, inside.sum() // 25)]
    lap = op.laplacian("VISC-04", pos, f, vol, h, targets=rows)
    for i in rows:
        m, t = _third_moment(pos, vol, h, i, dim)
        predicted = 2.0 * np.einsum("ab,abc,c->", np.linalg.inv(m), t, g)
        assert abs(lap[i] - predicted) < 1e-9 * np.linalg.norm(g) / dx, (i, lap[i], predicted)
    # not round-off: the first-order term is there to be seen
    assert np.abs(lap[rows]).max() > 1e-2 * np.linalg.norm(g), np.abs(lap[rows]).max()


def test_visc04_first_order_error_does_not_converge_on_a_smoothly_graded_lattice():
    """The first-order term on a smoothly graded layout: the neighbourhood's odd
    moment T / M is O(h |grad s| / s) (s the local spacing) and M^{-1} T g carries
    1/h, so VISC-04's error for a linear field is O(|grad s| / s |g|), the same at
    every n.  Measured (eps = 0.3, u = x, exact 0): RMS 0.135, 0.182, 0.204 over the
    interior at n = 20, 40, 80, approaching a limit, not falling; VISC-03 is exact
    there.  This is what a flow does to
    the layout (its strain varies smoothly): in Taylor-Green at 100² the term is
    +0.56 % of the vortex's Laplacian on the layout at t = 1, and with the lattice
    value (-0.11 %) it accounts for VISC-04's whole error there
    (docs/verification-flows.md)."""
    rms4, rms3 = [], []
    for n in (20, 40, 80):
        pos, vol, inside, dx, h = _graded_lattice(n, 2)
        f = pos[:, 0].copy()
        core = inside & (np.abs(pos - 0.5).max(axis=1) < 0.4)
        for model, out in (("VISC-04", rms4), ("VISC-03", rms3)):
            lap = op.laplacian(model, pos, f, vol, h, targets=np.flatnonzero(core))
            out.append(np.sqrt(np.mean(lap[core] ** 2)))
    assert min(rms4) > 1e-2, rms4                # the grading's size, far above round-off
    assert rms4[2] > 0.7 * rms4[0], rms4         # and it does not fall with n
    assert max(rms3) < 1e-8 * 80, rms3           # VISC-03: exact for linear fields
