"""SPH (Shepard-normalised) interpolation of particle fields at arbitrary points."""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..kernels import eval_c, kernel_constants, kernel_id, support_radius
from ..neighbours import find_neighbours
from ..operators import _sep


@njit(parallel=True, cache=True)
def _shepard(pos, vals, use, vol, kc, n_part, indptr, indices, per, out):
    d = pos.shape[1]
    k = vals.shape[1]
    for t in prange(out.shape[0]):
        i = n_part + t
        sw = 0.0
        for c in range(k):
            out[t, c] = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j >= n_part or not use[j]:
                continue
            r2 = 0.0
            for a in range(d):
                x = _sep(pos, i, j, a, per)
                r2 += x * x
            w = vol[j] * eval_c(kc, np.sqrt(r2))[0]
            sw += w
            for c in range(k):
                out[t, c] += w * vals[j, c]
        for c in range(k):
            out[t, c] = out[t, c] / sw if sw > 0.0 else np.nan


def with_points(pos, points, volume, h, kernel="cubic", period=None):
    """The particles with ``points`` appended, and the neighbours of the points.

    Returns (allpos, vol, nb, per): positions (particles first), volumes (0 for
    the points), neighbour rows for the points only (rows n...), and the period
    per axis (0 = open) for :func:`harness.operators._sep`.
    """
    n = len(pos)
    allpos = np.concatenate([pos, points])
    targets = np.zeros(len(allpos), dtype=bool)
    targets[n:] = True
    nb = find_neighbours(allpos, support_radius(kernel, h), targets, period=period)
    per = np.zeros(pos.shape[1]) if nb.period is None else np.ascontiguousarray(nb.period)
    vol = np.concatenate([np.broadcast_to(volume, (n,)), np.zeros(len(points))])
    return allpos, vol, nb, per


def shepard(pos, values, use, points, volume, h, kernel="cubic", period=None):
    """sum_j V_j f_j W(x - r_j) / sum_j V_j W(x - r_j) over particles with ``use``.

    NaN where no such particle is within the support.
    """
    n = len(pos)
    vals = np.asarray(values, dtype=float)
    scalar = vals.ndim == 1
    vals = np.ascontiguousarray(vals.reshape(n, -1))
    allpos, vol, nb, per = with_points(pos, points, volume, h, kernel, period)
    out = np.empty((len(points), vals.shape[1]))
    kc = kernel_constants(kernel_id(kernel), h, pos.shape[1])
    _shepard(allpos, vals, np.asarray(use, dtype=bool), vol, kc, n, nb.loop_indptr, nb.loop_indices,
             per, out)
    return out[:, 0] if scalar else out
