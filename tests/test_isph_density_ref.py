"""The reference density of Eq. 13's density term on a disordered start
(TaylorGreenCase.density_ref)."""
import numpy as np
import pytest

from harness import particles
from harness.cases.base import CaseError
from harness.cases.isph_common import initial_state
from harness.cases.taylor_green import TaylorGreenCase, lattice_density
from harness.isph import Solver, SolverConfig

N = 40


def disordered_rest(ref):
    """A 0.5 dx disordered periodic box at rest, 40 steps with shifting on; returns
    the summation density's spread before and after and the largest velocity."""
    dx = 1.0 / N
    lattice, _ = particles.lattice(N, 2, pad=0)
    pos = particles.perturb(lattice, dx, 0.5, 1) % 1.0
    no_walls = np.zeros(len(pos), bool)
    cfg = SolverConfig(model="VISC-03", dx=dx, nu=0.01, period=(1.0, 1.0), dt=2e-3,
                       shift_a=20.0)  # the flow cases' A
    state = initial_state(pos.copy(), np.zeros_like(pos), no_walls)
    if ref == "lattice":
        state.density_ref = lattice_density(cfg, lattice)
    s = Solver(cfg, state)
    before = s._density(pos, s._neighbours(pos)).std()
    for _ in range(40):
        s.step()
    after = s._density(s.state.pos, s._neighbours(s.state.pos)).std()
    return before, after, np.abs(s.state.velocity).max()


def test_the_initial_reference_makes_the_start_disorder_the_target():
    """With each particle's t = 0 summation density as rho_0, a disordered fluid at
    rest is a fixed point: the density term sees no error, and the shifting (which
    scales with |u|) does not act, so the 2.8 % density spread stays. With the
    lattice's rho_0 the density term evens the spread out (measured 2.8 % -> 1.8 %
    in 40 steps), through the velocities it drives. That pull of the initial
    reference towards the start is most of the rise of Taylor-Green's L1 error from
    a disordered start at 150^2 (docs/verification-flows.md)."""
    before, after, speed = disordered_rest("initial")
    assert before > 0.02
    assert speed == 0.0 and after == pytest.approx(before, rel=1e-12)
    before_l, after_l, speed_l = disordered_rest("lattice")
    assert before_l == before
    assert after_l < 0.8 * before and speed_l > 0


def test_on_a_lattice_start_the_two_references_are_the_same_run():
    a = TaylorGreenCase(model="VISC-01", n=16, t_end=0.05).run()
    b = TaylorGreenCase(model="VISC-01", n=16, t_end=0.05, density_ref="lattice").run()
    assert a["l1_velocity_error"] == b["l1_velocity_error"]
    assert a["series_ke"] == b["series_ke"]


def test_an_unknown_density_reference_is_a_clear_error():
    with pytest.raises(CaseError, match="density_ref"):
        TaylorGreenCase(model="VISC-01", n=16, density_ref="mean")


def test_the_case_gives_a_disordered_start_the_lattice_reference():
    """What the case hands the solver at amplitude 0.5: with "lattice" a uniform
    reference equal to the undisturbed lattice's, not the start's sums (which
    spread by about 3 %, the "initial" reference)."""
    case = TaylorGreenCase(model="VISC-03", n=N, amplitude=0.5, density_ref="lattice")
    cfg = case.config()
    lattice_ref = case.initial_flow(cfg).density_ref
    assert np.ptp(lattice_ref) < 1e-12 * lattice_ref.mean()
    lattice, _ = particles.lattice(N, 2, pad=0)
    assert np.array_equal(lattice_ref, lattice_density(cfg, lattice))
    initial = TaylorGreenCase(model="VISC-03", n=N, amplitude=0.5)
    start = initial.initial_flow(cfg)
    assert start.density_ref is None  # measured by the solver from the start
    start_ref = Solver(cfg, start).state.density_ref
    assert np.ptp(start_ref) > 0.05 * start_ref.mean()
