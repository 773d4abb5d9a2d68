"""ISPH solver pieces: projection, PPE matrix, walls, shifting, checkpoints, blow-ups."""
import numpy as np
import pytest

from harness import operators as op
from harness import particles
from harness.isph import FlowState, Solver, SolverConfig, SolverDiverged, ppe, shifting, walls
from harness.kernels import kernel_constants, kernel_id, support_radius
from harness.neighbours import find_neighbours
from conftest import last_ppe_system


def periodic_box(n, amplitude=0.0, seed=1):
    dx = 1.0 / n
    h = 1.3 * dx
    pos, _ = particles.lattice(n, 2, pad=0)
    pos = particles.perturb(pos, dx, amplitude, seed) % 1.0
    nb = find_neighbours(pos, support_radius("cubic", h), period=(1.0, 1.0))
    return pos, dx, h, nb


def project(pos, dx, h, nb, u, source, corrected=False):
    vol = np.full(len(pos), dx * dx)
    wall = np.zeros(len(pos), dtype=bool)
    div = op.divergence(pos, u, vol, h, neighbours=nb, corrected=corrected)
    kc = kernel_constants(kernel_id("cubic"), h, 2)
    a, coupling, rows = ppe.assemble(pos, vol, wall, kc, (0.01 * h) ** 2, nb, nb.period)
    wall_term = ppe.wall_term(coupling, np.zeros(len(pos)))
    dt = 1e-3
    b = source(1.0, 0.01, dt, np.ones(len(pos)), div)
    p, ok = ppe.PressureSolver().solve(a, -b + wall_term, np.zeros(len(pos)), 0, singular=True)
    assert ok
    u_new = u - dt * op.gradient(pos, p, vol, h, neighbours=nb)
    div_new = op.divergence(pos, u_new, vol, h, neighbours=nb, corrected=corrected)
    return np.sqrt(np.mean(div**2)), np.sqrt(np.mean(div_new**2))


@pytest.mark.parametrize("amplitude", [0.0, 0.3])
def test_projection_reduces_divergence(amplitude):
    """Eq. 13 with the consistent sign removes > 90 % of a manufactured divergence;
    as printed ((alpha - 1) on the divergence term) it increases it."""
    pos, dx, h, nb = periodic_box(40, amplitude)
    u = np.stack([np.sin(2 * np.pi * pos[:, 0]), np.cos(2 * np.pi * pos[:, 1])], 1)
    before, after = project(pos, dx, h, nb, u, ppe.source)
    assert after < 0.1 * before
    before_p, after_p = project(pos, dx, h, nb, u, ppe.source_printed)
    assert after_p > before_p
    # the corrected divergence (SolverConfig.divergence) with the same PPE matrix
    before_c, after_c = project(pos, dx, h, nb, u, ppe.source, corrected=True)
    assert after_c < 0.1 * before_c


def test_ppe_matrix_is_minus_the_visc01_laplacian():
    pos, dx, h, nb = periodic_box(24, 0.5)
    vol = np.full(len(pos), dx * dx)
    kc = kernel_constants(kernel_id("cubic"), h, 2)
    a, _, _ = ppe.assemble(pos, vol, np.zeros(len(pos), bool), kc, (0.01 * h) ** 2, nb,
                           nb.period)
    p = np.sin(2 * np.pi * pos[:, 0]) * np.cos(4 * np.pi * pos[:, 1])
    lap = op.laplacian("VISC-01", pos, p, vol, h, neighbours=nb)
    assert np.abs(a @ p + lap).max() < 1e-12 * np.abs(lap).max()
    assert abs(a - a.T).max() < 1e-12 * abs(a).max()  # symmetric: CG applies


@pytest.mark.parametrize("layout", ["channel", "channel, solved walls", "3d box"])
def test_the_ppe_assembly_sums_the_source_terms_the_operators_give(layout):
    """ppe.assemble with a velocity: the same matrix (bit for bit) and, from the same
    pass over the pairs, Eq. 4's divergence and Eq. 1's sum of f = 1 at the fluid
    particles as operators.divergence and operators.interpolate give them (to
    round-off), NaN at the walls; on disordered fluid, where neither is trivial."""
    rng = np.random.default_rng(11)
    if layout == "3d box":
        n, dim = 10, 3
        dx = 1.0 / n
        pos, _ = particles.lattice(n, dim, pad=0)
        pos = particles.perturb(pos, dx, 0.3, 2) % 1.0
        wall, period = np.zeros(len(pos), bool), (1.0, 1.0, 1.0)
    else:
        pos, wall, dx = channel()
        dim, period = 2, (1.0, 0.0)
        pos[~wall] += rng.uniform(-0.2, 0.2, (int((~wall).sum()), 2)) * dx
    h = 1.3 * dx
    vol = np.full(len(pos), dx**dim)
    kc = kernel_constants(0, h, dim)
    nb = find_neighbours(pos, support_radius("cubic", h) + 0.2 * dx, period=period)
    solved = None
    if layout.endswith("solved walls"):
        solved = ppe.wall_rows(pos, vol, wall, 1.0, np.array([0.0, -1.0]), kc,
                               (0.01 * h) ** 2, nb, nb.period)[0]
        assert solved.any()
    u = rng.standard_normal((len(pos), dim))
    bare = ppe.assemble(pos, vol, wall, kc, (0.01 * h) ** 2, nb, nb.period, solved)
    a, coupling, rows, div, dens = ppe.assemble(pos, vol, wall, kc, (0.01 * h) ** 2, nb,
                                                nb.period, solved, velocity=u)
    for m, m_bare in zip((a, coupling), bare[:2]):
        assert (m != m_bare).nnz == 0 and np.array_equal(m.indptr, m_bare.indptr)
    assert np.array_equal(rows, bare[2])
    fluid = ~wall
    div_ref = op.divergence(pos, u, vol, h, neighbours=nb, targets=fluid)
    dens_ref = op.interpolate(pos, np.ones(len(pos)), vol, h, neighbours=nb)
    assert np.abs(div[fluid] - div_ref[fluid]).max() <= 1e-13 * np.abs(div_ref[fluid]).max()
    assert np.abs(dens[fluid] - dens_ref[fluid]).max() <= 1e-14
    assert np.abs(dens[fluid] - 1.0).max() > 1e-3
    assert np.isnan(div[wall]).all() and np.isnan(dens[wall]).all()
    with pytest.raises(ValueError, match="velocity"):
        ppe.assemble(pos, vol, wall, kc, (0.01 * h) ** 2, nb, nb.period, velocity=u[:, :1])


