"""Taylor-Green vortex in the periodic unit box: a viscous flow with an exact solution.

u = -U e^{bt} cos(2 pi x) sin(2 pi y),  v = U e^{bt} sin(2 pi x) cos(2 pi y),
b = -8 pi^2 / Re (Re = U L / nu, U = L = 1).  Kinetic energy decays as
e^{2bt}.  Metrics: the decay rate fitted to log KE(t) over the whole run against
b, and the L1 velocity error sum|u - u_exact| / sum|u_exact| at t_end (particles
compared with the exact field at their own positions).  The same fit over the
second half of the run is recorded beside it (:func:`decay_rate_error`).

Two diagnostics of where that error comes from, at t_end (:func:`mode_errors`,
:func:`viscous_term_error`): the L1 error split into the vortex's amplitude
(the velocity's projection on the exact mode) and what is left beside it; and
the model's viscous term of the exact mode evaluated on the particles as the
flow has left them, against the exact -8 pi^2 u.  That last number is the
patch test on the flow's own layout: a model whose discrete Laplacian is off
there by a fixed fraction decays the vortex too slowly or too fast by that
fraction at every resolution.

``density_ref``: the reference of Eq. 13's density term, rho*/rho_0.  "initial"
(the default) takes each particle's summation density at t = 0, so a disordered
start keeps its disorder as the target and the density term pulls particles back
towards it against the shifting, the harder the smaller dt (alpha / dt^2).
"lattice" takes the summation density of the undisturbed lattice (uniform): the
discrete rho_0 of the fluid at rest.  On a lattice start the two are the same.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .. import operators, particles
from ..isph import Solver
from ..kernels import support_radius
from ..neighbours import find_neighbours
from .base import id_neutral, require
from .isph_common import (ISPHCase, config_for, initial_state, require_period_fits, run_solver,
                          solver_metrics, thin)


DENSITY_REFS = ("initial", "lattice")


def lattice_density(cfg, lattice):
    """Eq. 1's summation density of the undisturbed periodic lattice ``lattice``,
    per particle (uniform), as a solver on it measures its reference."""
    return Solver(cfg, initial_state(lattice, np.zeros_like(lattice),
                                     np.zeros(len(lattice), bool))).state.density_ref


def exact_rate(re):
    """b = -8 pi^2 / Re, the exact decay rate of the vortex's amplitude."""
    return -8.0 * math.pi**2 / re


def exact_velocity(pos, t, re, u0=1.0):
    b = exact_rate(re)
    x, y = pos[:, 0], pos[:, 1]
    e = u0 * math.exp(b * t)
    return np.stack([-e * np.cos(2 * np.pi * x) * np.sin(2 * np.pi * y),
                     e * np.sin(2 * np.pi * x) * np.cos(2 * np.pi * y)], axis=1)


def decay_rate_error(t, kinetic_energy, re, t_from=0.0):
    """Signed error b_fit / b - 1 of the decay rate b_fit fitted (least squares) to
    log KE(t) / 2 over the series' times t >= ``t_from`` (> 0: the fit is too fast);
    NaN where that window holds fewer than two times.

    The whole run (``t_from`` = 0) is the metric; the second half of it is a
    diagnostic: the fit averages over a start on the lattice, where the mode decays
    several per cent too fast at the CFL step, a break-up near t = 0.1-0.15 that hands
    about 1 % back to the mode, and the developed flow (docs/verification-flows.md,
    2026-12-22), so its value depends on the window by more than the issue's 0.3 %.
    """
    t, ke = np.asarray(t, dtype=float), np.asarray(kinetic_energy, dtype=float)
    window = t >= t_from
    if np.unique(t[window]).size < 2:
        return math.nan  # a run of a step or two: no slope in that window
    b = exact_rate(re)
    return float(np.polyfit(t[window], np.log(ke[window]), 1)[0] / 2.0 / b - 1.0)


def mode_errors(velocity, exact):
    """The velocity error split along the exact mode: (amplitude, residual L1).

    ``amplitude`` is a in u = (1 + a) u_exact + r with r orthogonal to u_exact
    (sum over particles and components): the decay's share of the error, signed
    (> 0: the vortex kept too much energy).  ``residual L1`` is sum|r| / sum|u_exact|,
    the error that is not a scaling of the mode (noise, distortion)."""
    err = velocity - exact
    a = float((err * exact).sum() / (exact * exact).sum())
    return a, float(np.abs(err - a * exact).sum() / np.abs(exact).sum())


def viscous_term_error(model, pos, volume, h, kernel="cubic", eta=None, re=100.0,
                       period=(1.0, 1.0)):
    """The model's Laplacian of the Taylor-Green mode on the particles ``pos``,
    projected on the exact -8 pi^2 u, minus 1 (signed; > 0: too strong).  On the
    lattice this is the model's lattice-sum error on the vortex
    (tests/test_operators.py::_taylor_green_mode_scale); after a run, the same on
    the layout the flow and the shifting produced.  The mode's amplitude does not
    matter (the operators are linear), so it is taken at t = 0; ``eta`` None: the
    operators' default."""
    u = exact_velocity(pos, 0.0, re)
    nb = find_neighbours(pos, support_radius(kernel, h), period=period)
    lap = operators.laplacian(model, pos, u, volume, h, kernel=kernel, eta=eta, neighbours=nb)
    target = -8.0 * math.pi**2 * u
    return float((lap * target).sum() / (target * target).sum() - 1.0)


