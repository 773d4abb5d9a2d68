"""The projection's kinetic-energy loss and the theta-weighted pressure impulse
(SolverConfig.pressure_theta, docs/verification-flows.md, Taylor-Green).

With Section 2's projection (theta = 1) u_{n+1} = u* - dt grad p / rho is divergence
free, so where the discrete divergence and gradient are adjoint it is orthogonal to
grad p and |u*|^2 = |u_{n+1}|^2 + dt^2 |grad p|^2 / rho^2: every step loses
dt^2 |grad p|^2.  For the Taylor-Green mode, |grad p|^2 / |u|^2 = 2 pi^2 U^2 (p =
-U^2 (cos 4 pi x + cos 4 pi y) / 4), so the loss per step is 2 pi^2 dt^2 U^2, first
order in time and, at the CFL step of 50^2, 8 % of the viscous decay.  With theta < 1
the explicit part -(1 - theta) dt grad p_n gives (1 - theta)^2 of it back and the
solve takes theta^2 of it: the loss is (2 theta - 1) of theta = 1's.
"""
import dataclasses
import functools
import math

import numpy as np
import pytest

from harness.cases.base import CaseError
from harness.cases.channel import CouetteCase
from harness.cases.taylor_green import TaylorGreenCase
from harness.isph import Solver, SolverConfig

N, STEPS = 32, 6


@functools.lru_cache(maxsize=None)
def lattice_excess(theta):
    """ln(KE) after STEPS lattice steps minus the exact viscous decay, and the
    loss 2 pi^2 dt^2 sum U^2 the identity predicts for theta = 1."""
    case = TaylorGreenCase(model="VISC-03", n=N, pressure_theta=theta)
    cfg = case.config()
    solver = Solver(cfg, case.initial_flow(cfg))
    ke0 = (solver.state.velocity ** 2).sum()
    b = -8 * math.pi**2 / case.re
    for _ in range(STEPS):
        solver.step()
    ke = (solver.state.velocity ** 2).sum()
    dt = solver.dt
    predicted = -sum(2 * math.pi**2 * dt**2 * math.exp(2 * b * k * dt) for k in range(STEPS))
    return math.log(ke / ke0) - 2 * b * STEPS * dt, predicted


def test_the_projection_loses_dt2_grad_p_squared_per_step_on_the_lattice():
    """theta = 1 on the 32^2 lattice at the CFL step (dt = 0.0102): the excess loss over
    six steps, before the lattice breaks up, is the identity's 2 pi^2 dt^2 per step.
    The 20 % margin covers what the identity leaves out: the PPE's Laplacian (Eq. 14)
    is not the divergence of the gradient, so u_{n+1} is divergence free only
    approximately, and explicit Euler's own viscous error (-(dt nu 8 pi^2)^2 per
    step, 1.3 % of the loss here)."""
    excess, predicted = lattice_excess(1.0)
    assert excess < 0
    assert excess / predicted == pytest.approx(1.0, abs=0.2)


def test_theta_gives_the_projection_loss_back():
    """theta = 0.6: the loss is 2 theta - 1 = 0.2 of theta = 1's, except for the first
    step, which has no old pressure and projects fully (1 of 6 steps: 0.2 + 0.8 / 6 =
    0.33 of it).  Between 0.2 and 0.45 allows for the same approximations as above."""
    excess_1, _ = lattice_excess(1.0)
    excess_06, _ = lattice_excess(0.6)
    ratio = excess_06 / excess_1
    assert 0.2 <= ratio <= 0.45


def test_theta_one_is_the_default_and_leaves_no_old_pressure_in_the_state():
    cfg = SolverConfig(model="VISC-03", dx=1 / 16, nu=0.01, period=(1.0, 1.0))
    assert cfg.pressure_theta == 1.0
    case = TaylorGreenCase(model="VISC-03", n=16)
    solver = Solver(cfg, case.initial_flow(cfg))
    solver.step()
    assert solver.state.grad_p is None