def test_ppe_matrices_hold_no_pairs_of_the_neighbour_skin():
    """The solver's neighbour lists reach a skin beyond the kernel support; the PPE
    matrices built from them are the ones built from the bare support (the same
    operator) and store none of the skin's zero pairs, which the AMG smoother would
    otherwise sweep over."""
    pos, wall, dx = channel(20)
    pos = pos.copy()
    fluid = ~wall
    pos[fluid] += np.random.default_rng(3).uniform(-0.2, 0.2, (int(fluid.sum()), 2)) * dx
    h = 1.3 * dx
    vol = np.full(len(pos), dx * dx)
    kc = kernel_constants(kernel_id("cubic"), h, 2)
    built = {}
    for skin in (0.0, 0.2):
        nb = find_neighbours(pos, support_radius("cubic", h) + skin * dx, period=(1.0, 0.0))
        built[skin] = ppe.assemble(pos, vol, wall, kc, (0.01 * h) ** 2, nb, nb.period)
    for m_bare, m_skin in zip(built[0.0][:2], built[0.2][:2]):
        assert m_skin.nnz == m_bare.nnz and (m_skin.data != 0).all()
        # the diagonal sums the same pairs in another order: round-off
        assert abs(m_skin - m_bare).max() <= 1e-14 * abs(m_bare).max()


def channel(n=20):
    """The channel cases' layout: fluid on [0,1) x (0,1) periodic in x, wall layers
    below y = 0 and above y = 1."""
    from harness.cases.channel import channel_layout

    pos, wall = channel_layout(n)
    return pos, wall, 1.0 / n


def test_ghost_velocity_no_slip():
    pos, wall, dx = channel()
    h = 1.3 * dx
    nb = find_neighbours(pos, support_radius("cubic", h), period=(1.0, 0.0))
    kc = kernel_constants(0, h, 2)
    vel = np.zeros_like(pos)
    vel[~wall, 0] = 0.7
    out = np.empty_like(vel)
    walls.ghost_velocity(pos, vel, wall, kc, nb.indptr, nb.indices, nb.period, out)
    # wall particles with fluid within the support (2.6 dx): the first two layers
    near = wall & (np.abs(pos[:, 1] - 0.5) < 0.5 + 2.0 * dx)
    assert np.allclose(out[near, 0], -0.7)      # 2 * 0 - 0.7: the wall velocity is 0
    assert np.array_equal(out[~wall], vel[~wall])
    vel[wall, 0] = 0.7                          # a wall moving with the fluid: no shear
    walls.ghost_velocity(pos, vel, wall, kc, nb.indptr, nb.indices, nb.period, out)
    lap = op.laplacian("VISC-03", pos, out, dx * dx, h, neighbours=nb, targets=~wall)
    assert np.abs(lap[~wall]).max() < 1e-9


def test_wall_pressure_hydrostatic():
    pos, wall, dx = channel(30)
    h = 1.3 * dx
    g = 9.81
    nb = find_neighbours(pos, support_radius("cubic", h), period=(1.0, 0.0))
    kc = kernel_constants(0, h, 2)
    p = g * (1.0 - pos[:, 1])
    p[wall] = 0.0
    walls.wall_pressure(pos, p, wall, 1.0, np.array([0.0, -g]), kc, nb.indptr, nb.indices,
                        nb.period)
    bottom = wall & (pos[:, 1] < 0) & (pos[:, 1] > -2.0 * dx)  # layers with fluid in reach
    exact = g * (1.0 - pos[bottom, 1])
    assert np.abs(p[bottom] / exact - 1).max() < 0.005  # linear field: exact up to Shepard


def test_shifting_leaves_a_lattice_alone_and_regularises_disorder():
    pos, dx, h, nb = periodic_box(30)
    vel = np.ones_like(pos)
    fluid = np.ones(len(pos), dtype=bool)
    dr, at_clip = shifting.shift_vectors(pos, vel, fluid, dx * dx, h, 1e-2, 2.0, 0.1 * dx,
                                         kernel="cubic", neighbours=nb)
    assert np.abs(dr).max() < 1e-12 * dx and at_clip == 0
    pos, dx, h, nb = periodic_box(30, amplitude=0.6, seed=4)
    from scipy.spatial import cKDTree

    def spread(p):
        d, _ = cKDTree(p % 1.0, boxsize=1.0).query(p % 1.0, k=2)
        return d[:, 1].std() / dx

    before = spread(pos)
    clipped = []
    for _ in range(10):
        nb = find_neighbours(pos, support_radius("cubic", h), period=(1.0, 1.0))
        dr, at_clip = shifting.shift_vectors(pos, vel, fluid, dx * dx, h, 1e-2, 20.0,
                                             0.1 * dx, kernel="cubic", neighbours=nb)
        length = np.linalg.norm(dr, axis=1)
        assert length.max() <= 0.1 * dx * (1 + 1e-12)
        assert at_clip == np.count_nonzero(length >= 0.1 * dx * (1 - 1e-9))
        clipped.append(at_clip)
        pos = (pos + dr) % 1.0
    assert spread(pos) < 0.7 * before
    # A = 20 puts most shifts at the clip; the count is checked where it is partial
    assert any(0 < c < len(pos) for c in clipped), clipped


def test_fickian_shift_per_unit_time_grows_with_n_in_units_of_dx():
    """Lind's D = A h |u| dt: a particle moves A h |u| |grad C| per unit time, and
    h |grad C| depends on the layout's shape only.  Rows sliding past each other
    (every other row offset by 0.3 dx, as in Couette) at n and 2n therefore move
    the same distance per unit time, twice as many dx at 2n: the shift's disorder
    per unit flow time grows with resolution (docs/verification-flows.md, Couette)."""
    moved = {}
    for n in (20, 40):
        dx = 1.0 / n
        h = 1.3 * dx
        pos, _ = particles.lattice(n, 2, pad=0)
        odd = np.round(pos[:, 1] / dx - 0.5).astype(int) % 2 == 1
        pos[odd, 0] += 0.3 * dx
        pos %= 1.0
        nb = find_neighbours(pos, support_radius("cubic", h), period=(1.0, 1.0))
        vel = np.zeros_like(pos)
        vel[:, 0] = 1.0
        fluid = np.ones(len(pos), dtype=bool)
        dt = 1e-4
        dr, _ = shifting.shift_vectors(pos, vel, fluid, np.full(len(pos), dx * dx), h, dt,
                                       2.0, np.inf, kernel="cubic", neighbours=nb)
        per_time = np.linalg.norm(dr, axis=1) / dt
        assert per_time.min() > 0.0                  # sliding rows are not a fixed point
        moved[n] = (per_time.max(), per_time.max() / dx)
    assert moved[40][0] == pytest.approx(moved[20][0], rel=1e-6)   # same distance ...
    assert moved[40][1] == pytest.approx(2 * moved[20][1], rel=1e-6)  # ... twice the dx