def projection_time_share(dt, re, steps, theta=1.0):
    """The projection step's first-order time error in the vortex's amplitude after
    ``steps`` steps of ``dt``, as a share of the decay-rate error (closed form; > 0:
    decays too fast).  ``harness budget`` prints it beside the projection's share.

    The step takes the pressure impulse at the predicted positions r* (Eqs. 8-11;
    with ``pressure_theta`` < 1, a share 1 - theta of it from the old pressure's
    gradient, stored at the last step's r*, which is r_n to O(dt^2) but for the shift
    since), where the midpoint of the move would make it second order.  Along a
    particle's path r* - r_{n+1/2} = dt u / 2 + O(dt^2), so the impulse is off by
    (2 theta - 1) (dt^2 / 2) (u . grad) grad p / rho.  For the vortex u = A m,
    p / rho = -(A^2 / 4) (cos 2kx + cos 2ky) with k = 2 pi, and (u . grad) grad p / rho
    has the projection A^3 k^2 / 2 on m (<m, m> = 1/2 over the box); so each step
    changes ln A by -(2 theta - 1) k^2 dt^2 A^2 / 4 = -(2 theta - 1) pi^2 dt^2 A^2
    beyond the exact change.  That is the amplitude's side of the projection's
    kinetic-energy loss dt^2 |grad p|^2 / rho^2 per step (docs/verification-flows.md,
    "The projection's energy loss": over the box the mean of |grad p|^2 / rho^2 is
    2 pi^2 A^2 times that of |u|^2, so ln KE loses 2 pi^2 dt^2 A^2 per step, twice
    ln A's loss).  The first step projects fully (theta = 1: there is no old
    pressure).  Summed with
    A = e^{b t_n} and divided by b t, at theta = 1 this is dt Re <A^2> / 8 to first
    order, <A^2> the mean over the run: 0.80 % at 100^2 to t = 2 with the step the
    suites take there (dt = 0.0021), 2.47 % at 50^2 (dt = 0.0065).  Checked against
    the scheme with exact (spectral) spatial operators and against the solver's own
    first steps: tests/test_isph_time_error.py."""
    if steps <= 0:
        return 0.0
    b = exact_rate(re)
    return float(projection_time_ln_error(dt, re, steps, theta)[-1] / (b * steps * dt))


def projection_time_ln_error(dt, re, steps, theta=1.0):
    """ln A's error from the projection's first-order time error after 0, 1, ...,
    ``steps`` steps (:func:`projection_time_share`): the sum over the steps so far of
    -(2 theta - 1) pi^2 dt^2 A_n^2 (theta = 1 in the first), A_n = e^{b n dt}."""
    b = exact_rate(re)
    n = np.arange(steps)
    weight = np.where(n == 0, 1.0, 2.0 * theta - 1.0)
    per_step = -weight * math.pi**2 * dt**2 * np.exp(2.0 * b * n * dt)
    return np.concatenate([[0.0], np.cumsum(per_step)])


def decay_rate_time_error(t, dt, re, theta=1.0):
    """The projection's first-order time error (:func:`projection_time_share`) as it
    shows in the recorded metric: :func:`decay_rate_error` of the kinetic energy
    e^{2 b t + 2 e(t)} at the record's series times ``t``, e(t) the ln-amplitude
    error of the round(t / dt) steps taken by then (signed; > 0: too fast)."""
    t = np.asarray(t, dtype=float)
    if np.unique(t).size < 2:
        return math.nan       # as decay_rate_error: no slope
    steps = np.rint(t / dt).astype(np.int64)
    ln_error = projection_time_ln_error(dt, re, int(steps.max()), theta)[steps]
    b = exact_rate(re)
    return decay_rate_error(t, np.exp(2.0 * b * t + 2.0 * ln_error), re)


