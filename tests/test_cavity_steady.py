"""The cavity case's steady time: found from the kinetic-energy series alone, so a
run resumed after it records the time the uninterrupted run records."""
import math

import numpy as np
import pytest

from conftest import kill_case_after
from harness.cases.cavity import CavityCase, steady_time


def test_the_steady_time_is_where_the_relative_rate_first_falls_below_the_tolerance():
    """KE = 1 + exp(-t) sampled every 0.01: |dKE/dt| / KE over the last unit of time
    is exp(-t) (e - 1) / (1 + exp(-t)), below tol from t* = ln((e - 1 - tol) / tol) on;
    the scan must return the first sample past t*.  Scanning in two pieces (what the
    watch does as the series grows) gives the same time."""
    tol = 1e-3
    t = list(np.arange(0, 20, 0.01))
    ke = [1 + math.exp(-x) for x in t]
    exact = math.log((math.e - 1 - tol) / tol)
    found = steady_time(t, ke, tol)
    assert exact <= found < exact + 0.01 + 1e-12
    first = steady_time(t[:500], ke[:500], tol)
    assert first is None and steady_time(t, ke, tol, start=500) == found
    assert steady_time(t, ke, 1e-12) is None
    # the start-up is not scanned: a flat series is steady at t_min, not before
    assert steady_time(t, [1.0] * len(t), tol) == pytest.approx(2.0)


def test_a_cavity_resumed_after_its_steady_time_records_that_time(tmp_path, monkeypatch):
    """n = 16, Re = 100 (step 0.0203, a series entry every 10 steps), steady tolerance
    0.12: the rate is 0.174, 0.157, 0.131, 0.108 at the entries t = 2.03 ... 2.64, so
    the steady time is 2.64, not the first entry scanned.  The first run is killed at
    step 140 (t = 2.84, a checkpoint step, after the steady time); the rerun resumes
    there and runs to t = 4.  Before, the steady time lived only in the killed process,
    and the resumed run recorded the time of its first step, 2.864."""
    monkeypatch.setenv("HARNESS_CHECKPOINT_DIR", str(tmp_path / "ck"))
    case = CavityCase(model="VISC-01", n=16, re=100.0, t_end=4.0, steady_tol=0.12,
                      checkpoint_every=20)
    whole = case.run()
    assert whole["steady_time"] == pytest.approx(2.64, abs=0.01)

    kill_case_after(monkeypatch, case, 140)
    (checkpoint,) = (tmp_path / "ck").glob("*.npz")
    assert np.load(checkpoint)["step"] == 140
    resumed = case.run()
    assert resumed["steady_time"] == whole["steady_time"]
    assert resumed["u_min"] == pytest.approx(whole["u_min"], abs=1e-9)