@pytest.mark.parametrize("amplitude", [0.0, 0.5])
def test_second_order_carry_removes_the_anti_diffusion_of_the_first_order_one(amplitude):
    """The carried velocity against the field at the shifted position, for the
    Taylor-Green field (periodic box, 40^2, shifts of 0.09 dx -- the solver's clip --
    in random directions).  The first-order carry drops (1/2) dr.H.dr, whose mean
    over directions is (|dr|^2/4) lap u = -(|dr|^2 |k|^2/4) u: a bias along u that
    adds energy (anti-diffusion).  Its measured projection on u must be that value
    (within 10 %; measured 0.98-0.99 of it on the lattice and on 0.5 dx disorder),
    and the second-order carry must remove it (below 5 %; measured < 1 %).  The
    pointwise error is dominated by the gradient's own error, whose sign follows
    dr, so it averages out and is not what is tested."""
    pos, dx, h, nb = periodic_box(40, amplitude=amplitude, seed=3)

    def tg(p):
        x, y = p.T
        return np.stack([-np.cos(2 * np.pi * x) * np.sin(2 * np.pi * y),
                         np.sin(2 * np.pi * x) * np.cos(2 * np.pi * y)], 1)

    rng = np.random.default_rng(7)
    ang = rng.uniform(0, 2 * np.pi, len(pos))
    dr = 0.09 * dx * np.stack([np.cos(ang), np.sin(ang)], 1)
    fluid = np.ones(len(pos), dtype=bool)
    exact = tg(pos + dr)
    predicted = (0.09 * dx) ** 2 * 8 * np.pi**2 / 4  # |dr|^2 |k|^2 / 4, |k|^2 = 8 pi^2
    bias = {}
    for order in (1, 2):
        u = shifting.carry_velocity(pos, tg(pos), dr, fluid, dx * dx, h, kernel="cubic",
                                    neighbours=nb, order=order)
        bias[order] = ((u - exact) * exact).sum(1).mean() / (exact**2).sum(1).mean()
    assert 0.9 < bias[1] / predicted < 1.1
    assert abs(bias[2]) < 0.05 * predicted
    with pytest.raises(ValueError, match="order"):
        shifting.carry_velocity(pos, tg(pos), dr, fluid, dx * dx, h, kernel="cubic",
                                neighbours=nb, order=3)


def test_second_order_carry_stays_first_order_next_to_walls():
    """Channel (n = 20, walls at rest, Adami ghost velocities), u = (y (1 - y), 0),
    shifts of 0.09 dx in random directions.  Next to the walls the Hessian would see
    the ghosts' mirrored curvature (d2u/dy2 = +4.1 instead of -2 on the first row), so
    the second-order term is left out within two neighbour hops of a wall: there the
    carry equals the first-order one exactly; everywhere else the quadratic profile is
    carried to round-off, while the first-order carry is off by (1/2) dr_y^2 * 2."""
    pos, wall, dx = channel()
    h = 1.3 * dx
    nb = find_neighbours(pos, support_radius("cubic", h) + 0.2 * dx, period=(1.0, 0.0))
    kc = kernel_constants(0, h, 2)
    fluid = ~wall
    vel = np.zeros_like(pos)
    vel[fluid, 0] = pos[fluid, 1] * (1 - pos[fluid, 1])
    u_ext = np.empty_like(vel)
    walls.ghost_velocity(pos, vel, wall, kc, nb.indptr, nb.indices, nb.period, u_ext)
    rng = np.random.default_rng(5)
    ang = rng.uniform(0, 2 * np.pi, len(pos))
    dr = np.where(fluid[:, None], 0.09 * dx * np.stack([np.cos(ang), np.sin(ang)], 1), 0.0)
    y = pos[:, 1] + dr[:, 1]
    exact = y * (1 - y)
    first, second = (shifting.carry_velocity(pos, u_ext, dr, fluid, dx * dx, h,
                                             kernel="cubic", neighbours=nb, order=o)[:, 0]
                     for o in (1, 2))
    near = shifting.near_walls(fluid, nb, pos=pos, reach=support_radius("cubic", h))
    inner = fluid & ~near
    # the near-wall set is the first rows: within the two hops' reach of the walls
    assert near.any() and inner.any()
    assert np.abs(pos[near, 1] - 0.5).min() > 0.5 - 2 * 2.6 * dx
    assert np.array_equal(second[near], first[near])
    assert np.abs(second[inner] - exact[inner]).max() < 1e-12
    assert np.abs(first[inner] - exact[inner]).max() > 0.5 * (0.09 * dx) ** 2 * 0.5


def test_the_carry_band_next_to_walls_does_not_depend_on_the_lists_skin():
    """The band the second-order carry leaves at first order is two hops within the
    kernel support of a wall, whatever skin the list carries: the solver sizes its
    skin from the flow (Solver._next_skin), and results must not follow.  Counted by
    list hops instead, a wider skin takes in more rows."""
    pos, wall, dx = channel()
    fluid = ~wall
    support = support_radius("cubic", 1.3 * dx)
    bands, by_hops = {}, {}
    for skin in (0.0, 0.2, 0.4, 1.0):
        nb = find_neighbours(pos, support + skin * dx, period=(1.0, 0.0))
        bands[skin] = shifting.near_walls(fluid, nb, pos=pos, reach=support)
        by_hops[skin] = shifting.near_walls(fluid, nb)
    for skin in (0.2, 0.4, 1.0):
        assert np.array_equal(bands[skin], bands[0.0])
    assert np.array_equal(by_hops[0.0], bands[0.0])
    assert by_hops[1.0].sum() > bands[0.0].sum()
    # the band: within two supports of the innermost wall row, and every fluid
    # particle within one support of it (a wall particle lies straight below)
    depth = np.minimum(pos[:, 1], 1.0 - pos[:, 1])
    edge = depth[wall].max()
    assert depth[bands[0.0]].max() < edge + 2 * support
    assert bands[0.0][fluid & (depth < edge + support)].all()


def test_the_carry_band_is_two_support_hops_from_a_wall_across_a_periodic_wrap():
    """A wall block at x < 0.1 in a periodic box: the fluid across the wrap (x near 1)
    is in the band too, and the band is exactly the fluid within two hops of the
    kernel support of a wall (scipy's periodic k-d tree as the reference), from a
    list with a wide skin; without the minimum image the wrapped side drops out."""
    from scipy.spatial import cKDTree

    n = 20
    dx = 1.0 / n
    support = support_radius("cubic", 1.3 * dx)
    pos, _ = particles.lattice(n, 2, pad=0)
    pos = particles.perturb(pos, dx, 0.3, 4) % 1.0
    wall = (pos[:, 0] < 0.1) & (np.abs(pos[:, 1] - 0.5) < 0.1)
    fluid = ~wall
    nb = find_neighbours(pos, support + 1.0 * dx, period=(1.0, 1.0))
    band = shifting.near_walls(fluid, nb, pos=pos, reach=support)
    tree = cKDTree(pos, boxsize=1.0)
    mark = wall.copy()
    for _ in range(2):
        hits = tree.query_ball_point(pos[mark], support * (1 - 1e-12))
        mark = mark.copy()
        mark[np.unique(np.concatenate([np.asarray(h, dtype=int) for h in hits]))] = True
    assert np.array_equal(band, mark & fluid)
    assert band[pos[:, 0] > 0.85].any()                  # across the wrap
    with pytest.raises(ValueError, match="both pos and reach"):
        shifting.near_walls(fluid, nb, pos=pos)


