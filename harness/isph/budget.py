"""Where a flow mode's amplitude goes, sub-step by sub-step of the projection step.

For a flow whose exact solution is one fixed shape m(r) times an amplitude a(t)
(the Taylor-Green vortex: m the vortex at t = 0, a = e^{bt}), the particles'
amplitude at any stage of a step is the volume-weighted projection

    a = sum_i V_i u_i . m(r_i) / sum_i V_i m(r_i) . m(r_i)      (fluid particles)

taken with the velocities and positions of that stage.  The step
(:meth:`harness.isph.solver.Solver._step`) reports four stages to an observer:

* ``start``: u_n at r_n;
* ``viscous``: u* = u_n + dt (nu lap u_n + g) at r_n (Eq. 7), before any other term;
* ``projected``: u_{n+1} at r_{n+1} (Eqs. 8-12): the pressure impulse (with
  ``pressure_theta`` < 1 its explicit old part too) and the move by the mean velocity;
* ``shifted``: after the shift and its velocity carry (and a constraint, if any).

The ln change of a between consecutive stages, summed over the run, splits
ln a(t) / a(0) into a viscous, a projection and a shifting share, whose sum is
exactly ln a(t)/a(0) (with a change between steps, from a constraint, say, kept
apart as ``between``).  Divided by b t (the exact value of that sum) the viscous
share is 1 plus the error of the model's viscous term on the particles the flow
has left (and explicit Euler's time error, +|b| dt / 2 of the rate); the
projection share is what pressure impulse and advection do to the amplitude
(they cancel in the continuum: for this flow Du/Dt = -grad p / rho); the shifting
share is the shift's.  A positive share beside the viscous one, or a viscous share
above 1, decays the mode too fast.
"""
from __future__ import annotations

import math

import numpy as np

#: the stages, in the order the step reports them, and the share each closes
STAGES = ("start", "viscous", "projected", "shifted")
SHARES = {"viscous": "viscous", "projected": "projection", "shifted": "shifting"}


class BudgetUndefined(ValueError):
    """The mode's amplitude reached zero or changed sign: no ln budget."""


class ModeBudget:
    """An observer for :class:`~harness.isph.solver.Solver` (``observer=``) that
    sums the ln change of the amplitude of ``mode`` per stage.

    ``mode(pos)``: the mode's shape at positions (N, d) -> (N, d).  ``volume``:
    the particles' volumes (uniform in the solver).  It sums only what it sees, so
    :meth:`shares` wants the time elapsed since the first stage it saw.  The arrays
    it is given are the step's own, valid only during the call."""

    def __init__(self, mode, volume):
        self.mode = mode
        self.volume = np.asarray(volume, dtype=float)
        self.sums = dict.fromkeys((*SHARES.values(), "between"), 0.0)
        self.first = None      # the amplitude at the first stage seen
        self.last = None       # the amplitude at the last stage seen

    def amplitude(self, pos, velocity, fluid):
        m = self.mode(pos[fluid])
        v = self.volume[fluid][:, None] if self.volume.ndim else self.volume
        return float((v * velocity[fluid] * m).sum() / (v * m * m).sum())

    def __call__(self, stage, pos, velocity, fluid):
        a = self.amplitude(pos, velocity, fluid)
        if not (a > 0.0 and math.isfinite(a)):
            raise BudgetUndefined(f"the mode's amplitude is {a:.3g} at stage {stage!r}: "
                                  f"no ln budget once it has vanished or changed sign")
        if stage == "start":
            if self.first is None:
                self.first = a
            else:
                # what changed the state between two steps (a constraint; a
                # renumbering changes only the sum's order, at round-off)
                self.sums["between"] += math.log(a / self.last)
        else:
            self.sums[SHARES[stage]] += math.log(a / self.last)
        self.last = a

    def total(self):
        """ln a / a_0 over what was seen: the shares' sum."""
        return math.log(self.last / self.first)

    def shares(self, rate, t):
        """Each share divided by rate * t (the exact ln a(t)/a(0), t the time since
        the first stage seen); the viscous one minus 1, so that every number is that
        stage's part of the mode's decay-rate error (signed; > 0: decays too fast)."""
        if self.first is None:
            raise ValueError("no stage seen yet")
        exact = rate * t
        if exact == 0.0:
            raise ValueError(f"rate * t = {exact}: nothing to divide by")
        out = {k: v / exact for k, v in self.sums.items()}
        out["viscous"] -= 1.0
        out["total"] = self.total() / exact - 1.0
        return out
