"""Channel flows between walls at y = 0 and y = 1, periodic in x (length 1).

* Poiseuille (Morris, Fox & Zhu 1997): body force F along x, both walls at
  rest; u(y, t) = F/(2 nu) y (1 - y) - sum_k 4 F / (nu pi^3 (2k+1)^3)
  sin((2k+1) pi y) exp(-(2k+1)^2 pi^2 nu t).  We take nu = 1 and F = 8, so
  the steady centre-line velocity is 1 and t = 1 is steady to 5e-5.
* Couette start-up: the top wall moves at U = 1, no force; u(y, t) = U y +
  sum_k 2 U (-1)^k / (k pi) sin(k pi y) exp(-k^2 pi^2 nu t).

Metrics at each ``times`` entry: the relative L2 error of u_x over the fluid
particles against the series at their own y, and the centre-line velocity
(the mean u of the fluid particles within dx of y = 0.5, against the exact
value at 0.5).  On disordered (shifted) particles that window's mean y is off
0.5 by about 0.58 dx / sqrt(N); in Couette, whose profile is linear, this
biases the centre-line error by about 1e-3, so read it with the L2 error.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .. import particles
from ..isph.mirror import BoxWalls
from .base import require
from .isph_common import (ISPHCase, config_for, initial_state, require_period_fits,
                          require_wall_support, run_solver, solver_metrics)

LAYERS = 4
TIMES = (0.1, 0.2, 1.0)
#: the walls y = 0 and y = 1 (x is periodic)
WALLS = (BoxWalls(lo=(0.0, 0.0), hi=(1.0, 1.0), axes=(1,)),)


def poiseuille(y, t, nu=1.0, force=8.0, terms=200):
    u = force / (2 * nu) * y * (1 - y)
    k = np.arange(terms)[:, None]
    m = 2 * k + 1
    u = u - (4 * force / (nu * np.pi**3 * m**3) * np.sin(m * np.pi * y[None, :])
             * np.exp(-(m**2) * np.pi**2 * nu * t)).sum(0)
    return u


def couette(y, t, nu=1.0, u0=1.0, terms=400):
    k = np.arange(1, terms + 1)[:, None]
    return u0 * y + (2 * u0 * (-1.0) ** k / (k * np.pi) * np.sin(k * np.pi * y[None, :])
                     * np.exp(-(k**2) * np.pi**2 * nu * t)).sum(0)


def channel_layout(n):
    """Fluid lattice on [0, 1) x (0, 1) plus LAYERS wall rows below and above."""
    pos, _ = particles.lattice(n, 2, pad=LAYERS)
    pos = pos[(pos[:, 0] > 0) & (pos[:, 0] < 1)]
    wall = (pos[:, 1] < 0) | (pos[:, 1] > 1)
    return pos, wall


@dataclass(frozen=True)
class _ChannelCase(ISPHCase):
    def __post_init__(self):
        super().__post_init__()
        require_wall_support(self, LAYERS)
        require_period_fits(self)
        require(self.t_end >= max(TIMES), "t_end", self.t_end,
                f"must reach the last sampling time {max(TIMES)}")

    def label(self) -> str:
        return f"{self.kind}-{self.model}-n{self.n}"

    def setup(self):
        """(solver config, initial state, domain) of this case."""
        pos, wall = channel_layout(self.n)
        vel = np.zeros_like(pos)
        top = wall & (pos[:, 1] > 1)
        vel[top, 0] = self.top_velocity
        cfg = config_for(self, nu=1.0, u_ref=1.0, gravity=(self.force, 0.0),
                         period=(1.0, 0.0))
        return cfg, initial_state(pos, vel, wall), (np.array([0.0, 0.0]), np.array([1.0, 1.0]))

    def run(self) -> dict:
        cfg, state, domain = self.setup()
        out = {}

        def sample(solver, t):
            st = solver.state
            f = solver.fluid
            y = st.pos[f, 1]
            u = st.velocity[f, 0]
            ex = self.exact(y, st.t)
            tag = f"t{t:g}".replace(".", "p")
            out[f"err_rel_l2_{tag}"] = float(np.linalg.norm(u - ex) / np.linalg.norm(ex))
            mid = np.abs(y - 0.5) < 1.0 / self.n
            out[f"u_centre_{tag}"] = float(u[mid].mean())
            out[f"u_centre_exact_{tag}"] = float(self.exact(np.array([0.5]), st.t)[0])
            order = np.argsort(y)
            out[f"profile_y_{tag}"] = y[order][:: max(1, len(y) // 200)].tolist()
            out[f"profile_u_{tag}"] = u[order][:: max(1, len(y) // 200)].tolist()

        solver, wall_s = run_solver(self, cfg, state, domain=domain, stops=TIMES,
                                    on_stop=sample, series_every=10, wall_geometry=WALLS)
        steady = "t1"
        out["err_rel_l2_steady"] = out[f"err_rel_l2_{steady}"]
        out["u_centre_error_steady"] = abs(out[f"u_centre_{steady}"]
                                           / out[f"u_centre_exact_{steady}"] - 1.0)
        return {**solver_metrics(solver, wall_s), **out}


@dataclass(frozen=True)
class PoiseuilleCase(_ChannelCase):
    kind: ClassVar[str] = "poiseuille"
    force: ClassVar[float] = 8.0
    top_velocity: ClassVar[float] = 0.0

    def exact(self, y, t):
        return poiseuille(y, t, 1.0, self.force)


@dataclass(frozen=True)
class CouetteCase(_ChannelCase):
    kind: ClassVar[str] = "couette"
    force: ClassVar[float] = 0.0
    top_velocity: ClassVar[float] = 1.0

    def exact(self, y, t):
        return couette(y, t, 1.0, self.top_velocity)