def test_the_second_order_carry_does_not_depend_on_the_lists_skin():
    """The whole carry next to walls, on a disordered channel, from lists with no skin
    and with a skin of 1 dx: the same velocities to round-off (the sums run in
    another order).  Had the band counted list hops, the wider list's band would
    leave more rows at first order, 0.5 dr . H . dr apart (about 1e-5 here)."""
    pos, wall, dx = channel()
    rng = np.random.default_rng(8)
    fluid = ~wall
    pos[fluid] += rng.uniform(-0.2, 0.2, (int(fluid.sum()), 2)) * dx
    h = 1.3 * dx
    support = support_radius("cubic", h)
    vel = np.zeros_like(pos)
    vel[fluid, 0] = pos[fluid, 1] * (1 - pos[fluid, 1])
    ang = rng.uniform(0, 2 * np.pi, len(pos))
    dr = np.where(fluid[:, None], 0.09 * dx * np.stack([np.cos(ang), np.sin(ang)], 1), 0.0)
    carried = {}
    for skin in (0.0, 1.0):
        nb = find_neighbours(pos, support + skin * dx, period=(1.0, 0.0))
        u_ext = np.empty_like(vel)
        walls.ghost_velocity(pos, vel, wall, kernel_constants(0, h, 2), nb.indptr,
                             nb.indices, nb.period, u_ext)
        carried[skin] = shifting.carry_velocity(pos, u_ext, dr, fluid, dx * dx, h,
                                                kernel="cubic", neighbours=nb, order=2)
        by_hops = shifting.near_walls(fluid, nb)
    assert np.abs(carried[1.0] - carried[0.0]).max() < 1e-13
    assert by_hops.sum() > shifting.near_walls(fluid, nb, pos=pos, reach=support).sum()


def test_shift_saturates_at_the_clip_when_its_diffusion_number_is_large():
    """The Fickian shift is explicit diffusion with number sigma = A |u| dt / h.
    At the CFL step with A = 20 (sigma = 5) a Taylor-Green run shifts many
    particles by the full clip, every step: the clip, not the Fickian law, then
    sets the shift.  At sigma = 0.3 no shift reaches the clip."""
    fractions = {}
    for dt in (None, 0.001):
        cfg = tg_config(20, dt=dt, shift_a=20.0)
        solver = Solver(cfg, taylor_green_state(20))
        solver.run(0.2)
        fractions[cfg.shift_number()] = np.mean(solver.state.series["shift_clipped"])
    (s_small, f_small), (s_large, f_large) = sorted(fractions.items())
    assert s_large == pytest.approx(5.0) and s_small == pytest.approx(0.3, rel=0.1)
    assert f_large > 0.05
    assert f_small == 0.0


def test_alpha_as_printed_or_as_a_fixed_relaxation_time():
    """Eq. 13's alpha: "step" keeps the paper's 0.01 at every dt; "time" keeps it at
    the limit step and scales it with dt below, so alpha/dt -- the density term's
    weight per unit time -- is the same at every smaller step.  At the limit step
    the two agree exactly, so default-step runs do not depend on the choice."""
    step = SolverConfig(model="VISC-01", dx=0.02, nu=0.01)
    timed = SolverConfig(model="VISC-01", dx=0.02, nu=0.01, alpha_scaling="time")
    limit = step.limit_step()
    assert limit == step.time_step() == pytest.approx(min(0.25 * 0.026, 0.125 * 0.026**2 / 0.01))
    assert step.alpha_effective(limit / 4) == 0.01
    assert timed.alpha_effective(limit) == step.alpha_effective(limit) == 0.01
    assert timed.alpha_effective(limit / 4) == pytest.approx(0.0025)
    assert timed.alpha_effective(2 * limit) == 0.01
    rates = [timed.alpha_effective(dt) / dt for dt in (limit / 2, limit / 8)]
    assert rates[0] == pytest.approx(rates[1])
    with pytest.raises(ValueError, match="alpha_scaling"):
        SolverConfig(model="VISC-01", dx=0.02, nu=0.01, alpha_scaling="never")


def test_advective_alpha_scales_below_the_cfl_step_only():
    """"advective" keeps alpha at the CFL step cfl h / u_ref and scales it below,
    also where the viscous limit sets the step (nu = 1, dx = 1/40: the viscous step
    is 1/62 of the CFL step, so alpha there is 0.01 / 62); "time" would keep the
    full alpha at that viscous step."""
    kw = dict(model="VISC-03", dx=1 / 40, nu=1.0)
    adv = SolverConfig(**kw, alpha_scaling="advective")
    timed = SolverConfig(**kw, alpha_scaling="time")
    h = 1.3 / 40
    assert adv.advective_step() == pytest.approx(0.25 * h)
    assert adv.limit_step() == pytest.approx(0.125 * h**2)
    dt = adv.time_step()
    assert timed.alpha_effective(dt) == 0.01
    assert adv.alpha_effective(dt) == pytest.approx(0.01 * 0.125 * h / 0.25)
    assert adv.alpha_effective(adv.advective_step()) == 0.01
    # a CFL-limited flow (Taylor-Green at Re = 100, 50^2) is the same under all three
    tg = dict(model="VISC-03", dx=0.02, nu=0.01)
    step_tg = SolverConfig(**tg).time_step()
    assert step_tg == SolverConfig(**tg).advective_step()
    assert {SolverConfig(**tg, alpha_scaling=a).alpha_effective(step_tg)
            for a in ("step", "time", "advective")} == {0.01}


def test_printed_alpha_at_the_viscous_step_drives_normal_flow_in_couette():
    """Why "advective" exists (see SolverConfig.alpha_effective).  Couette start-up
    at n = 40 (nu = 1, shifting on): a parallel flow, so every normal velocity is
    spurious.  Rows sliding past the resting wall rows change the summation
    density near the walls by ~1 % at incompressible spacing; Eq. 13's alpha at
    the viscous step (1/62 of the CFL step) turns that into normal velocities
    several times those with the relaxation time of the CFL step.  Measured to
    t = 0.1: max |v| 1.5e-2 against 3.8e-3 (alpha = 0: 3.7e-3)."""
    from harness.cases.channel import CouetteCase

    def vy_max(scaling):
        cfg, state, domain = CouetteCase(model="VISC-03", n=40, alpha_scaling=scaling).setup()
        s = Solver(cfg, state, domain=domain, series_every=100)
        s.run(0.1)
        return float(np.abs(s.state.velocity[s.fluid, 1]).max())

    printed, advective = vy_max("step"), vy_max("advective")
    # 2x: the measured ratio is 4; either variant's v at t = 0.1 is already >> round-off
    assert printed > 2.0 * advective
    assert advective < 1e-2


