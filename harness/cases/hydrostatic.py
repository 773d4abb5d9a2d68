"""Hydrostatic tank: fluid at rest in a closed unit box under gravity g = 1.

``start = "rest"`` begins from the hydrostatic pressure (does the solver
hold the equilibrium?); ``"impulsive"`` from p = 0 (does it find it?  The
sloshing this starts decays on the viscous time L^2/nu = 100, so its
velocities are still there at t = 1).
The box is closed, so the pressure is defined up to a constant; we compare
p - mean(p) with rho g (mean(y) - y), relative to rho g H, after t_end, and
the spurious velocity max |u| relative to sqrt(g H).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .. import particles
from ..isph.mirror import BoxWalls
from .base import require
from .isph_common import (ISPHCase, config_for, initial_state, require_wall_support,
                          run_solver, solver_metrics)

LAYERS = 4


def tank_layout(n):
    """(pos, is_wall): the unit box, n x n fluid particles inside LAYERS wall layers."""
    pos, inside = particles.lattice(n, 2, pad=LAYERS)
    return pos, ~inside


def hydrostatic_pressure(pos, g=1.0, rho=1.0):
    """rho g (1 - y): the pressure at rest, zero at the lid."""
    return rho * g * (1.0 - pos[:, 1])


@dataclass(frozen=True)
class HydrostaticCase(ISPHCase):
    kind: ClassVar[str] = "hydrostatic"

    nu: float = 0.01
    start: str = "rest"

    def __post_init__(self):
        super().__post_init__()
        require_wall_support(self, LAYERS)
        require(self.start in ("rest", "impulsive"), "start", self.start,
                "'rest' (hydrostatic pressure at t = 0) or 'impulsive' (p = 0 at t = 0)")

    def label(self) -> str:
        return f"hydrostatic-{self.model}-n{self.n}"

    def run(self) -> dict:
        g = 1.0
        pos, wall = tank_layout(self.n)
        cfg = config_for(self, nu=self.nu, u_ref=math.sqrt(g), gravity=(0.0, -g))
        state = initial_state(pos, np.zeros_like(pos), wall)
        if self.start == "rest":
            state.pressure[:] = hydrostatic_pressure(pos, g, cfg.rho)
        solver, wall_s = run_solver(self, cfg, state,
                                    domain=(np.zeros(2), np.ones(2)), series_every=5,
                                    wall_geometry=(BoxWalls(lo=(0.0, 0.0), hi=(1.0, 1.0)),))
        st = solver.state
        f = solver.fluid
        p = st.pressure[f] - st.pressure[f].mean()
        y = st.pos[f, 1]
        exact = g * (y.mean() - y)
        speed = np.sqrt((st.velocity[f] ** 2).sum(1))
        order = np.argsort(y)
        step = max(1, len(y) // 200)
        return {
            **solver_metrics(solver, wall_s),
            "pressure_error_max": float(np.abs(p - exact).max() / g),
            "pressure_error_rms": float(np.sqrt(np.mean((p - exact) ** 2)) / g),
            "spurious_velocity": float(speed.max() / math.sqrt(g)),
            "profile_y": y[order][::step].tolist(),
            "profile_p": p[order][::step].tolist(),
            "profile_p_exact": exact[order][::step].tolist(),
        }
