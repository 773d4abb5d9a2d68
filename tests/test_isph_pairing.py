"""The cubic spline pairs at h = 2 dx in the flow; Wendland C2 does not.

suites/taylor_green_h2.toml widens the kernel to h = 2.0 dx to remove VISC-01's
lattice-sum excess (tests/test_operators.py).  With the cubic spline its 50^2 cases
diverge at step 35 (t = 0.35) with the PPE solved tightly (below): the smallest pair
distance falls steadily from 0.94 dx to 0.18 dx before |u| passes 10 u_ref.  That is the pairing instability of the
B-splines at large h / dx (Dehnen & Aly 2012, MNRAS 425:1068): the cubic spline's
gradient peaks at r = 2/3 h, here 1.33 dx, beyond the lattice spacing, so a closer
pair repels less.  Wendland C2, whose gradient has no such maximum, is free of it,
and the same start keeps its smallest distance near 0.3 dx at t = 0.3 and runs on.

Measured (taylor_green_alpha's scheme, VISC-01, 50^2, lattice start): smallest pair
distance at t = 0.3, cubic 0.188 dx, Wendland C2 0.300 dx.  The bound 0.25 dx lies
between the two.  The cubic spline at h = 1.3 dx (the harness default) reaches
0.14 dx by t = 1 without diverging, so the distance alone is not the test: the
divergence of the one kernel and the run of the other from the same start are.

The divergence is one step's jump (max |u| 0.77 at step 34, 11.3 at step 35), and
whether that step passes is decided within the PPE's tolerance.  Measured: at the
default rtol 1e-8 the Ruge-Stueben hierarchy with classical interpolation diverges at
step 35, the one with direct interpolation (the default since 2026-12-22) passes it
with max |u| 1.3 (VISC-03's run: 2.5), and its pairs go on closing (0.02 dx at t = 2);
smoothed aggregation passes it too.  At rtol 1e-10 all three diverge at step 35.  The
runs part before that step: their states differ by 9e-11 after step 1 and by 0.03 in
velocity at step 34, so the divergence is decided by the whole run's CG round-off,
not by the step-35 solve (a review measured this).  So the divergence is tested with the PPE solved to 1e-10, and
the pairing at the default tolerance.
"""
import dataclasses

import numpy as np
import pytest
from harness.cases.taylor_green import TaylorGreenCase
from harness.isph import Solver, ppe
from harness.isph.solver import SolverDiverged


def _smallest_pair_distance(pos, dx):
    d = pos[:, None, :] - pos[None, :, :]
    d -= np.round(d)                       # the periodic unit box
    r2 = (d**2).sum(axis=2)
    np.fill_diagonal(r2, np.inf)
    return float(np.sqrt(r2.min())) / dx


def _run(kernel, t_end, ppe_rtol=None, ppe_amg=None):
    """Step to t_end or to a divergence; the smallest pair distance at t = 0.3."""
    case = TaylorGreenCase(model="VISC-01", n=50, kernel=kernel, h_factor=2.0,
                           alpha_scaling="advective", shift_carry=2)
    cfg = case.config()
    if ppe_rtol is not None:
        cfg = dataclasses.replace(cfg, ppe_rtol=ppe_rtol)
    if ppe_amg is not None:
        cfg = dataclasses.replace(cfg, ppe_amg=ppe_amg)
    solver = Solver(cfg, case.initial_flow(cfg))
    at_03, diverged = None, None
    while solver.state.t < t_end - 1e-12:
        try:
            solver.step()
        except SolverDiverged as e:
            diverged = e
            break
        if at_03 is None and solver.state.t >= 0.3 - 1e-12:
            at_03 = _smallest_pair_distance(solver.state.pos, 1.0 / case.n)
    return solver, at_03, diverged


def test_cubic_spline_pairs_at_h_2_dx():
    _, at_03, _ = _run("cubic", 0.3)
    assert at_03 < 0.25, at_03


@pytest.mark.parametrize("amg", ppe.AMG_METHODS)
def test_cubic_spline_diverges_at_step_35_with_every_hierarchy_at_rtol_1e_10(amg):
    """With the PPE solved to 1e-10 the divergence no longer depends on the hierarchy
    (at the default 1e-8, classical interpolation diverges at step 35, direct
    interpolation and smoothed aggregation run on)."""
    solver, _, diverged = _run("cubic", 0.5, ppe_rtol=1e-10, ppe_amg=amg)
    assert diverged is not None and diverged.step == 35, (diverged, solver.state.step)


def test_wendland_c2_runs_from_the_same_start_at_h_2_dx():
    solver, at_03, diverged = _run("wendland2", 0.5)
    assert diverged is None, diverged
    assert at_03 > 0.25, at_03
    # the vortex decays: no particle is faster than the start's 1.0
    assert np.abs(solver.state.velocity).max() < 1.0
