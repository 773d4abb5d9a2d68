"""The patch test of Section 4: the Laplacian of f = sum_a x_a^4 on the unit box.

Exact Laplacian 12 sum_a x_a^2 (Section 4.1; in 2D 12(x^2 + y^2)).  Particles
sit at the cell centres of an n^d lattice (n = 20 gives the paper's 400
particles), optionally perturbed by r + amplitude (Rn - 1/2) dx (Rn from a scrambled
Halton sequence by default, or independent uniform random numbers).

Boundaries:
* ``padded`` (default): the lattice extends ceil(support/dx + amplitude/2) + 1
  layers beyond the box, so every particle inside the box has full kernel
  support; errors are measured on the n^d particles inside the box.  This is
  the setting in which the paper's small uniform-lattice errors (1e-5 .. 1e-9)
  are possible at all: with a truncated support the error near the boundary
  is O(1) (see ``truncated``), so the paper must have measured away from it.
* ``truncated``: only the n^d particles, all measured: shows the kernel
  deficiency at the boundary.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numba
import numpy as np

from .. import operators, particles
from ..analysis import error_norms
from ..kernels import KERNELS, support_radius
from ..neighbours import find_neighbours
from ..timing import median_time
from .base import require

LAYOUTS = ("uniform", "disordered")
BOUNDARIES = ("padded", "truncated")


@dataclass(frozen=True)
class PatchCase:
    """One patch-test evaluation: a model on one layout at one resolution."""

    kind: ClassVar[str] = "patch"

    model: str
    n: int
    layout: str = "uniform"
    amplitude: float = 1.0
    generator: str = "halton"
    h_factor: float = 1.3
    kernel: str = "cubic"
    boundary: str = "padded"
    dim: int = 2
    seed: int = 1
    eta_factor: float = operators.ETA_FACTOR
    repeats: int = 5

    def __post_init__(self):
        require(self.model in operators.ALL_MODELS, "model", self.model,
                f"unknown model; known: {', '.join(operators.ALL_MODELS)}")
        require(self.n >= 2, "n", self.n, "particles per side must be >= 2")
        require(self.layout in LAYOUTS, "layout", self.layout, f"one of {LAYOUTS}")
        require(self.amplitude >= 0, "amplitude", self.amplitude, "must be >= 0")
        require(self.generator in particles.GENERATORS, "generator", self.generator,
                f"one of {particles.GENERATORS}")
        require(self.h_factor > 0, "h_factor", self.h_factor, "must be > 0")
        require(self.kernel in KERNELS, "kernel", self.kernel, f"one of {tuple(KERNELS)}")
        require(self.boundary in BOUNDARIES, "boundary", self.boundary, f"one of {BOUNDARIES}")
        require(self.dim in (2, 3), "dim", self.dim, "must be 2 or 3")
        require(self.eta_factor >= 0, "eta_factor", self.eta_factor, "must be >= 0")
        require(self.repeats >= 1, "repeats", self.repeats, "must be >= 1")
        if self.layout == "uniform":
            # amplitude and generator mean nothing on a lattice: one case, one id
            object.__setattr__(self, "amplitude", 0.0)
            object.__setattr__(self, "generator", "halton")

    def label(self) -> str:
        extra = "" if self.layout == "uniform" else f"-a{self.amplitude:g}"
        if self.generator != "halton":
            extra += f"-{self.generator}"
        return f"{self.model}-{self.layout}{extra}-n{self.n}"

    def run(self) -> dict:
        return run(self)


def _layout(case: PatchCase):
    dx = 1.0 / case.n
    h = case.h_factor * dx
    if case.boundary == "padded":
        pad = math.ceil(support_radius(case.kernel, h) / dx + 0.5 * case.amplitude) + 1
    else:
        pad = 0
    sites, inside = particles.lattice(case.n, case.dim, pad)
    amp = case.amplitude if case.layout == "disordered" else 0.0
    pos = particles.perturb(sites, dx, amp, case.seed, case.generator)
    return sites, pos, inside, dx, h


def run(case: PatchCase) -> dict:
    """Evaluate the model, time it, and return metrics and the x = 0.5 profile."""
    sites, pos, inside, dx, h = _layout(case)
    f = (pos**4).sum(axis=1)
    exact = 12.0 * (pos**2).sum(axis=1)
    volume = dx**case.dim
    radius = support_radius(case.kernel, h)
    eta = case.eta_factor * h

    nb, t_nb = median_time(lambda: find_neighbours(pos, radius, inside), case.repeats)
    lap, t_op = median_time(
        lambda: operators.laplacian(case.model, pos, f, volume, h, kernel=case.kernel,
                                    eta=eta, neighbours=nb, targets=inside),
        case.repeats)
    num, ex = lap[inside], exact[inside]
    if not np.isfinite(num).all():
        raise FloatingPointError("the operator returned NaN or infinite values")

    # profile along the lattice column nearest x = 0.5 (and z = 0.5 in 3D)
    # -- Figures 2 and 4 of the paper
    col = (case.n // 2 + 0.5) * dx
    on = inside & (np.abs(sites[:, 0] - col) < 0.25 * dx)
    if case.dim == 3:
        on &= np.abs(sites[:, 2] - col) < 0.25 * dx
    order = np.argsort(pos[on, 1])

    pairs = int(nb.n_pairs)
    return {
        **error_norms(num, ex),
        "dx": dx,
        "h": h,
        "eta": eta,
        "n_particles": int(len(pos)),
        "n_evaluated": int(inside.sum()),
        "n_pairs": pairs,
        "time_operator_s": t_op,
        "time_neighbours_s": t_nb,
        "pairs_per_second": pairs / t_op if t_op > 0 else float("nan"),
        "threads": int(numba.get_num_threads()),
        "profile_x": pos[on, 0][order].tolist(),
        "profile_y": pos[on, 1][order].tolist(),
        "profile_numeric": lap[on][order].tolist(),
        "profile_exact": exact[on][order].tolist(),
    }

