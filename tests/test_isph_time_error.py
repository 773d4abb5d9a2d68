"""The projection step's first-order time error on the Taylor-Green vortex
(harness.cases.taylor_green.projection_time_share): the closed form against the
scheme with exact spatial operators, and against the solver's own first steps.

The step takes the pressure impulse at the predicted positions r*, not at the
move's midpoint, so each step changes the vortex's ln amplitude by
-(2 theta - 1) k^2 dt^2 A^2 / 4 beyond the exact change (k = 2 pi).  Everything
else in the step (the PPE's density term, the shifting) is switched off here so
that only this term is left to measure.  It is the amplitude's side of the
projection's kinetic-energy loss that tests/test_isph_pressure_theta.py checks over
six steps to 20 %; here the amplitude (what the decay-rate gates see) is checked step
by step to 2 %, and the closed form by a second method (exact operators)."""
import dataclasses
import math

import numpy as np
import pytest

from harness.cases.taylor_green import (TaylorGreenCase, decay_rate_time_error, exact_velocity,
                                        projection_time_ln_error, projection_time_share)
from harness.isph import Solver
from harness.isph.budget import ModeBudget

K = 2.0 * math.pi
RE = 100.0
DT_CFL_50 = 0.0065          # the step the solver takes at 50^2 (cfl h / u_ref)


def _closed_form(dt, amplitude, theta=1.0):
    return -(2.0 * theta - 1.0) * K**2 * dt**2 * amplitude**2 / 4.0


def _mode(x):
    a, b = K * x[0], K * x[1]
    return np.array([-np.cos(a) * np.sin(b), np.sin(a) * np.cos(b)])


def _mode_gradient(x):
    a, b = K * x[0], K * x[1]
    return K * np.array([[np.sin(a) * np.sin(b), -np.cos(a) * np.cos(b)],
                         [np.cos(a) * np.cos(b), -np.sin(a) * np.sin(b)]])


def _spectral_step(amplitude, dt, nu=1.0 / RE, m=32):
    """ln(a_{n+1} / a*) of one step of the solver's scheme with exact operators, the
    fluid continuous: u* = A (1 - 2 k^2 nu dt) m at the labels X (uniform), moved
    to r* = X + dt u*; there u* is projected onto divergence-free fields (FFT on an
    m x m grid of r*, each grid point's label found by fixed-point iteration), and
    each particle moves to r_{n+1} = X + dt (u_n + u_{n+1}) / 2, where the amplitude
    is fitted with the particles' density (the Jacobian of X -> r*) as weight."""
    a_star = amplitude * (1.0 - 2.0 * K**2 * nu * dt)
    g = (np.arange(m) + 0.5) / m
    x = np.array(np.meshgrid(g, g, indexing="ij"))
    label = x.copy()
    for _ in range(60):       # a contraction by dt |grad u| ~ 0.04 per iteration
        label = x - dt * a_star * _mode(label)
    u_star = a_star * _mode(label)
    k = 2.0 * math.pi * np.fft.fftfreq(m, 1.0 / m)
    kx, ky = np.meshgrid(k, k, indexing="ij")
    k2 = kx**2 + ky**2
    k2[0, 0] = 1.0
    hat = [np.fft.fft2(c) for c in u_star]
    phi = -(1j * kx * hat[0] + 1j * ky * hat[1]) / k2
    u_new = np.array([np.fft.ifft2(hat[0] - 1j * kx * phi).real,
                      np.fft.ifft2(hat[1] - 1j * ky * phi).real])
    grad = dt * a_star * _mode_gradient(label)
    weight = 1.0 / ((1 + grad[0, 0]) * (1 + grad[1, 1]) - grad[0, 1] * grad[1, 0])
    r_new = label + 0.5 * dt * (amplitude * _mode(label) + u_new)
    mode = _mode(r_new)
    fitted = (weight * (u_new * mode).sum(0)).sum() / (weight * (mode * mode).sum(0)).sum()
    return math.log(fitted / a_star)


def test_the_closed_form_is_the_schemes_step_with_exact_operators():
    """With exact operators the step's ln change is the closed form times 1 + O(dt):
    1.05 % below it at the 50^2 step and half that at half the step, so the closed
    form is the leading term and the rest is the next order."""
    for amplitude in (1.0, 0.5):
        off = [_spectral_step(amplitude, dt) / _closed_form(dt, amplitude) - 1.0
               for dt in (DT_CFL_50, DT_CFL_50 / 2)]
        assert abs(off[0]) < 0.02, off
        assert 0.35 < off[1] / off[0] < 0.65, off


def _first_steps(n, dt, theta=1.0, steps=1):
    """The projection stage's ln change of the vortex's amplitude in each of the
    first steps from the exact lattice, without the PPE's density term and without
    shifting (the lattice survives a few steps unshifted)."""
    case = TaylorGreenCase(model="VISC-01", n=n, dt=dt)
    cfg = dataclasses.replace(case.config(), alpha=0.0, shifting=False,
                              pressure_theta=theta)
    solver = Solver(cfg, case.initial_flow(cfg))
    budget = ModeBudget(lambda p: exact_velocity(p, 0.0, RE), solver.volume)
    solver.observer = budget
    changes = []
    for _ in range(steps):
        before = budget.sums["projection"]
        solver.step()
        changes.append(budget.sums["projection"] - before)
    return changes, math.exp(-8.0 * math.pi**2 / RE * dt)