def amplitude_budget(case, every):
    """Run ``case`` (no checkpoints, nothing stored) with a
    :class:`harness.isph.budget.ModeBudget` on the vortex and yield (t, shares)
    every ``every`` time units (rounded to whole steps, at least one) and at the end:
    each sub-step's share of the amplitude's decay-rate error (``harness budget``),
    and as ``projection_time`` the projection's time error (:func:`projection_time_share`).
    ValueError for an ``every`` that is not a positive finite number or a run
    shorter than half a step."""
    from ..isph.budget import ModeBudget

    if not (math.isfinite(every) and every > 0):
        raise ValueError(f"every = {every}: must be a positive finite time")
    cfg = case.config()
    solver = Solver(cfg, case.initial_flow(cfg))
    last = int(round(case.t_end / solver.dt))
    if last < 1:
        raise ValueError(f"t_end = {case.t_end:g} is less than half a step "
                         f"(dt = {solver.dt:.3g}): nothing to run")
    budget = ModeBudget(lambda pos: exact_velocity(pos, 0.0, case.re), solver.volume)
    solver.observer = budget
    rate = exact_rate(case.re)
    per = max(1, int(round(every / solver.dt)))
    while solver.state.step < last:
        target = min(last, (solver.state.step // per + 1) * per)
        while solver.state.step < target:
            solver.step()
        shares = budget.shares(rate, solver.state.t)
        shares["projection_time"] = projection_time_share(
            solver.dt, case.re, int(solver.state.step), case.pressure_theta)
        yield solver.state.t, shares


#: steps between checkpoints (rounded down to a multiple of the AMG rebuild interval,
#: as the cavity does, so a resumed run rebuilds its hierarchy on the same steps).  Not
#: a case field: where a run checkpoints does not change its result, so it is not part
#: of the case id.  A 150^2 case at h = 2.0 dx takes about 1 h (suites/taylor_green_h2)
CHECKPOINT_STEPS = 1000


@dataclass(frozen=True)
class TaylorGreenCase(ISPHCase):
    kind: ClassVar[str] = "taylor_green"

    t_end: float = 2.0
    re: float = 100.0
    amplitude: float = 0.0     # initial disorder, in dx
    seed: int = 1
    density_ref: str = id_neutral("initial")  # Eq. 13's rho_0: "initial" or "lattice"

    def __post_init__(self):
        super().__post_init__()
        require_period_fits(self)
        require(math.isfinite(self.re) and self.re > 0, "re", self.re,
                "must be a finite number > 0")
        require(0 <= self.amplitude <= 1, "amplitude", self.amplitude, "must lie in [0, 1]")
        # a periodic box has no walls: another value would be a new case id for the
        # same run
        require(self.wall_ghost == "adami", "wall_ghost", self.wall_ghost,
                "has no effect in the periodic Taylor-Green box (no walls)")
        require(self.density_ref in DENSITY_REFS, "density_ref", self.density_ref,
                "'initial' (each particle's summation density at t = 0) or 'lattice' "
                "(that of the undisturbed lattice)")
        require(self.wall_pressure_sweeps == 0, "wall_pressure_sweeps",
                self.wall_pressure_sweeps,
                "has no effect in the periodic Taylor-Green box (no walls)")
        require(self.wall_prediction == "body_force", "wall_prediction",
                self.wall_prediction,
                "has no effect in the periodic Taylor-Green box (no walls)")
        require(self.wall_pressure == "adami", "wall_pressure", self.wall_pressure,
                "has no effect in the periodic Taylor-Green box (no walls)")

    def label(self) -> str:
        dis = f"-a{self.amplitude:g}" if self.amplitude else ""
        return f"tg-{self.model}-n{self.n}{dis}"

    def config(self):
        return config_for(self, nu=1.0 / self.re, u_ref=1.0, period=(1.0, 1.0))

    def initial_flow(self, cfg):
        """The start: the (perturbed) lattice with the exact velocity, and with
        ``density_ref = "lattice"`` the lattice's reference density."""
        lattice, _ = particles.lattice(self.n, 2, pad=0)
        pos = particles.perturb(lattice, 1.0 / self.n, self.amplitude, self.seed) % 1.0
        state = initial_state(pos, exact_velocity(pos, 0.0, self.re), np.zeros(len(pos), bool))
        if self.density_ref == "lattice":
            state.density_ref = lattice_density(cfg, lattice)
        return state

    def run(self) -> dict:
        dx = 1.0 / self.n
        cfg = self.config()
        state = self.initial_flow(cfg)
        pos = state.pos.copy()
        every = CHECKPOINT_STEPS - CHECKPOINT_STEPS % cfg.amg_every
        solver, wall = run_solver(self, cfg, state, checkpoint_every=every)
        st = solver.state
        t = np.array(st.series["t"])
        ke = np.array(st.series["kinetic_energy"])
        b = exact_rate(self.re)
        error = decay_rate_error(t, ke, self.re)
        exact = exact_velocity(st.pos, st.t, self.re)
        l1 = float(np.abs(st.velocity - exact).sum() / np.abs(exact).sum())
        amplitude, residual = mode_errors(st.velocity, exact)
        ke_exact = 0.5 * dx * dx * (exact_velocity(pos, 0, self.re) ** 2).sum() \
            * np.exp(2 * b * t)
        return {
            **solver_metrics(solver, wall),
            "decay_rate": b * (1.0 + error),
            "decay_rate_exact": b,
            "decay_rate_error": abs(error),
            "decay_rate_error_late": decay_rate_error(t, ke, self.re, 0.5 * self.t_end),
            "l1_velocity_error": l1,
            "amplitude_error_final": amplitude,
            "l1_residual_error_final": residual,
            "viscous_term_error_final": viscous_term_error(
                cfg.model, st.pos, solver.volume, solver.h, cfg.kernel, cfg.eta, self.re),
            "series_t": thin(t),
            "series_ke": thin(ke),
            "series_ke_exact": thin(ke_exact),
        }
