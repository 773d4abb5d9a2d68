"""What the ISPH verification cases share: solver set-up, checkpoints, metrics."""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

from ..isph import FlowState, Solver, SolverConfig
from ..isph.config import (ALPHA_SCALINGS, DIVERGENCES, WALL_GHOSTS, WALL_PREDICTIONS,
                           WALL_PRESSURES)
from ..isph.shifting import CARRY_ORDERS
from ..kernels import support_radius
from ..neighbours import MIN_PERIOD_RADII
from .base import case_id, id_neutral, require

def checkpoint_dir() -> Path:
    """Where long runs keep their checkpoints: the runner points this at the
    store's ``<suite>/.checkpoints`` (HARNESS_CHECKPOINT_DIR)."""
    return Path(os.environ.get("HARNESS_CHECKPOINT_DIR", "results/.checkpoints"))


@dataclass(frozen=True)
class ISPHCase:
    """The solver fields every ISPH case kind takes (subclasses add their own
    and may change a default, e.g. ``t_end``)."""

    model: str
    n: int                    # particles per unit length (dx = 1/n)
    t_end: float = 1.0
    kernel: str = "cubic"
    h_factor: float = 1.3
    dt: float = 0.0           # 0: from the CFL and viscous limits
    shift_a: float = 20.0     # 0: no shifting
    alpha_scaling: str = id_neutral("step")  # Eq. 13 alpha: "step", "time" or "advective"
    shift_carry: int = id_neutral(1)  # order of the shifting's velocity carry (1 or 2)
    wall_ghost: str = id_neutral("adami")  # no-slip ghost velocity: "adami" or "mirror"
    divergence: str = id_neutral("plain")  # div u* in the PPE source: "plain" or "corrected"
    # extra PPE solves per step with the wall pressures extrapolated from the last one
    # (0: Adami's wall pressures lag one solve, the default)
    wall_pressure_sweeps: int = id_neutral(0)
    # the wall particles' velocity in div u*: "body_force" (u_w + dt g) or "fixed" (u_w,
    # before 2026-12-17).  The two agree without a body force; the kinds with one keep
    # no record from before the field (they are stale, rerun and not read)
    wall_prediction: str = id_neutral("body_force", recorded_in=("hydrostatic", "poiseuille"))
    # the wall pressures: "adami" (extrapolated from the last solve) or "ppe" (the walls
    # next to the fluid solved with it, 2026-12-17)
    wall_pressure: str = id_neutral("adami")
    # the new pressure's weight in a step's pressure impulse (1: Section 2's
    # projection; 0.5: Crank-Nicolson; SolverConfig.pressure_theta), 2026-12-22
    pressure_theta: float = id_neutral(1.0)

    def __post_init__(self):
        validate_common(self)


def validate_common(case):
    from ..kernels import KERNELS
    from ..operators import ALL_MODELS

    require(case.model in ALL_MODELS, "model", case.model,
            f"unknown model; known: {', '.join(ALL_MODELS)}")
    require(case.n >= 4, "n", case.n, "particles per unit length must be >= 4")
    require(math.isfinite(case.t_end) and case.t_end > 0, "t_end", case.t_end,
            "must be a finite number > 0")
    require(case.kernel in KERNELS, "kernel", case.kernel, f"one of {tuple(KERNELS)}")
    require(case.h_factor > 0, "h_factor", case.h_factor, "must be > 0")
    require(case.dt >= 0, "dt", case.dt, "must be >= 0 (0: from the CFL and viscous limits)")
    require(case.shift_a >= 0, "shift_a", case.shift_a, "must be >= 0 (0: no shifting)")
    require(case.shift_carry in CARRY_ORDERS, "shift_carry", case.shift_carry,
            "order of the shifting's velocity carry: 1 (Lind et al.) or 2 (with the Hessian)")
    require(case.alpha_scaling in ALPHA_SCALINGS, "alpha_scaling", case.alpha_scaling,
            "'step' (Eq. 13 as printed), 'time' (alpha scaled with dt below the limit "
            "step) or 'advective' (below the CFL step)")
    require(case.wall_ghost in WALL_GHOSTS, "wall_ghost", case.wall_ghost,
            "'adami' (Shepard mean around the wall particle) or 'mirror' (linear MLS at "
            "its mirror point)")
    require(isinstance(case.wall_pressure_sweeps, int)
            and not isinstance(case.wall_pressure_sweeps, bool)
            and case.wall_pressure_sweeps >= 0,
            "wall_pressure_sweeps", case.wall_pressure_sweeps,
            "extra PPE solves per step: an integer >= 0 (0: wall pressures lag one solve)")
    require(case.divergence in DIVERGENCES, "divergence", case.divergence,
            "'plain' (Eq. 4) or 'corrected' (trace of the corrected gradient)")
    require(case.wall_prediction in WALL_PREDICTIONS, "wall_prediction", case.wall_prediction,
            "'body_force' (walls at u_w + dt g in div u*) or 'fixed' (at u_w)")
    require(case.wall_pressure in WALL_PRESSURES, "wall_pressure", case.wall_pressure,
            "'adami' (extrapolated from the last PPE solve) or 'ppe' (solved with it)")
    require(isinstance(case.pressure_theta, (int, float))
            and not isinstance(case.pressure_theta, bool)
            and 0.5 <= case.pressure_theta <= 1.0, "pressure_theta", case.pressure_theta,
            "the new pressure's weight in the step's pressure impulse: a number in "
            "[0.5, 1] (1: Section 2's projection, 0.5: Crank-Nicolson)")
    require(case.wall_pressure == "adami" or case.wall_pressure_sweeps == 0,
            "wall_pressure_sweeps", case.wall_pressure_sweeps,
            "sweeps re-extrapolate Adami's wall pressures; with wall_pressure = 'ppe' "
            "the walls are solved for (use 0)")