@pytest.mark.parametrize("dt", [DT_CFL_50, DT_CFL_50 / 2])
def test_the_solvers_first_projection_is_the_time_error(dt):
    """From the exact lattice the discrete divergence of the vortex vanishes by
    symmetry, so the first projection's change is the time error alone: measured
    0.4 % from the closed form at both steps, within the 2 % that the next order
    (1.05 % at the larger step, the test above) and the lattice's own error leave."""
    (change,), _ = _first_steps(50, dt)
    assert abs(change / _closed_form(dt, 1.0) - 1.0) < 0.02, change


@pytest.mark.parametrize("theta", [0.75, 0.6, 0.5])
def test_pressure_theta_scales_the_time_error_by_two_theta_minus_one(theta):
    """The second step takes 1 - theta of the impulse from the old pressure at r_n,
    which moves the impulse's centre by (1 - theta) dt and its error by the factor
    2 theta - 1 (0.5, 0.2, 0): measured 0.499-0.504, 0.201-0.203, 0.002 times theta =
    1's, within the 0.05 that the deforming lattice's second step leaves at theta = 1
    (0.995-1.006 measured)."""
    (first, second), amplitude = _first_steps(50, DT_CFL_50, theta, steps=2)
    assert abs(first / _closed_form(DT_CFL_50, 1.0) - 1.0) < 0.02, first
    ratio = second / _closed_form(DT_CFL_50, amplitude)
    assert abs(ratio - (2.0 * theta - 1.0)) < 0.05, ratio


def test_the_steps_are_weighted_and_counted_as_the_solver_takes_them():
    """Two steps written out: the first projects fully whatever theta (the solver has
    no old pressure then), the second has weight 2 theta - 1 and the amplitude of its
    start, e^{b dt}; and the fitted metric over one step of two series points is the
    share of that step exactly (a line through two points)."""
    dt, b = 0.01, -8.0 * math.pi**2 / RE
    for theta in (1.0, 0.6):
        ln_error = projection_time_ln_error(dt, RE, 2, theta)
        expected = [0.0, -math.pi**2 * dt**2,
                    -math.pi**2 * dt**2 * (1.0 + (2.0 * theta - 1.0) * math.exp(2 * b * dt))]
        assert np.allclose(ln_error, expected, rtol=1e-14, atol=0.0), (theta, ln_error)
        assert projection_time_share(dt, RE, 1, theta) == pytest.approx(dt * RE / 8.0,
                                                                         rel=1e-12)
    assert decay_rate_time_error([0.0, dt], dt, RE, 0.6) == pytest.approx(dt * RE / 8.0,
                                                                          rel=1e-9)
    assert math.isnan(decay_rate_time_error([], dt, RE))
    assert math.isnan(decay_rate_time_error([0.5], dt, RE))


def test_the_share_is_dt_re_mean_a_squared_over_8():
    """The summed closed form against its integral dt Re <A^2> / 8 (theta = 1) and
    (2 theta - 1) times it after the first step: the sum and the integral differ at
    first order in b dt (0.2-0.5 % here), so 1 %."""
    b = -8.0 * math.pi**2 / RE
    for dt, t in ((0.0021125, 2.0), (0.0065, 1.0)):
        steps = round(t / dt)
        mean_a2 = (1.0 - math.exp(2.0 * b * steps * dt)) / (-2.0 * b * steps * dt)
        expected = dt * RE * mean_a2 / 8.0
        assert abs(projection_time_share(dt, RE, steps) / expected - 1.0) < 0.01
        at_06 = projection_time_share(dt, RE, steps, theta=0.6)
        first = K**2 * dt**2 / 4.0 / (-b * steps * dt)
        assert abs(at_06 - (0.2 * (expected - first) + first)) < 0.01 * 0.2 * expected
    assert projection_time_share(0.002, RE, 0) == 0.0


def test_the_time_error_in_the_fitted_decay_rate():
    """decay_rate_time_error fits the metric's log KE line to the closed form's
    amplitude: over a short run (A^2 within 2 % of 1) the slope's error is
    pi^2 dt / |b| = dt Re / 8 at theta = 1, and 2 theta - 1 of that after the first
    step otherwise.  Over the whole run at 100^2 (dt = 0.0021, t = 2; the records'
    series has 200 times) it is +0.69 %, below the amplitude share's +0.80 %: the
    error grows as the integral of A^2, concave in t, and a line fitted to a concave
    curve has a smaller slope than its chord."""
    t = np.linspace(0.0, 0.01, 101)
    dt = 1e-4
    expected = dt * RE / 8.0
    assert decay_rate_time_error(t, dt, RE) == pytest.approx(expected, rel=0.02)
    assert decay_rate_time_error(t, dt, RE, theta=0.6) == pytest.approx(0.2 * expected,
                                                                         rel=0.05)
    full = decay_rate_time_error(np.linspace(0.0, 2.0, 200), 0.0021125, RE)
    chord = projection_time_share(0.0021125, RE, round(2.0 / 0.0021125))
    assert 0.5 * chord < full < chord, (full, chord)
