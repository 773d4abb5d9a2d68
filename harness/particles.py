"""Particle layouts: lattices, padding layers and quasi-random perturbation."""
from __future__ import annotations

import numpy as np


def lattice(n, dim=2, pad=0, lo=0.0, hi=1.0):
    """Cell-centred lattice of n^dim particles on [lo, hi]^dim plus ``pad`` layers.

    Returns (pos, inside): positions (M, dim) and a boolean mask of the n^dim
    particles whose sites lie in the box (the padding layers are outside).
    Spacing dx = (hi - lo)/n; site centres at lo + (i + 1/2) dx.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    dx = (hi - lo) / n
    idx = np.arange(-pad, n + pad)
    axes = [lo + (idx + 0.5) * dx] * dim
    grids = np.meshgrid(*axes, indexing="ij")
    pos = np.stack([g.ravel() for g in grids], axis=1)
    inside_1d = (idx >= 0) & (idx < n)
    masks = np.meshgrid(*[inside_1d] * dim, indexing="ij")
    inside = np.logical_and.reduce([m.ravel() for m in masks])
    return pos, inside


GENERATORS = ("halton", "random")


def perturb(pos, dx, amplitude, seed, generator="halton"):
    """r~ = r + amplitude (Rn - 1/2) dx, Rn in [0, 1)^d per particle.

    The paper (Section 4) perturbs by (Rn - 0.5) dr with Rn from a
    quasi-random generator; amplitude = 1 is its setting.

    * ``halton``: a scrambled Halton sequence (scipy.stats.qmc), taken in
      lattice order.  Halton rather than Sobol because it is balanced for any
      number of points, while Sobol wants 2^m.  Being low-discrepancy, it
      gives a *structured* disorder whose character depends on the lattice
      width (the patch report shows its effect on the errors).
    * ``random``: independent uniform numbers (numpy's PCG64), for comparison.
    """
    if generator not in GENERATORS:
        raise ValueError(f"generator must be one of {GENERATORS}, got {generator!r}")
    if amplitude == 0:
        return pos.copy()
    if generator == "halton":
        # imported here: scipy.stats takes 2 s to import, and every solver process
        # (each pool worker) imports this module
        from scipy.stats import qmc

        rn = qmc.Halton(d=pos.shape[1], scramble=True, seed=seed).random(pos.shape[0])
    else:
        rn = np.random.default_rng(seed).random(pos.shape)
    return pos + amplitude * (rn - 0.5) * dx