def test_steady_couette_is_a_fixed_point_only_with_the_corrected_divergence():
    """Couette's steady profile u = (y, 0) as the start (n = 20, no shifting, mirror
    ghosts, alpha = 0): the viscous term is zero (VISC-03, linear ghosts), so only the
    PPE can move it.  As rows slide, Eq. 4 sees a divergence of about 1 % of the shear
    (test_plain_divergence_of_a_shear_on_sliding_rows_is_not_zero) and the projection
    answers it with normal velocities; with the corrected divergence the profile stays.
    Measured to t = 0.1: max |v| 3.1e-3 with Eq. 4, 5.6e-6 corrected."""
    from dataclasses import replace

    from harness.cases.channel import WALLS, CouetteCase

    def vy_max(divergence):
        case = CouetteCase(model="VISC-03", n=20, shift_a=0.0, wall_ghost="mirror",
                           divergence=divergence)
        cfg, state, domain = case.setup()
        cfg = replace(cfg, alpha=0.0)
        f = ~state.is_wall
        state.velocity[f, 0] = state.pos[f, 1]
        s = Solver(cfg, state, domain=domain, series_every=100, wall_geometry=WALLS)
        s.run(0.1)
        return float(np.abs(s.state.velocity[f, 1]).max())

    plain, corrected = vy_max("plain"), vy_max("corrected")
    # 1e-4 of U: 20 times the measured corrected value, 30 times below Eq. 4's
    assert corrected < 1e-4 < plain


def test_the_ppe_uses_the_scaled_alpha():
    """One step of a disordered periodic box at dt = limit/10: the pressure with
    alpha_scaling = "time" equals the pressure of a run with alpha = 0.001 as
    printed, and differs from alpha = 0.01 as printed."""
    pos, dx, h, _ = periodic_box(16, amplitude=0.3, seed=2)
    vel = np.zeros_like(pos)
    base = dict(model="VISC-03", dx=dx, nu=0.01, period=(1.0, 1.0), shifting=False)
    dt = SolverConfig(**base).limit_step() / 10

    def pressure(**kw):
        s = Solver(SolverConfig(**base, dt=dt, **kw),
                   FlowState(pos.copy(), vel.copy(), np.zeros(len(pos), bool)))
        s.state.density_ref = np.ones(len(pos)) * s.state.density_ref.mean()
        s.step()
        return s.state.pressure

    timed = pressure(alpha_scaling="time")
    assert np.allclose(timed, pressure(alpha=0.001), rtol=1e-6, atol=1e-12)
    assert not np.allclose(timed, pressure(alpha=0.01), rtol=1e-2)


def taylor_green_state(n):
    pos, _ = particles.lattice(n, 2, pad=0)
    x, y = pos.T
    vel = np.stack([-np.cos(2 * np.pi * x) * np.sin(2 * np.pi * y),
                    np.sin(2 * np.pi * x) * np.cos(2 * np.pi * y)], 1)
    return FlowState(pos, vel, np.zeros(len(pos), dtype=bool))


def tg_config(n, **kw):
    return SolverConfig(model="VISC-03", dx=1.0 / n, nu=0.01, period=(1.0, 1.0), **kw)


def test_checkpoint_resume_equals_uninterrupted_run(tmp_path):
    # renumbering on the checkpoint's step and between: both runs renumber alike
    cfg = tg_config(16, amg_every=5, reorder_every=5)
    full = Solver(cfg, taylor_green_state(16))
    for _ in range(22):  # not ending on a renumbering, which would sort both alike
        full.step()
    ck = tmp_path / "ck.npz"
    first = Solver(cfg, taylor_green_state(16), checkpoint=ck, checkpoint_every=10)
    first.run(10 * first.dt)                     # writes the checkpoint at step 10
    del first                                    # "killed"
    second = Solver.resume(cfg, taylor_green_state(16), ck, checkpoint_every=10)
    assert second.state.step == 10
    leg1 = second.state.wall_s                   # the first leg's wall time, carried over
    cpu1 = second.state.cpu_s                    # and its CPU and phase times
    ppe1 = second.timers["ppe_solve"]
    assert leg1 > 0 and cpu1 > 0 and ppe1 > 0 and second.state.timers_from_step == 0
    second.run(22 * second.dt)
    assert second.state.wall_s > leg1 and second.state.cpu_s > cpu1
    assert second.timers["ppe_solve"] > ppe1
    assert second.cpu_per_step == pytest.approx(second.state.cpu_s / 22)
    a, b = full.state, second.state
    assert b.step == 22 and a.t == pytest.approx(b.t, rel=1e-14)
    assert np.allclose(a.pos, b.pos, rtol=0, atol=1e-12)
    assert np.allclose(a.velocity, b.velocity, rtol=0, atol=1e-10)
    assert a.series["kinetic_energy"][-1] == pytest.approx(b.series["kinetic_energy"][-1],
                                                            rel=1e-10)


