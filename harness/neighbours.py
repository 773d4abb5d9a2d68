"""Neighbour search: a cell-linked list producing neighbour pairs in CSR form.

Particles are binned into cubic cells of edge ``radius`` (a counting sort,
O(N)); each particle then scans its own and the adjacent cells (3^d of them).
Rows of the CSR structure list, for each particle i, every *other* particle j
with |r_i - r_j| < radius (strict), duplicates at distance 0 included.  The
self pair is never listed: every operator in :mod:`harness.operators` is a sum
of differences, to which j = i contributes nothing.

2D positions are handled as 3D positions with one layer of cells in z, so one
compiled code path serves both dimensions.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange


@dataclass(frozen=True)
class Neighbours:
    """Neighbour pairs in CSR form: row i is ``indices[indptr[i]:indptr[i+1]]``."""

    indptr: np.ndarray
    indices: np.ndarray
    radius: float

    @property
    def n_pairs(self) -> int:
        """Number of directed pairs (i, j), i != j."""
        return int(self.indptr[-1])


@njit(cache=True)
def _bin(pos3, lo, cell, nc):
    n = pos3.shape[0]
    ncell = nc[0] * nc[1] * nc[2]
    cid = np.empty(n, dtype=np.int64)
    for i in range(n):
        c = np.empty(3, dtype=np.int64)
        for a in range(3):
            k = int((pos3[i, a] - lo[a]) / cell)
            if k < 0:
                k = 0
            elif k >= nc[a]:
                k = nc[a] - 1
            c[a] = k
        cid[i] = (c[2] * nc[1] + c[1]) * nc[0] + c[0]
    start = np.zeros(ncell + 1, dtype=np.int64)
    for i in range(n):
        start[cid[i] + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        order[fill[cid[i]]] = i
        fill[cid[i]] += 1
    return cid, start, order


@njit(cache=True)
def _scan(pos3, rows, cid, start, order, nc, r2max, indptr, indices, count_only):
    """Count (count_only) or write the neighbours of every particle in rows."""
    nx, ny, nz = nc[0], nc[1], nc[2]
    for t in prange(rows.size):
        i = rows[t]
        c = cid[i]
        cx = c % nx
        cy = (c // nx) % ny
        cz = c // (nx * ny)
        k = 0 if count_only else indptr[i]
        for dz in range(-1, 2):
            z = cz + dz
            if z < 0 or z >= nz:
                continue
            for dy in range(-1, 2):
                y = cy + dy
                if y < 0 or y >= ny:
                    continue
                for dx in range(-1, 2):
                    x = cx + dx
                    if x < 0 or x >= nx:
                        continue
                    cc = (z * ny + y) * nx + x
                    for s in range(start[cc], start[cc + 1]):
                        j = order[s]
                        if j == i:
                            continue
                        d0 = pos3[i, 0] - pos3[j, 0]
                        d1 = pos3[i, 1] - pos3[j, 1]
                        d2 = pos3[i, 2] - pos3[j, 2]
                        if d0 * d0 + d1 * d1 + d2 * d2 < r2max:
                            if not count_only:
                                indices[k] = j
                            k += 1
        if count_only:
            indptr[i + 1] = k


def find_neighbours(pos, radius, targets=None) -> Neighbours:
    """All pairs closer than ``radius``, as CSR rows for the particles in ``targets``.

    ``pos`` is (N, d) with d in {2, 3}; ``targets`` is an optional boolean mask
    or index array; rows of particles outside it are left empty, but every
    particle can appear as a neighbour.
    """
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] not in (2, 3):
        raise ValueError(f"pos must have shape (N, 2) or (N, 3), got {pos.shape}")
    if not np.isfinite(pos).all():
        raise ValueError("pos contains NaN or infinite coordinates")
    radius = float(radius)
    if not radius > 0:
        raise ValueError(f"radius must be positive, got {radius}")
    n = pos.shape[0]
    pos3 = np.zeros((n, 3))
    pos3[:, : pos.shape[1]] = pos
    rows = _rows(targets, n)
    indptr = np.zeros(n + 1, dtype=np.int64)
    if n == 0:
        return Neighbours(indptr, np.zeros(0, dtype=np.int64), radius)
    # a cell a hair larger than the radius keeps every pair within one cell
    # of each other despite rounding in the binning division
    cell = radius * (1.0 + 1e-9)
    lo = pos3.min(axis=0)
    nc = (np.floor((pos3.max(axis=0) - lo) / cell).astype(np.int64) + 1)
    cid, start, order = _bin(pos3, lo, cell, nc)
    r2 = radius * radius
    dummy = np.zeros(0, dtype=np.int64)
    _scan(pos3, rows, cid, start, order, nc, r2, indptr, dummy, True)
    # rows not in targets keep zero counts; turn counts into offsets
    np.cumsum(indptr, out=indptr)
    indices = np.empty(indptr[-1], dtype=np.int64)
    _scan(pos3, rows, cid, start, order, nc, r2, indptr, indices, False)
    return Neighbours(indptr, indices, radius)


def _rows(targets, n):
    if targets is None:
        return np.arange(n, dtype=np.int64)
    targets = np.asarray(targets)
    if targets.dtype == bool:
        if targets.shape != (n,):
            raise ValueError(f"targets mask must have shape ({n},), got {targets.shape}")
        return np.flatnonzero(targets).astype(np.int64)
    rows = targets.astype(np.int64).ravel()
    if rows.size and (rows.min() < 0 or rows.max() >= n):
        raise ValueError("targets index out of range")
    return rows


def brute_force_pairs(pos, radius):
    """O(N^2) reference for tests: sorted (i, j) pairs with 0 < |i-j| index, r < radius."""
    pos = np.asarray(pos, dtype=np.float64)
    d2 = ((pos[:, None, :] - pos[None, :, :]) ** 2).sum(-1)
    i, j = np.nonzero(d2 < radius * radius)
    keep = i != j
    return set(zip(i[keep].tolist(), j[keep].tolist()))
