"""The Taylor-Green case's end-of-run diagnostics (harness.cases.taylor_green):
the L1 error split along the exact mode, and the model's viscous term of the exact
mode on the particles the run ends with."""
import math

import numpy as np
import pandas as pd
import pytest

from harness import particles
from harness.cases.taylor_green import (TaylorGreenCase, decay_rate_error, exact_velocity,
                                        mode_errors, viscous_term_error)
from harness.report.flows import _derived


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
    # the metric and its late-window diagnostic are the one fit of the record's own
    # series (two steps: the late window holds the last point's two, t >= 1e-5)
    fit = decay_rate_error(record["series_t"], record["series_ke"], 100.0)
    assert record["decay_rate_error"] == abs(fit)
    assert record["decay_rate"] == pytest.approx(record["decay_rate_exact"] * (1 + fit))
    assert record["decay_rate_error_late"] == decay_rate_error(
        record["series_t"], record["series_ke"], 100.0, 1e-5)
    a, rest, l1 = (record["amplitude_error_final"], record["l1_residual_error_final"],
                   record["l1_velocity_error"])
    assert abs(rest - abs(a)) * (1 - 1e-9) <= l1 * (1 + 1e-9) and l1 <= (abs(a) + rest) * (1 + 1e-9)
    assert math.isfinite(a) and rest >= 0


def _two_rate_series(e_early, e_late, re=100.0, kink=1.0):
    """KE(t) on [0, 2] decaying at b (1 + e_early) until ``kink``, then at
    b (1 + e_late), continuous at the kink."""
    b = -8.0 * math.pi**2 / re
    t = np.linspace(0.0, 2.0, 401)
    log_amp = np.where(t < kink, b * (1 + e_early) * t,
                       b * (1 + e_early) * kink + b * (1 + e_late) * (t - kink))
    return t, np.exp(2.0 * log_amp)


def test_decay_rate_error_is_signed_and_its_window_chooses_the_phase():
    """One rate throughout: the fit returns its error with its sign, whatever the
    window.  A fast start (+2 %) and a slow end (-0.5 %): the whole-run fit lands
    between them, the fit over the second half returns the end's -0.5 % exactly."""
    t, ke = _two_rate_series(0.004, 0.004)
    assert decay_rate_error(t, ke, 100.0) == pytest.approx(0.004, abs=1e-12)
    t, ke = _two_rate_series(-0.003, -0.003)
    assert decay_rate_error(t, ke, 100.0, 1.0) == pytest.approx(-0.003, abs=1e-12)
    t, ke = _two_rate_series(0.02, -0.005)
    whole = decay_rate_error(t, ke, 100.0)
    assert -0.005 + 1e-3 < whole < 0.02 - 1e-3
    assert decay_rate_error(t, ke, 100.0, 1.0) == pytest.approx(-0.005, abs=1e-12)
    # a window with one time in it has no slope (a run of a step or two)
    assert math.isnan(decay_rate_error(t, ke, 100.0, 2.0))


def test_the_report_derives_the_late_fit_for_records_written_without_it():
    """A record from before decay_rate_error_late was recorded gets it from its
    kinetic-energy series; one that has it keeps its own value; both get the signed
    whole-run error from decay_rate / decay_rate_exact."""
    b = -8.0 * math.pi**2 / 100.0
    t, ke = _two_rate_series(0.02, -0.005)
    old = {"decay_rate": b * 1.01, "decay_rate_exact": b, "series_t": list(t),
           "series_ke": list(ke), "re": 100.0, "t_end": 2.0}
    new = {**old, "decay_rate": b * 0.99, "decay_rate_error_late": 0.123}
    df = _derived(pd.DataFrame([old, new]), "taylor_green")
    assert df["decay_rate_error_late"].tolist() == pytest.approx([-0.005, 0.123], abs=1e-12)
    assert df["decay_rate_error_signed"].tolist() == pytest.approx([0.01, -0.01], abs=1e-12)


def test_the_report_derives_the_time_error_from_each_records_step_and_theta():
    """decay_rate_error_time comes from the record's dt_used, Re, series times and
    pressure_theta (1 for a record from before that field, or one left empty); a
    record without a series or a step gets NaN, and the other rows still theirs."""
    from harness.cases.taylor_green import decay_rate_time_error

    b = -8.0 * math.pi**2 / 100.0
    t = list(np.linspace(0.0, 2.0, 200))
    base = {"decay_rate": b, "decay_rate_exact": b, "series_t": t, "series_ke": t,
            "re": 100.0, "t_end": 2.0, "decay_rate_error_late": 0.0, "dt_used": 0.0021125}
    rows = [base, {**base, "pressure_theta": 0.6}, {**base, "pressure_theta": None},
            {**base, "series_t": None}, {**base, "dt_used": None}]
    got = _derived(pd.DataFrame(rows), "taylor_green")["decay_rate_error_time"].tolist()
    at_1 = decay_rate_time_error(t, 0.0021125, 100.0)
    at_06 = decay_rate_time_error(t, 0.0021125, 100.0, 0.6)
    assert got[:3] == pytest.approx([at_1, at_06, at_1], rel=1e-12)
    assert at_06 < 0.3 * at_1       # theta is used, not ignored
    assert math.isnan(got[3]) and math.isnan(got[4])