def test_a_killed_run_resumes_bit_for_bit_from_any_checkpoint(tmp_path):
    """A run that writes checkpoints every 10 steps, uninterrupted to step 27, against
    the same run killed after step 10 or 20 and resumed: every array and series the
    same bit for bit.  The checkpoints fall between renumberings (reorder_every = 100):
    the run searches neighbours afresh after each checkpoint, as the resumed run must,
    where it would otherwise reuse the list it carries (the two then agreed only to
    round-off)."""
    cfg = tg_config(24, amg_every=10)
    whole = Solver(cfg, taylor_green_state(24), checkpoint=tmp_path / "whole.npz",
                   checkpoint_every=10)
    whole.run(27 * whole.dt)
    for killed_at in (10, 20):
        ck = tmp_path / f"ck{killed_at}.npz"
        first = Solver(cfg, taylor_green_state(24), checkpoint=ck, checkpoint_every=10)
        first.run(killed_at * first.dt)
        del first
        resumed = Solver.resume(cfg, taylor_green_state(24), ck, checkpoint_every=10)
        assert resumed.state.step == killed_at
        resumed.run(27 * resumed.dt)
        a, b = whole.state, resumed.state
        assert b.step == 27
        for name in ("pos", "velocity", "pressure"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
        for key in ("kinetic_energy", "max_div", "ppe_iterations", "shift_clipped"):
            assert a.series[key] == b.series[key], key


def _by_position(state):
    """The fluid particles' positions and velocities, sorted by position."""
    f = state.fluid
    order = np.lexsort(np.round(state.pos[f], 9).T)
    return state.pos[f][order], state.velocity[f][order]


def test_renumbering_brings_neighbours_together_and_keeps_the_flow():
    """Solver.reorder renumbers only the fluid particles, in cell order: on a scrambled
    cavity the median index distance of a neighbour pair falls from about a third of
    the particles to a few cell rows' worth, and a run that renumbers every 10 steps is
    the same flow as one that never does (the same particles at the same places with
    the same velocities, to round-off)."""
    from harness.cases.cavity import cavity_layout
    from harness.cases.isph_common import initial_state

    n = 30
    pos, vel, wall = cavity_layout(n)
    slots = np.flatnonzero(~wall)
    scramble = np.arange(len(pos))
    scramble[slots] = np.random.default_rng(2).permutation(slots)
    pos, vel = pos[scramble], vel[scramble]
    # a reference density that differs from particle to particle, so that it too must
    # move with its particle (the lattice's own is uniform and would not show it)
    density_ref = 1.0 + 0.01 * np.random.default_rng(4).standard_normal(len(pos))
    runs = {}
    for every in (0, 10):
        cfg = SolverConfig(model="VISC-01", dx=1.0 / n, nu=1e-2, dt=2e-3, reorder_every=every)
        state = initial_state(pos.copy(), vel.copy(), wall)
        state.density_ref = density_ref.copy()
        runs[every] = Solver(cfg, state)

    def spread(state):
        nb = find_neighbours(state.pos, runs[10].radius)
        rows = np.repeat(np.arange(len(state.pos)), np.diff(nb.indptr))
        both = state.fluid[rows] & state.fluid[nb.indices]
        return np.median(np.abs(rows - nb.indices)[both])

    before = spread(runs[10].state)
    walls_before = runs[10].state.pos[wall].copy()
    runs[10].reorder()
    after = spread(runs[10].state)
    assert before > len(slots) / 5 and after < 4 * n
    assert np.array_equal(runs[10].state.pos[wall], walls_before)
    for s in runs.values():
        for _ in range(20):
            s.step()
    (p0, u0), (p1, u1) = _by_position(runs[0].state), _by_position(runs[10].state)
    assert np.abs(p0 - p1).max() < 1e-12
    assert np.abs(u0 - u1).max() < 1e-9 * np.abs(u0).max()
    with pytest.raises(ValueError, match="reorder_every must be an integer >= 0"):
        SolverConfig(model="VISC-01", dx=0.1, nu=1.0, reorder_every=-1)
    with pytest.raises(ValueError, match="amg_every must be an integer >= 1"):
        SolverConfig(model="VISC-01", dx=0.1, nu=1.0, amg_every=0)


def test_a_renumbering_rebuilds_the_ppe_hierarchy(monkeypatch):
    """After Solver.reorder the next PPE solve builds a new hierarchy, also off the
    rebuild steps: the old one was built for the old numbering."""
    from harness.cases.cavity import cavity_layout
    from harness.cases.isph_common import initial_state

    n = 50
    assert n * n > ppe.AMG_MIN
    pos, vel, wall = cavity_layout(n)
    cfg = SolverConfig(model="VISC-01", dx=1.0 / n, nu=1e-3, dt=2e-3, reorder_every=0)
    s = Solver(cfg, initial_state(pos, vel, wall), series_every=1)
    builds = []
    build = ppe._amg_hierarchy
    monkeypatch.setattr(ppe, "_amg_hierarchy", lambda a, m: builds.append(1) or build(a, m))
    for _ in range(3):
        s.step()
    assert len(builds) == 1  # the first step's; amg_every = 10
    s.reorder()
    s.step()
    assert len(builds) == 2


def test_cpu_time_of_a_checkpoint_older_than_cpu_timing_counts_from_its_step(tmp_path):
    """A checkpoint written before CPU and phase timers were checkpointed (the cylinder's
    step-3,000 ones): the CPU time per step is taken over the steps after it, never
    divided by steps it did not time; the wall time of the older legs is still carried."""
    cfg = tg_config(16, amg_every=5)
    ck = tmp_path / "ck.npz"
    first = Solver(cfg, taylor_green_state(16), checkpoint=ck, checkpoint_every=5)
    first.run(5 * first.dt)
    with np.load(ck) as z:
        old = {k: z[k] for k in z.files
               if k not in ("cpu_s", "timers_from_step") and not k.startswith("timer_")}
    np.savez(ck, **old)
    second = Solver.resume(cfg, taylor_green_state(16), ck, checkpoint_every=5)
    assert second.state.cpu_s == 0.0 and second.state.timers_from_step == 5
    assert not second.timers
    assert np.isnan(second.cpu_per_step)
    second.run(10 * second.dt)
    assert second.state.cpu_s > 0
    assert second.cpu_per_step == pytest.approx(second.state.cpu_s / 5)
    assert second.state.wall_s > float(old["wall_s"]) > 0


def test_ppe_iterations_per_step_counts_every_step_also_across_a_resume(tmp_path,
                                                                        ppe_solves):
    """The record's CG iterations per step sum every solve of every step, where the
    series samples only every series_every-th step (on the cavity's 10 = amg_every,
    always the step furthest from a rebuild); the count is checkpointed, and a
    checkpoint written before it was kept counts from its own step."""
    from harness.cases.isph_common import solver_metrics

    solves = ppe_solves
    cfg = tg_config(16, amg_every=5)
    ck = tmp_path / "ck.npz"
    first = Solver(cfg, taylor_green_state(16), series_every=4, checkpoint=ck,
                   checkpoint_every=5)
    first.run(7 * first.dt)   # "killed" two steps after its checkpoint at step 5
    second = Solver.resume(cfg, taylor_green_state(16), ck, series_every=4,
                           checkpoint_every=5)
    second.run(13 * second.dt)
    # steps 6 and 7 ran twice; only the resumed run's count is the record's
    counted = solves[:5] + solves[7:]
    assert len(counted) == 13 and second.state.ppe_iterations == sum(counted) > 0
    rec = solver_metrics(second, second.state.wall_s)
    assert rec["ppe_iterations_per_step"] == pytest.approx(sum(counted) / 13)
    assert rec["ppe_iterations_from_step"] == 0
    # the series holds steps 4, 8 and 12 only
    assert second.state.series["ppe_iterations"] == [counted[3], counted[7], counted[11]]

    with np.load(ck) as z:
        old = {k: z[k] for k in z.files if k not in ("ppe_iterations", "ppe_from_step")}
    np.savez(ck, **old)
    third = Solver.resume(cfg, taylor_green_state(16), ck, checkpoint_every=5)
    # the second run's last checkpoint is its step 10's
    assert third.state.ppe_from_step == 10 and np.isnan(third.ppe_iterations_per_step)
    del solves[:]
    third.run(13 * third.dt)
    assert third.ppe_iterations_per_step == pytest.approx(sum(solves) / 3)


def test_record_costs_cover_the_same_steps():
    """The record's CPU time per step is measured over the run's steps, and the phase
    totals fit inside the steps' wall time (the set-up's neighbour search for the
    reference density is not a step's; checkpoint writes are timed outside the steps)."""
    from harness.cases.isph_common import solver_metrics

    s = Solver(tg_config(16), taylor_green_state(16))
    s.run(10 * s.dt)
    rec = solver_metrics(s, s.state.wall_s)
    assert rec["timers_from_step"] == 0 and rec["steps"] == 10
    assert 0 < rec["time_cpu_per_step_s"]
    phases = sum(v for k, v in rec.items() if k.startswith("time_") and k.endswith("_s")
                 and k not in ("time_per_step_s", "time_cpu_per_step_s", "time_checkpoint_s"))
    assert 0 < phases <= s.state.wall_s


def test_blow_up_is_detected_with_reason_and_step():
    cfg = tg_config(16, dt=0.5)  # far beyond the viscous and CFL limits
    s = Solver(cfg, taylor_green_state(16))
    with pytest.raises(SolverDiverged) as err:
        s.run(50.0)
    assert err.value.step >= 1 and err.value.reason
    s = Solver(tg_config(16), taylor_green_state(16))
    s.state.velocity[3, 0] = np.nan
    with pytest.raises(SolverDiverged, match="NaN"):
        s.step()


def test_bad_config_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown viscosity model 'VISC-7'"):
        SolverConfig(model="VISC-7", dx=0.1, nu=0.01)
    with pytest.raises(ValueError, match="nu must be > 0"):
        SolverConfig(model="VISC-01", dx=0.1, nu=0.0)


def test_a_kernel_wider_than_the_wall_layers_is_a_clear_error():
    """Every walled case has four wall rows (their LAYERS): a support of more than
    4 dx would be cut off next to the walls.  h = 2.0 dx with the cubic spline or
    Wendland C2 (support 2 h = 4 dx) just fits; the quintic (3 h) fits only up to
    h = 1.33 dx; Taylor-Green, periodic, has no walls to fit."""
    from harness.cases.base import CaseError
    from harness.cases.cavity import CavityCase
    from harness.cases.channel import PoiseuilleCase
    from harness.cases.hydrostatic import HydrostaticCase
    from harness.cases.taylor_green import TaylorGreenCase

    for kind in (PoiseuilleCase, HydrostaticCase, CavityCase):
        kind(model="VISC-01", n=20, kernel="wendland2", h_factor=2.0)
        kind(model="VISC-01", n=20, kernel="quintic", h_factor=1.3)
        with pytest.raises(CaseError, match=r"h_factor = 1.4: the quintic kernel's "
                                            r"support \(4.2 dx\) exceeds the 4 wall layers"):
            kind(model="VISC-01", n=20, kernel="quintic", h_factor=1.4)
        with pytest.raises(CaseError, match="h_factor = 2.1"):
            kind(model="VISC-01", n=20, kernel="cubic", h_factor=2.1)
    TaylorGreenCase(model="VISC-01", n=20, kernel="quintic", h_factor=2.0)


def test_a_periodic_box_shorter_than_the_search_needs_is_a_clear_error():
    """The periodic search needs the box to hold 2.5 search radii (support + skin):
    at h = 2.0 dx that is n >= 11 (4.2 dx); the solver raised it as a ValueError at
    set-up, a failed record, until the case said so at load time."""
    from harness.cases.base import CaseError
    from harness.cases.channel import CouetteCase
    from harness.cases.taylor_green import TaylorGreenCase

    def solver(case):  # the solver's set-up runs the periodic search once
        if isinstance(case, CouetteCase):
            cfg, state, _ = case.setup()
        else:
            cfg = case.config()
            state = case.initial_flow(cfg)
        return Solver(cfg, state)

    for kind in (CouetteCase, TaylorGreenCase):
        solver(kind(model="VISC-01", n=11, kernel="wendland2", h_factor=2.0))
        solver(kind(model="VISC-01", n=10, kernel="cubic", h_factor=1.3))
        with pytest.raises(CaseError, match=r"n = 10: the periodic length 1 is shorter than "
                                            r"2.5 neighbour radii \(4.2 dx\).*use n >= 11"):
            kind(model="VISC-01", n=10, kernel="wendland2", h_factor=2.0)


def test_probe_interpolates_a_linear_field():
    n = 20
    state = taylor_green_state(n)
    state.velocity[:] = np.stack([state.pos[:, 0], 2 * state.pos[:, 1]], 1)
    s = Solver(tg_config(n), state)
    pts = np.array([[0.5, 0.5], [0.31, 0.72]])
    got = s.probe(pts)
    assert np.allclose(got, np.stack([pts[:, 0], 2 * pts[:, 1]], 1), atol=2e-3)


def test_pressure_solver_names_an_isolated_particle():
    """A fluid particle with no neighbours gives an empty PPE row: reported, not divided by."""
    import scipy.sparse as sp

    a = sp.csr_matrix(np.array([[2.0, -1.0, 0.0], [-1.0, 2.0, 0.0], [0.0, 0.0, 0.0]]))
    solver = ppe.PressureSolver()
    x, ok = solver.solve(a, np.array([1.0, 0.0, 0.0]), np.zeros(3), 0)
    assert not ok
    assert "1 fluid particle(s) without neighbours" in solver.last_reason
    x, ok = solver.solve(a[:2, :2], np.array([1.0, 0.0]), np.zeros(2), 0)
    assert ok and solver.last_reason == ""
    assert np.allclose(a[:2, :2] @ x, [1.0, 0.0], atol=1e-7)


@pytest.fixture(scope="module")
def cavity_ppe():
    """(A, rhs) of a cavity PPE above AMG_MIN unknowns, captured at step 5."""
    from harness.cases.cavity import cavity_layout
    from harness.cases.isph_common import initial_state

    n = 50
    assert (n * n) > ppe.AMG_MIN
    pos, vel, wall = cavity_layout(n)
    cfg = SolverConfig(model="VISC-01", dx=1.0 / n, nu=1e-3, dt=2e-3)
    s = Solver(cfg, initial_state(pos, vel, wall), series_every=10**9)
    captured = last_ppe_system(s, 5)
    return captured["a"], captured["rhs"]


def test_every_amg_preconditioner_solves_the_wall_bounded_ppe_to_its_tolerance(cavity_ppe):
    """Ruge-Stueben with direct interpolation (default), with classical interpolation,
    and smoothed aggregation reach rtol on a cavity PPE above AMG_MIN unknowns and agree
    to that tolerance.  Ruge-Stueben needs fewer iterations than smoothed aggregation
    (the reason it is the default; measured 5-8 against 11-13 at 10k-40k), and direct
    interpolation at most one more than classical: it is the default because its set-up
    costs half as much (benchmark test_ppe_amg_setup), which pays only while its
    iterations stay within one of classical's (one iteration, a V-cycle and CG's own
    work, is about 4 ms at 40k; a tenth of the set-up saved is 3.5 ms per step)."""
    a, rhs = cavity_ppe
    out = {}
    for method in ppe.AMG_METHODS:
        solver = ppe.PressureSolver(rtol=1e-8, amg=method)
        x, ok = solver.solve(a, rhs, np.zeros_like(rhs), 0)
        assert ok and solver.last_residual <= 1e-8
        out[method] = (x, solver.last_iterations)
    assert ppe.PressureSolver().amg == SolverConfig(model="VISC-01", dx=0.1, nu=1.0).ppe_amg \
        == "ruge_stuben_direct"
    (x_rs, it_rs), (x_sa, it_sa) = out["ruge_stuben"], out["smoothed_aggregation"]
    x_dir, it_dir = out["ruge_stuben_direct"]
    assert np.abs(x_rs - x_sa).max() <= 1e-6 * np.abs(x_sa).max()
    assert np.abs(x_dir - x_rs).max() <= 1e-6 * np.abs(x_rs).max()
    assert it_rs < it_sa and it_dir <= it_rs + 1
    with pytest.raises(ValueError, match="unknown AMG method 'gmg'"):
        ppe.PressureSolver(amg="gmg")
    with pytest.raises(ValueError, match="ppe_amg must be one of"):
        SolverConfig(model="VISC-01", dx=0.1, nu=1.0, ppe_amg="gmg")


def test_the_forward_backward_v_cycle_is_pyamgs_own_cycle_and_symmetric(cavity_ppe):
    """harness.isph.multigrid.VCycle applies pyamg's hierarchy with a forward Gauss-Seidel
    sweep before and a backward one after, as pyamg's own preconditioner with those
    smoothers does (without its two residual norms per application); that operator is
    symmetric, so CG may use it, and both PPE cycles reach rtol and agree to it."""
    import pyamg

    from harness.isph.multigrid import VCycle

    a, rhs = cavity_ppe
    ml = pyamg.ruge_stuben_solver(a, presmoother=("gauss_seidel", {"sweep": "forward"}),
                                  postsmoother=("gauss_seidel", {"sweep": "backward"}))
    ours, theirs = VCycle(ml) @ rhs, ml.aspreconditioner(cycle="V") @ rhs
    assert np.abs(ours - theirs).max() <= 1e-14 * np.abs(theirs).max()
    u, v = np.random.default_rng(5).standard_normal((2, len(rhs)))
    for method in ("ruge_stuben", "ruge_stuben_direct"):   # both with R = P^T
        m = VCycle(ppe._amg_hierarchy(a, method))
        assert abs(u @ (m @ v) - v @ (m @ u)) <= 1e-12 * abs(u @ (m @ v))
    out = {}
    for cycle in ppe.PPE_CYCLES:
        solver = ppe.PressureSolver(rtol=1e-8, cycle=cycle)
        x, ok = solver.solve(a, rhs, np.zeros_like(rhs), 0)
        assert ok and solver.last_residual <= 1e-8
        out[cycle] = x
    x_fb, x_sym = out["forward_backward"], out["pyamg_symmetric"]
    assert np.abs(x_fb - x_sym).max() <= 1e-6 * np.abs(x_sym).max()
    with pytest.raises(ValueError, match="unknown PPE cycle 'W'"):
        ppe.PressureSolver(cycle="W")
    with pytest.raises(ValueError, match="does not match the hierarchy"):
        VCycle(ml, fine=a[:-1, :-1])
    with pytest.raises(ValueError, match="ppe_cycle must be one of"):
        SolverConfig(model="VISC-01", dx=0.1, nu=1.0, ppe_cycle="W")


def test_a_hierarchy_of_an_older_matrix_with_the_current_matrix_on_the_finest_level(
        cavity_ppe):
    """Between rebuilds the V-cycle smooths the finest level with the matrix being
    solved and keeps the older hierarchy's transfer operators and coarse levels
    (harness.isph.multigrid).  Its operator is then still symmetric positive definite
    (B = M^-T D M^-1 + X C X^T, the module doc), so CG may use it, and it
    preconditions the new matrix better than the old hierarchy as it stands.

    The older matrix here is the cavity PPE matrix with its off-diagonal entries
    perturbed by a symmetric +-50 %: a stand-in for the particles having moved."""
    import pyamg
    import scipy.sparse as sp
    from scipy.sparse.linalg import cg

    from harness.isph.multigrid import VCycle

    a, rhs = cavity_ppe
    rng = np.random.default_rng(11)
    upper = sp.triu(a, k=1).tocsr()
    upper.data *= 1.0 + 0.5 * rng.uniform(-1.0, 1.0, upper.nnz)
    off_old, off_new = upper + upper.T, a - sp.diags(a.diagonal())
    # each row keeps its surplus (row sum, > 0 where walls couple): diagonally dominant
    surplus = np.asarray(a.sum(axis=1)).ravel()
    old = (off_old + sp.diags(surplus - np.asarray(off_old.sum(axis=1)).ravel())).tocsr()
    assert abs(old - old.T).max() == 0.0 and abs(old - a).max() > 0.01 * abs(off_new).max()
    ml = pyamg.ruge_stuben_solver(old)
    fresh, stale = VCycle(ml, fine=a), VCycle(ml)
    # the whole operator, one V-cycle per column (2500 here: a few seconds, where
    # Lanczos for its lowest eigenvalue took 40 s): symmetric to round-off and
    # every eigenvalue positive (measured: asymmetry 5e-16 of the largest entry,
    # lowest eigenvalue 1.1e-4)
    dense = fresh @ np.eye(len(rhs))
    assert np.abs(dense - dense.T).max() <= 1e-12 * np.abs(dense).max()
    assert np.linalg.eigvalsh(0.5 * (dense + dense.T))[0] > 0.0
    iterations = {}
    for name, m in (("fresh", fresh), ("stale", stale)):
        count = [0]
        x, info = cg(a, rhs, rtol=1e-8, M=m,
                     callback=lambda _, count=count: count.__setitem__(0, count[0] + 1))
        assert info == 0 and np.linalg.norm(rhs - a @ x) <= 1e-8 * np.linalg.norm(rhs)
        iterations[name] = count[0]
    assert iterations["fresh"] < iterations["stale"], iterations


def test_a_killed_taylor_green_case_resumes_from_its_checkpoint(tmp_path, monkeypatch):
    """Long Taylor-Green cases (150^2 at h = 2 dx: about an hour) checkpoint like the
    cavity's: killed after a checkpoint, the rerun resumes there and records the same
    decay rate and L1 error as an uninterrupted run (to the resume's round-off), and
    says where it resumed.  20^2, t = 0.5 (31 steps), a checkpoint every 20 steps."""
    from conftest import kill_case_after
    from harness.cases import taylor_green as tg

    monkeypatch.setenv("HARNESS_CHECKPOINT_DIR", str(tmp_path / "ck"))
    monkeypatch.setattr(tg, "CHECKPOINT_STEPS", 20)
    case = tg.TaylorGreenCase(model="VISC-03", n=20, t_end=0.5)
    whole = case.run()
    assert not list((tmp_path / "ck").glob("*.npz"))    # removed once finished

    kill_case_after(monkeypatch, case, 25)
    (checkpoint,) = (tmp_path / "ck").glob("*.npz")
    assert np.load(checkpoint)["step"] == 20
    resumed = case.run()
    assert resumed["resumed_at_step"] == 20 and whole["resumed_at_step"] == 0
    assert resumed["steps"] == whole["steps"]
    assert resumed["decay_rate"] == pytest.approx(whole["decay_rate"], rel=1e-9)
    assert resumed["l1_velocity_error"] == pytest.approx(whole["l1_velocity_error"],
                                                         rel=1e-8)