def test_a_theta_run_resumes_from_its_checkpoint_as_if_uninterrupted(tmp_path):
    """The old pressure gradient is part of the state: a run killed after its
    checkpoint continues with it (without it the resumed step would project fully)."""
    case = TaylorGreenCase(model="VISC-03", n=16, pressure_theta=0.6)
    cfg = case.config()
    full = Solver(cfg, case.initial_flow(cfg))
    for _ in range(14):
        full.step()
    ck = tmp_path / "ck.npz"
    first = Solver(cfg, case.initial_flow(cfg), checkpoint=ck, checkpoint_every=10)
    first.run(10 * first.dt)
    del first
    second = Solver.resume(cfg, case.initial_flow(cfg), ck, checkpoint_every=10)
    assert second.state.step == 10 and second.state.grad_p is not None
    second.run(14 * second.dt)
    assert second.state.step == 14
    assert np.allclose(full.state.pos, second.state.pos, rtol=0, atol=1e-12)
    assert np.allclose(full.state.velocity, second.state.velocity, rtol=0, atol=1e-10)
    assert np.allclose(full.state.grad_p, second.state.grad_p, rtol=0, atol=1e-8)


def test_theta_out_of_range_is_a_clear_error():
    with pytest.raises(ValueError, match=r"pressure_theta must lie in \[0.5, 1\]"):
        SolverConfig(model="VISC-03", dx=0.1, nu=0.01, pressure_theta=0.4)
    with pytest.raises(CaseError, match="pressure_theta = 1.2"):
        TaylorGreenCase(model="VISC-03", n=16, pressure_theta=1.2)
    with pytest.raises(CaseError, match="pressure_theta = 0.3"):
        CouetteCase(model="VISC-03", n=10, pressure_theta=0.3)


@pytest.mark.parametrize("wall_pressure", ["adami", "ppe"])
def test_the_tank_at_rest_stays_at_rest_with_theta(wall_pressure):
    """With walls the solve is for theta p_{n+1}, so the walls' pressures take theta g
    (Adami's Eq. 27 or the PPE's wall rows) and their predicted velocity u_w + theta
    dt g: the hydrostatic tank at rest then keeps its pressure and stays at rest.  The
    issue's gates (2 % of rho g H, 1e-3 sqrt(g H) at t = 1); measured at n = 20, CFL
    step: 3.4e-5 and 6.7e-5 (Adami), 2.9e-5 and 7.4e-5 (PPE walls), against 5.0e-5
    and 1.2e-4, 5.6e-5 and 1.4e-4 with theta = 1.  With the walls' g left unscaled
    (a scratch edit) the tank moves: 2.7e-2 sqrt(g H), the pressure 1.4-1.5 % off;
    with only the walls' prediction unscaled (a reviewing helper's edit) 4.4e-3 and
    0.21 %.  So the velocity gate is the one that catches each of the three."""
    from harness.cases.hydrostatic import HydrostaticCase

    r = HydrostaticCase(model="VISC-03", n=20, start="rest", pressure_theta=0.6,
                        wall_pressure=wall_pressure).run()
    assert r["pressure_error_max"] < 0.02
    assert r["spurious_velocity"] < 1e-3


def test_a_renumbering_carries_the_old_pressure_gradient_with_its_particles():
    """Solver.reorder permutes grad_p with the particles: a theta = 0.6 run that
    renumbers every 4 steps is the same flow as one that never does (the same
    particles at the same places with the same velocities, to round-off); left in
    the old order, the explicit part would push the wrong particles (a reviewing
    helper measured a difference of 1.6 in the velocities)."""
    from test_isph import _by_position

    runs = []
    for reorder_every in (4, 0):
        case = TaylorGreenCase(model="VISC-03", n=16, amplitude=0.3, pressure_theta=0.6)
        cfg = dataclasses.replace(case.config(), reorder_every=reorder_every)
        solver = Solver(cfg, case.initial_flow(cfg))
        for _ in range(10):
            solver.step()
        runs.append(_by_position(solver.state))
    (pa, ua), (pb, ub) = runs
    assert np.allclose(pa, pb, rtol=0, atol=1e-10)
    assert np.allclose(ua, ub, rtol=0, atol=1e-9)


def test_a_theta_checkpoint_resumed_at_theta_one_drops_the_old_gradient():
    case = TaylorGreenCase(model="VISC-03", n=16, pressure_theta=0.6)
    cfg = case.config()
    solver = Solver(cfg, case.initial_flow(cfg))
    solver.step()
    assert solver.state.grad_p is not None
    again = Solver(dataclasses.replace(cfg, pressure_theta=1.0), solver.state)
    assert again.state.grad_p is None
