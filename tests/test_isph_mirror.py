"""Mirror-point ghost velocities (harness.isph.mirror): geometry, exactness, solver wiring."""
import numpy as np
import pytest

from harness import operators as op
from harness import particles
from harness.cases.cavity import CYLINDER, cavity_layout, wall_geometry
from harness.cases.channel import channel_layout
from harness.isph import FlowState, Solver, SolverConfig, mirror, walls
from harness.kernels import kernel_constants, support_radius
from harness.neighbours import find_neighbours


def channel(n, amplitude=0.0):
    """The channel cases' layout (periodic in x, wall rows below y = 0 and above
    y = 1), its fluid moved by ``amplitude`` dx."""
    dx = 1.0 / n
    pos, wall = channel_layout(n)
    pos[~wall] = particles.perturb(pos[~wall], dx, amplitude, seed=3)
    return pos, wall, dx


CHANNEL = (mirror.BoxWalls(lo=(0.0, 0.0), hi=(1.0, 1.0), axes=(1,)),)


def test_mirror_points_of_channel_box_corner_and_cylinder():
    w = np.array([[0.3, -0.05], [0.3, 1.15]])
    assert np.allclose(mirror.mirror_points(w, CHANNEL), [[0.3, 0.05], [0.3, 0.85]])
    box = (mirror.BoxWalls(lo=(0.0, 0.0), hi=(1.0, 1.0)),)
    # a corner particle is reflected through the corner
    assert np.allclose(mirror.mirror_points(np.array([[-0.1, 1.2]]), box), [[0.1, 0.8]])
    circle = (mirror.CircleWall(centre=(0.5, 0.5), radius=0.25),)
    m = mirror.mirror_points(np.array([[0.5, 0.3], [0.6, 0.5]]), circle)
    assert np.allclose(m, [[0.5, 0.2], [0.9, 0.5]])  # radius 0.2 -> 0.3, 0.1 -> 0.4
    with pytest.raises(ValueError, match="behind no wall"):
        mirror.mirror_points(np.array([[0.5, 0.5]]), box)


def linear_field(pos):
    x, y = pos[:, 0], pos[:, 1]
    return np.stack([0.3 + 2.0 * y, -0.5 + 0.7 * y], 1) if pos.shape[1] == 2 else None


def box_foot(pos, lo, hi, axes):
    """The nearest point of the box faces on ``axes`` (edges and corners included),
    computed without the mirror code: clip each coordinate to [lo, hi]."""
    foot = pos.copy()
    for a in axes:
        foot[:, a] = np.clip(pos[:, a], lo[a], hi[a])
    return foot


def circle_foot(pos, centre, radius):
    d = pos - np.asarray(centre)
    return np.asarray(centre) + d * (radius / np.linalg.norm(d, axis=1))[:, None]


def ghosts(pos, wall, dx, geometry, field, foot, period=None):
    """Mirror ghosts with the fluid at ``field`` and each wall particle at the field's
    value on the wall, at its foot point ``foot`` (found independently of the mirror
    code).  Returns (velocities with ghosts, field at the particles)."""
    h = 1.3 * dx
    kc = kernel_constants(0, h, pos.shape[1])
    m = mirror.mirror_points(pos[wall], geometry)
    # the mirror point is the wall particle reflected through its foot point
    assert np.abs(0.5 * (pos[wall] + m) - foot).max() < 1e-12
    vel = field(pos)
    vel[wall] = field(foot)
    out = mirror.ghost_velocity(pos, vel, wall, m, dx ** pos.shape[1], h, kc, period=period)
    return out, field(pos), vel


@pytest.mark.parametrize("amplitude", [0.0, 0.5])
def test_mirror_ghosts_continue_a_linear_profile_exactly(amplitude):
    """Every wall row, the deep ones included, carries the linear field's own value,
    on the lattice and on disordered fluid; Adami's ghosts do not (the reason for
    the option: their profile folds back beyond the first row)."""
    pos, wall, dx = channel(20, amplitude)
    foot = box_foot(pos[wall], (0.0, 0.0), (1.0, 1.0), axes=(1,))
    out, exact, vel = ghosts(pos, wall, dx, CHANNEL, linear_field, foot, period=(1.0, 0.0))
    assert np.abs(out - exact).max() < 1e-10
    assert np.array_equal(out[~wall], exact[~wall])
    # Adami for u_x = 0.3 + 2 y at the second row, depth 1.5 dx: the linear value is
    # 0.3 - 3 dx; its Shepard mirror is near 0.3 - 1 dx, an error of about 2 dx
    h = 1.3 * dx
    nb = find_neighbours(pos, support_radius("cubic", h), period=(1.0, 0.0))
    adami = np.empty_like(vel)
    walls.ghost_velocity(pos, vel, wall, kernel_constants(0, h, 2), nb.indptr, nb.indices,
                         nb.period, adami)
    row2 = wall & (np.abs(pos[:, 1] + 1.5 * dx) < 0.3 * dx)
    assert np.abs(adami[row2, 0] - exact[row2, 0]).min() > 1.0 * dx