def require_wall_support(case, layers):
    """The case's kernel support fits in its ``layers`` rows of wall particles: a fluid
    particle at dx / 2 from the wall reaches ``support - dx / 2`` into it, and the rows
    lie at depths dx / 2 ... (layers - 1/2) dx.  A wider kernel (h_factor 2.0 with the
    quintic's 3 h, say) would sum over a truncated support next to the walls, which no
    wall condition corrects."""
    reach = support_radius(case.kernel, case.h_factor)   # in dx, since h = h_factor dx
    require(reach <= layers + 1e-12, "h_factor", case.h_factor,
            f"the {case.kernel} kernel's support ({reach:g} dx) exceeds the "
            f"{layers} wall layers of this case")


def require_period_fits(case, length=1.0):
    """The periodic length takes the neighbour search's radius (kernel support plus the
    solver's skin) :data:`~harness.neighbours.MIN_PERIOD_RADII` times, which a coarse n
    with a wide kernel does not (n = 10 at h = 2.0 dx: radius 0.42 in a box of 1)."""
    radii = support_radius(case.kernel, case.h_factor) + SolverConfig.skin  # in dx
    smallest = math.ceil(MIN_PERIOD_RADII * radii / length - 1e-9)
    require(case.n >= smallest, "n", case.n,
            f"the periodic length {length:g} is shorter than {MIN_PERIOD_RADII} neighbour "
            f"radii ({radii:g} dx) with the {case.kernel} kernel at h_factor = "
            f"{case.h_factor:g}; use n >= {smallest}")


def config_for(case, *, nu, u_ref, gravity=(0.0, 0.0), period=()):
    return SolverConfig(model=case.model, dx=1.0 / case.n, nu=nu, kernel=case.kernel,
                        h_factor=case.h_factor, dt=case.dt or None, u_ref=u_ref,
                        gravity=gravity, period=period, shifting=case.shift_a > 0,
                        shift_a=case.shift_a or 1.0, alpha_scaling=case.alpha_scaling,
                        shift_carry=case.shift_carry, wall_ghost=case.wall_ghost,
                        divergence=case.divergence,
                        wall_pressure_sweeps=case.wall_pressure_sweeps,
                        wall_prediction=case.wall_prediction,
                        wall_pressure=case.wall_pressure,
                        pressure_theta=float(case.pressure_theta))


