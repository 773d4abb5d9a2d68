"""The Taylor-Green case's end-of-run diagnostics (harness.cases.taylor_green):
the L1 error split along the exact mode, and the model's viscous term of the exact
mode on the particles the run ends with."""
import math

import numpy as np
import pytest

from harness import particles
from harness.cases.taylor_green import (TaylorGreenCase, exact_velocity, mode_errors,
                                        viscous_term_error)


def test_mode_errors_split_a_scaled_mode_from_what_is_beside_it():
    """u = 1.013 u_exact + r, r another Fourier mode (orthogonal to the vortex in the
    lattice sum): the amplitude is 0.013 to round-off and the residual is r's L1."""
    pos, _ = particles.lattice(20, 2, pad=0)
    exact = exact_velocity(pos, 0.3, 100.0)
    r = 0.004 * np.stack([np.sin(4 * np.pi * pos[:, 1]), np.cos(6 * np.pi * pos[:, 0])], 1)
    amplitude, residual = mode_errors(1.013 * exact + r, exact)
    assert amplitude == pytest.approx(0.013, abs=1e-12)
    assert residual == pytest.approx(np.abs(r).sum() / np.abs(exact).sum(), rel=1e-10)
    assert mode_errors(exact, exact) == (0.0, 0.0)


def test_the_run_records_its_models_viscous_term_on_its_final_particles():
    """Two steps of 1e-5 move the particles 2e-5 (4e-4 dx at 20^2): the recorded
    viscous-term error is the lattice's for the case's model and kernel to 1e-4
    (VISC-01 with Wendland C2 at h = 2.0 dx, whose lattice value is 0.4 points from
    the cubic spline's at h = 1.3 dx, so a run that used the defaults would fail), and
    the L1 error lies between the difference and the sum of its two parts."""
    case = TaylorGreenCase(model="VISC-01", n=20, t_end=2e-5, dt=1e-5, kernel="wendland2",
                           h_factor=2.0)
    record = case.run()
    pos, _ = particles.lattice(20, 2, pad=0)
    dx = 1.0 / 20
    lattice = viscous_term_error("VISC-01", pos, dx**2, 2.0 * dx, kernel="wendland2")
    default = viscous_term_error("VISC-01", pos, dx**2, 1.3 * dx)
    assert abs(lattice - default) > 4e-3
    assert record["viscous_term_error_final"] == pytest.approx(lattice, abs=1e-4)
    a, rest, l1 = (record["amplitude_error_final"], record["l1_residual_error_final"],
                   record["l1_velocity_error"])
    assert abs(rest - abs(a)) * (1 - 1e-9) <= l1 * (1 + 1e-9) and l1 <= (abs(a) + rest) * (1 + 1e-9)
    assert math.isfinite(a) and rest >= 0