def test_mirror_ghosts_in_the_cavity_with_cylinder_corners_included():
    """Box walls, corners (reflected through the corner) and the cylinder: a linear
    field is continued exactly wherever the mirror point has fluid in reach."""
    n = 40
    pos, _, wall = cavity_layout(n, cylinder=True)

    def field(p):
        x, y = p[:, 0], p[:, 1]
        return np.stack([1.0 + 2.0 * x - 3.0 * y, 0.5 - x + 4.0 * y], 1)

    w = pos[wall]
    centre, radius = CYLINDER[:2], CYLINDER[2]
    solid = np.hypot(w[:, 0] - centre[0], w[:, 1] - centre[1]) < radius
    foot = box_foot(w, (0.0, 0.0), (1.0, 1.0), axes=(0, 1))
    foot[solid] = circle_foot(w[solid], centre, radius)
    out, exact, _ = ghosts(pos, wall, 1.0 / n, wall_geometry(True), field, foot)
    # every wall particle's mirror point, the deepest cylinder ones (4.5 dx) and the
    # corners (through the corner point) included, has fluid in reach
    assert np.abs(out - exact).max() < 1e-9
    assert (wall & (pos[:, 0] < 0) & (pos[:, 1] > 1)).sum() == 16   # corners are there


def test_mirror_ghosts_in_3d():
    n = 12
    dx = 1.0 / n
    pos, inside = particles.lattice(n, 3, pad=3)
    wall = ~inside
    pos[inside] = particles.perturb(pos[inside], dx, 0.4, seed=5)
    geometry = (mirror.BoxWalls(lo=(0.0,) * 3, hi=(1.0,) * 3),)

    def field(p):
        return p @ np.array([[1.0, 0.5, -2.0], [0.0, 3.0, 1.0], [2.0, -1.0, 0.5]]) + 0.25

    foot = box_foot(pos[wall], (0.0,) * 3, (1.0,) * 3, axes=(0, 1, 2))
    out, exact, _ = ghosts(pos, wall, dx, geometry, field, foot)
    assert np.abs(out - exact).max() < 1e-9
    # the default axes are every axis: an edge particle is reflected on both
    m = mirror.mirror_points(np.array([[-0.05, 0.5, -0.05]]),
                             (mirror.BoxWalls(lo=(0.0,) * 3, hi=(1.0,) * 3),))
    assert np.allclose(m, [[0.05, 0.5, 0.05]])


@pytest.mark.parametrize("amplitude", [0.0, 0.5])
@pytest.mark.parametrize("n", [20, 40])
def test_visc03_sees_no_curvature_in_a_wall_shear_with_mirror_ghosts(n, amplitude):
    """Couette's steady profile u = y: with mirror ghosts VISC-03's Laplacian is zero at
    every fluid particle, the first rows included.  With Adami's it is not, on the
    first row, and it grows as 1/dx (mean 0.45 and 0.91 at n = 20, 40 on the lattice;
    1.1 and 2.2 disordered): a forcing that does not vanish with resolution, the
    wall slip measured in the Couette suite."""
    pos, wall, dx = channel(n, amplitude)
    h = 1.3 * dx
    nb = find_neighbours(pos, support_radius("cubic", h), period=(1.0, 0.0))
    vel = np.zeros_like(pos)
    vel[:, 0] = pos[:, 1]
    vel[wall, 0] = np.where(pos[wall, 1] > 1, 1.0, 0.0)
    m = mirror.mirror_points(pos[wall], CHANNEL)
    u_m = mirror.ghost_velocity(pos, vel, wall, m, dx * dx, h, kernel_constants(0, h, 2),
                                period=(1.0, 0.0))
    lap = op.laplacian("VISC-03", pos, u_m, dx * dx, h, neighbours=nb, targets=~wall)
    assert np.abs(lap[~wall]).max() < 1e-8
    u_a = np.empty_like(vel)
    walls.ghost_velocity(pos, vel, wall, kernel_constants(0, h, 2), nb.indptr, nb.indices,
                         nb.period, u_a)
    lap_a = op.laplacian("VISC-03", pos, u_a, dx * dx, h, neighbours=nb, targets=~wall)
    first = ~wall & (pos[:, 1] < dx)
    assert lap_a[first, 0].mean() > 0.015 * n