def run_solver(case, cfg, state, *, domain=None, t_end=None, stops=(), on_stop=None,
               series_every=1, checkpoint_every=0, callback=None, constraint=None,
               wall_geometry=None):
    """Run to t_end, calling on_stop(solver, t) at each time in ``stops``.

    ``wall_geometry``: the case's walls (:mod:`harness.isph.mirror`), for the
    mirror-point ghost velocities.

    ``callback(solver)`` after every step may return True to stop early.

    Long runs checkpoint to checkpoint_dir()/<case id>.npz and resume from it;
    the checkpoint is removed once the case has finished.
    """
    ck = checkpoint_dir() / f"{case_id(case)}.npz" if checkpoint_every else None
    if ck is not None:
        solver = Solver.resume(cfg, state, ck, domain=domain, checkpoint_every=checkpoint_every,
                               series_every=series_every, constraint=constraint,
                               wall_geometry=wall_geometry)
    else:
        solver = Solver(cfg, state, domain=domain, series_every=series_every,
                        constraint=constraint, wall_geometry=wall_geometry)
    stopped = False
    for t_stop in sorted(stops) + [t_end if t_end is not None else case.t_end]:
        if stopped:
            break
        if solver.state.t < t_stop - 0.5 * solver.dt:
            solver.run(t_stop, callback=callback)
            # the callback ended the run before t_stop
            stopped = solver.state.step < int(round(t_stop / solver.dt))
        if on_stop is not None and not stopped:
            on_stop(solver, t_stop)
    # every leg of a resumed run counts (the state carries its wall time)
    wall = solver.state.wall_s
    if ck is not None:
        ck.unlink(missing_ok=True)
    return solver, wall


def solver_metrics(solver, wall) -> dict:
    st = solver.state
    s = st.series
    out = {
        "steps": int(st.step),
        "dt_used": float(solver.dt),
        "t_final": float(st.t),
        "n_particles": int(len(st.pos)),
        "n_fluid": int(solver.fluid.sum()),
        "solver_wall_s": float(wall),
        # > 0: resumed from a checkpoint; the wall time covers every leg, except
        # those before a checkpoint older than wall_s (before 2026-12-14).
        # solver_wall_s is the time inside the steps (no checkpoints, no probes)
        "resumed_at_step": solver.resumed_at_step,
        "time_per_step_s": float(wall / max(solver.timed_steps, 1)),
        # CPU seconds per step, not inflated by a pause or a busy machine; it and
        # the time_<phase>_s totals cover the steps from timers_from_step on (> 0:
        # resumed from a checkpoint written before they were checkpointed)
        "time_cpu_per_step_s": (float(solver.cpu_per_step)
                                if np.isfinite(solver.cpu_per_step) else None),
        "timers_from_step": int(solver.state.timers_from_step),
        "threads": int(numba.get_num_threads()),
        # the PPE preconditioner's smoothing (the same solution to the CG tolerance);
        # a resumed case records its last leg's (before 2026-12-15: pyamg_symmetric)
        "ppe_cycle": solver.cfg.ppe_cycle,
        # the PPE preconditioner's hierarchy (absent before 2026-12-22: ruge_stuben)
        "ppe_amg": solver.cfg.ppe_amg,
        # steps between renumberings of the fluid particles (0: never; before
        # 2026-12-15 never)
        "reorder_every": int(solver.cfg.reorder_every),
        # over the series' steps (every series_every-th); with series_every = amg_every
        # (the cavity's 10) those are the steps furthest from an AMG rebuild, so this
        # overstates the mean over all steps (cylinder, dx = 0.005: 27.5 against 24.7)
        "ppe_iterations_mean": float(np.mean(s["ppe_iterations"])) if s["ppe_iterations"] else 0.0,
        # over every step from ppe_iterations_from_step on, every solve included (> 0:
        # resumed from a checkpoint without the count, written before commit 2dbbeb5)
        "ppe_iterations_per_step": (float(solver.ppe_iterations_per_step)
                                    if np.isfinite(solver.ppe_iterations_per_step) else None),
        "ppe_iterations_from_step": int(solver.state.ppe_from_step),
        "ppe_residual_max": float(np.max(s["ppe_residual"])) if s["ppe_residual"] else 0.0,
        "max_div_final": float(s["max_div"][-1]) if s["max_div"] else float("nan"),
        "density_error_max": float(np.max(s["density_error"])) if s["density_error"] else 0.0,
        "shift_number": float(solver.cfg.shift_number(solver.dt)),
        # fraction of fluid particles whose shift hit the clip, mean over the steps
        "shift_clipped_mean": (float(np.mean(s["shift_clipped"]))
                               if s.get("shift_clipped") else float("nan")),
    }
    for phase, secs in solver.timers.items():
        out[f"time_{phase}_s"] = float(secs)
    return out


def thin(values, most=200):
    """At most ``most`` evenly spaced entries of a series (for records and plots)."""
    values = list(values)
    if len(values) <= most:
        return [float(v) for v in values]
    idx = np.linspace(0, len(values) - 1, most).round().astype(int)
    return [float(values[i]) for i in idx]


def initial_state(pos, vel, is_wall):
    return FlowState(pos=pos, velocity=vel, is_wall=is_wall)