def test_solver_with_mirror_ghosts_needs_the_geometry():
    pos, wall, dx = channel(10)
    cfg = SolverConfig(model="VISC-03", dx=dx, nu=1.0, period=(1.0, 0.0), wall_ghost="mirror")
    state = FlowState(pos=pos, velocity=np.zeros_like(pos), is_wall=wall)
    with pytest.raises(ValueError, match="needs the wall geometry"):
        Solver(cfg, state)
    with pytest.raises(ValueError, match="wall_ghost must be one of"):
        SolverConfig(model="VISC-03", dx=dx, nu=1.0, wall_ghost="morris")
    solver = Solver(cfg, state, wall_geometry=CHANNEL)
    solver.step()
    assert np.isfinite(solver.state.velocity).all()


def test_mls_falls_back_to_the_shepard_mean_where_the_fit_is_degenerate():
    """Fluid particles on one line give a singular linear fit at a point off it; the
    value is then the Shepard mean of the same particles (finite, not a 1/det blow-up)."""
    dx = 0.05
    h = 1.3 * dx
    line = np.stack([np.arange(20) * dx, np.full(20, 0.5)], 1)
    pos = np.concatenate([line, [[0.5, 0.5 + dx]]])      # the last one is a wall particle
    fluid = np.arange(len(pos)) < 20
    vals = np.stack([line[:, 0], np.zeros(20)], 1)
    vals = np.concatenate([vals, [[9.0, 9.0]]])
    kc = kernel_constants(0, h, 2)
    point = np.array([[0.5, 0.5 + 0.5 * dx]])
    got = mirror.mls_at(pos, vals, fluid, point, dx * dx, h, kc)
    from harness.isph.probes import shepard
    want = shepard(pos, vals, fluid, point, dx * dx, h)
    assert np.allclose(got, want, rtol=1e-12)
    assert np.isfinite(got).all()


def test_mirror_ghosts_use_the_periodic_minimum_image():
    """The channel moved by 0.37 along its periodic axis (mod 1) gets the same ghosts,
    for a field that is not linear in x: the mirror points near x = 0 and x = 1 see
    their neighbours across the periodic edge (without the period they would differ
    by about 0.03)."""
    pos, wall, dx = channel(20, 0.3)
    h = 1.3 * dx
    kc = kernel_constants(0, h, 2)

    def field(p):
        return np.stack([np.sin(2 * np.pi * p[:, 0]) + p[:, 1],
                         np.cos(2 * np.pi * p[:, 0]) * p[:, 1]], 1)

    def run(p, shift):
        q = p.copy()
        q[:, 0] = np.mod(q[:, 0] + shift, 1.0)
        vel = field(p)                  # the same values, carried with the particles
        vel[wall] = 0.0
        m = mirror.mirror_points(q[wall], CHANNEL)
        return mirror.ghost_velocity(q, vel, wall, m, dx * dx, h, kc, period=(1.0, 0.0))

    a, b = run(pos, 0.0), run(pos, 0.37)
    assert np.abs(a - b).max() < 1e-10


def test_cases_check_the_new_fields():
    from harness.cases.channel import CouetteCase
    from harness.cases.taylor_green import TaylorGreenCase
    from harness.cases.base import CaseError

    with pytest.raises(CaseError, match="wall_ghost.*no effect"):
        TaylorGreenCase(model="VISC-03", n=20, wall_ghost="mirror")
    with pytest.raises(CaseError, match="wall_ghost"):
        CouetteCase(model="VISC-03", n=20, wall_ghost="morris")
    with pytest.raises(CaseError, match="divergence"):
        CouetteCase(model="VISC-03", n=20, divergence="exact")
    TaylorGreenCase(model="VISC-03", n=20, divergence="corrected")   # meaningful: the PPE


def test_the_written_out_cholesky_matches_numpy_and_refuses_a_singular_matrix():
    """The MLS fit's 3 x 3 / 4 x 4 solve: det and solution as numpy's on random SPD
    matrices; a rank-deficient one (collinear neighbours) gives det 0, no factor."""
    rng = np.random.default_rng(5)
    for n in (3, 4):
        g = rng.standard_normal((n, n))
        a = g @ g.T + 0.1 * np.eye(n)
        b = rng.standard_normal((n, 2))
        low = np.zeros((n, n))
        assert np.isclose(mirror._cholesky(a, low), np.linalg.det(a), rtol=1e-12)
        x = b.copy()
        mirror._cholesky_solve(low, x)
        assert np.allclose(x, np.linalg.solve(a, b), rtol=1e-12, atol=1e-14)
        v = rng.standard_normal((n, n - 1))
        assert mirror._cholesky(v @ v.T, np.zeros((n, n))) < 1e-12
