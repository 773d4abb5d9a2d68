"""Neighbour search: a cell-linked list producing neighbour pairs in CSR form.

Particles are binned into cubic cells of edge ``radius`` (a counting sort,
O(N)); each particle then scans its own and the adjacent cells (3^d of them).
Rows of the CSR structure list, for each particle i, every *other* particle j
with |r_i - r_j| < radius (strict), duplicates at distance 0 included.  The
self pair is never listed: every operator in :mod:`harness.operators` is a sum
of differences, to which j = i contributes nothing.

2D positions are handled as 3D positions with one layer of cells in z, so one
compiled code path serves both dimensions.

Periodic boundaries: ``period`` gives the box length per axis (0 = not
periodic); coordinates on a periodic axis are taken modulo its length, cells
wrap around, and pairs are found at their minimum-image distance.  The
period travels with the :class:`Neighbours`, and every operator uses the
minimum-image separation when it is set, so a periodic flow needs no ghost
particles.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange


#: cells per support radius (see find_neighbours)
REACH = 2
#: the shortest periodic length, in search radii, the periodic scan can take: a cell
#: row wraps into at most two runs and no particle meets another's two images
MIN_PERIOD_RADII = 2.5


@dataclass(frozen=True)
class Neighbours:
    """Neighbour pairs in CSR form: row i is ``indices[indptr[i]:indptr[i+1]]``."""

    indptr: np.ndarray
    indices: np.ndarray
    radius: float
    #: box length per axis, 0 where the axis is not periodic; shape (d,)
    period: np.ndarray | None = None

    @property
    def loop_indptr(self) -> np.ndarray:
        """``indptr`` viewed as unsigned, for the compiled pair loops: numba tests
        every signed index for a negative value to wrap around, unsigned ones it
        does not.  With these views VISC-01's loop at 40k particles took 4.6-4.8
        instead of 5.5-5.8 ms, VISC-04's 6.2-6.5 instead of 6.8-6.9 ms, results the
        same bit for bit (2026-12-25)."""
        return _unsigned(self.indptr)

    @property
    def loop_indices(self) -> np.ndarray:
        """``indices`` viewed as unsigned (see :attr:`loop_indptr`)."""
        return _unsigned(self.indices)

    @property
    def n_pairs(self) -> int:
        """Number of directed pairs (i, j), i != j."""
        return int(self.indptr[-1])

    def touching(self, mask, pos=None, within=None) -> np.ndarray:
        """Bool per particle: its row lists at least one particle of ``mask``; with
        ``pos`` and ``within``, one closer than ``within`` at ``pos`` (minimum image),
        so that the answer does not depend on how far beyond ``within`` the list
        reaches (its skin)."""
        mask = np.asarray(mask, dtype=bool)
        if within is None:
            n = self.indptr.size - 1
            rows = np.repeat(np.arange(n), np.diff(self.indptr))
            return np.bincount(rows, weights=mask[self.indices], minlength=n) > 0
        pos = np.ascontiguousarray(pos, dtype=np.float64)
        per = np.zeros(pos.shape[1]) if self.period is None else \
            np.ascontiguousarray(self.period, dtype=np.float64)
        out = np.zeros(self.indptr.size - 1, dtype=np.bool_)
        _touching_within(pos, mask, self.loop_indptr, self.loop_indices, per, float(within)**2, out)
        return out


def _unsigned(index):
    """The integer array ``index`` viewed as the unsigned type of its width (its
    entries are never negative)."""
    return index.view(np.dtype(f"u{index.dtype.itemsize}"))


@njit(cache=True, inline="always")
def image_distance2(p, i, q, j, per):
    """|p_i - q_j|^2, by the minimum image on the axes with per > 0."""
    s = 0.0
    for a in range(p.shape[1]):
        x = p[i, a] - q[j, a]
        if per[a] > 0.0:
            x -= per[a] * np.rint(x / per[a])
        s += x * x
    return s


@njit(cache=True)
def _touching_within(pos, mask, indptr, indices, per, r2max, out):
    for i in range(indptr.size - 1):
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            if not mask[j]:
                continue
            if image_distance2(pos, j, pos, i, per) < r2max:
                out[i] = True
                break


@njit(cache=True)
def _bounds(pos3):
    # numpy's min(axis=0) over an (N, 3) array is strided and ~10x slower
    lo = pos3[0].copy()
    hi = pos3[0].copy()
    for i in range(pos3.shape[0]):
        for a in range(3):
            lo[a] = min(lo[a], pos3[i, a])
            hi[a] = max(hi[a], pos3[i, a])
    return lo, hi


@njit(cache=True)
def _bin(pos3, lo, cell, nc):
    """Counting sort of the particles into cells; ``cell`` is (3,) per axis."""
    n = pos3.shape[0]
    ncell = nc[0] * nc[1] * nc[2]
    cid = np.empty(n, dtype=np.int64)
    for i in range(n):
        flat = 0
        for a in range(2, -1, -1):
            k = int((pos3[i, a] - lo[a]) / cell[a])
            if k < 0:
                k = 0
            elif k >= nc[a]:
                k = nc[a] - 1
            flat = flat * nc[a] + k
        cid[i] = flat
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
def _cell_coords(c, nx, ny):
    return c % nx, (c // nx) % ny, c // (nx * ny)


@njit(parallel=True, cache=True)
def _candidates(rows, cid, start, nc, reach, cand):
    """Upper bound per row: the particles in the cells within ``reach``."""
    nx, ny, nz = nc[0], nc[1], nc[2]
    for t in prange(rows.size):
        cx, cy, cz = _cell_coords(cid[rows[t]], nx, ny)
        x0 = max(cx - reach, 0)
        x1 = min(cx + reach, nx - 1)
        total = 0
        for z in range(max(cz - reach, 0), min(cz + reach, nz - 1) + 1):
            for y in range(max(cy - reach, 0), min(cy + reach, ny - 1) + 1):
                base = (z * ny + y) * nx
                total += start[base + x1 + 1] - start[base + x0]
        cand[t] = total


@njit(parallel=True, cache=True, fastmath=True, error_model="numpy")
def _scan(spos, rank, rows, cid, start, order, nc, reach, r2max, offset, buf, counts):
    """Write each row's neighbours at ``buf[offset[t]:]``; count them.

    ``spos`` holds the positions sorted by cell, so the three cells x-1..x+1
    of a cell row are one contiguous run ``start[c-1]:start[c+2]``.  The write
    is unconditional and the count branch-free (a hit rate of ~1/3 makes a
    branch mispredict often); the row's region is as long as its candidates.
    """
    nx, ny, nz = nc[0], nc[1], nc[2]
    for t in prange(rows.size):
        si = rank[rows[t]]
        px, py, pz = spos[si, 0], spos[si, 1], spos[si, 2]
        cx, cy, cz = _cell_coords(cid[rows[t]], nx, ny)
        x0 = max(cx - reach, 0)
        x1 = min(cx + reach, nx - 1)
        k = offset[t]
        for z in range(max(cz - reach, 0), min(cz + reach, nz - 1) + 1):
            for y in range(max(cy - reach, 0), min(cy + reach, ny - 1) + 1):
                base = (z * ny + y) * nx
                for s in range(start[base + x0], start[base + x1 + 1]):
                    d0 = px - spos[s, 0]
                    d1 = py - spos[s, 1]
                    d2 = pz - spos[s, 2]
                    buf[k] = order[s]
                    k += (d0 * d0 + d1 * d1 + d2 * d2 < r2max) & (s != si)
        counts[t] = k - offset[t]


@njit(cache=True)
def _wrap_cell(c, o, n, periodic, length):
    """Cell c + o on an axis of n cells: (wrapped index, the image shift of the
    particles in it), or (-1, 0) past an open end.  The shift is the whole number
    of periods the wrap crossed, so p_i - (p_j + shift) is the minimum image for
    every pair within reach of each other."""
    k = c + o
    if periodic:
        w = k % n
        return w, ((k - w) // n) * length
    return (k, 0.0) if 0 <= k < n else (-1, 0.0)


# no fastmath here: reassociating (p_i - p_j) - shift differs between i -> j and
# j -> i, and a pair at exactly the radius (lattices) was then listed one way only
@njit(cache=True, error_model="numpy")
def _scan_run(spos, order, si, px, py, pz, s0, s1, sx, sy, sz, r2max, buf, k):
    """Candidates spos[s0:s1] (one image shift): write each, keep the close ones."""
    for s in range(s0, s1):
        d0 = (px - spos[s, 0]) - sx
        d1 = (py - spos[s, 1]) - sy
        d2 = (pz - spos[s, 2]) - sz
        buf[k] = order[s]
        k += (d0 * d0 + d1 * d1 + d2 * d2 < r2max) & (s != si)
    return k


@njit(parallel=True, cache=True, error_model="numpy")
def _scan_periodic(spos, rank, rows, cid, start, order, nc, reach, per, r2max, offset,
                   buf, counts, count_only):
    """As _scan, with wrap-around.  Each cell row's x-range splits where it wraps
    into at most two contiguous runs of the cell-sorted positions, each with its
    image shift (_wrap_cell): the minimum image comes from the cell, not from a
    rounding per pair, and cells are visited in ascending offset order, so rows
    list their neighbours in the order a cell-by-cell scan gives."""
    nx, ny, nz = nc[0], nc[1], nc[2]
    for t in prange(rows.size):
        i = rows[t]
        si = rank[i]
        px, py, pz = spos[si, 0], spos[si, 1], spos[si, 2]
        cx, cy, cz = _cell_coords(cid[i], nx, ny)
        k = 0 if count_only else offset[t]
        rz = reach if nz > 1 else 0
        for oz in range(-rz, rz + 1):
            z, sz = _wrap_cell(cz, oz, nz, per[2] > 0, per[2])
            if z < 0:
                continue
            for oy in range(-reach, reach + 1):
                y, sy = _wrap_cell(cy, oy, ny, per[1] > 0, per[1])
                if y < 0:
                    continue
                base = (z * ny + y) * nx
                # an open x axis is one run, clipped to the box
                xk, xend = cx - reach, cx + reach
                if per[0] == 0:
                    xk, xend = max(xk, 0), min(xend, nx - 1)
                while xk <= xend:
                    x0, sx = _wrap_cell(xk, 0, nx, per[0] > 0, per[0])
                    x1 = min(x0 + (xend - xk), nx - 1)
                    s0, s1 = start[base + x0], start[base + x1 + 1]
                    if count_only:
                        k += s1 - s0
                    else:
                        k = _scan_run(spos, order, si, px, py, pz, s0, s1, sx, sy, sz,
                                      r2max, buf, k)
                    xk += x1 - x0 + 1
        counts[t] = k if count_only else k - offset[t]


@njit(parallel=True, cache=True)
def _compact(rows, offset, buf, indptr, indices):
    """Each row's neighbours from ``buf[offset[t]:]`` into ``indices``; ``offset``
    and ``indptr`` unsigned (see :attr:`Neighbours.loop_indptr`: 0.15 against 2.4 ms
    at 45k particles)."""
    for t in prange(rows.size):
        i = rows[t]
        src = offset[t]
        dst = indptr[i]
        for q in range(indptr[i + 1] - dst):
            indices[dst + q] = buf[src + q]


def _cell_sorted(pos3, order):
    """The positions in cell order and each particle's place in it."""
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    return pos3[order], rank


def find_neighbours(pos, radius, targets=None, period=None) -> Neighbours:
    """All pairs closer than ``radius``, as CSR rows for the particles in ``targets``.

    ``pos`` is (N, d) with d in {2, 3}; ``targets`` is an optional boolean mask
    or index array; rows of particles outside it are left empty, but every
    particle can appear as a neighbour.  ``period`` (length d, 0 = open axis)
    makes axes periodic with the origin at 0: coordinates are taken modulo
    the length, and each periodic length must be at least 2.5 radius.
    """
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] not in (2, 3):
        raise ValueError(f"pos must have shape (N, 2) or (N, 3), got {pos.shape}")
    if not np.isfinite(pos).all():
        raise ValueError("pos contains NaN or infinite coordinates")
    radius = float(radius)
    if not radius > 0:
        raise ValueError(f"radius must be positive, got {radius}")
    n, dim = pos.shape
    per = _period(period, dim, radius)
    pos3 = np.zeros((n, 3))
    pos3[:, :dim] = pos
    rows = _rows(targets, n)
    indptr = np.zeros(n + 1, dtype=np.int64)
    if n == 0:
        return Neighbours(indptr, np.zeros(0, dtype=np.int32), radius, per[:dim])
    if per.any():
        return _find_periodic(pos3, rows, radius, per, dim, indptr)
    # cells of radius/REACH scanned REACH cells each way: REACH = 2 checks
    # (5/3)^d / 2^d... fewer candidates (42 instead of 61 per particle at
    # h = 1.3 dx in 2D).  A hair of extra size keeps every pair within REACH
    # cells despite rounding in the binning division.
    cell = radius / REACH * (1.0 + 1e-9)
    lo, hi = _bounds(pos3)
    nc = (np.floor((hi - lo) / cell).astype(np.int64) + 1)
    cid, start, order = _bin(pos3, lo, np.full(3, cell), nc)
    spos, rank = _cell_sorted(pos3, order)
    cand = np.empty(rows.size, dtype=np.int64)
    _candidates(rows, cid, start, nc, REACH, cand)
    offset = np.zeros(rows.size, dtype=np.int64)
    np.cumsum(cand[:-1], out=offset[1:])
    buf = np.empty(int(cand.sum()), dtype=np.int32)
    counts = np.empty(rows.size, dtype=np.int64)
    # the cell starts unsigned: their candidates' indices skip numba's negative-index
    # wrap (the scan at 45k particles: 3.6 against 5.4 ms)
    _scan(spos, rank, rows, cid, _unsigned(start), order, nc, REACH, radius * radius,
          offset, buf, counts)
    indptr[rows + 1] = counts
    np.cumsum(indptr, out=indptr)
    indices = np.empty(indptr[-1], dtype=np.int32)
    _compact(rows, _unsigned(offset), buf, _unsigned(indptr), indices)
    return Neighbours(indptr, indices, radius, None)


def _period(period, dim, radius):
    per = np.zeros(3)
    if period is None:
        return per
    p = np.asarray(period, dtype=float).ravel()
    if p.size != dim or np.any(p < 0) or not np.isfinite(p).all():
        raise ValueError(f"period must be {dim} non-negative lengths (0 = open), got {period!r}")
    if np.any((p > 0) & (p < MIN_PERIOD_RADII * radius)):
        raise ValueError(f"periodic length {p[p > 0].min()} is shorter than "
                         f"{MIN_PERIOD_RADII} x the radius {radius}")
    per[:dim] = p
    return per


def _find_periodic(pos3, rows, radius, per, dim, indptr):
    n = pos3.shape[0]
    for a in range(3):
        if per[a] > 0:
            pos3[:, a] = np.mod(pos3[:, a], per[a])
    lo, hi = _bounds(pos3)
    cellv = np.full(3, radius / REACH * (1.0 + 1e-9))
    nc = np.floor((hi - lo) / cellv).astype(np.int64) + 1
    for a in range(3):
        if per[a] > 0:
            # whole cells tile the box: at least 2 REACH + 1 so none is visited twice
            lo[a] = 0.0
            nc[a] = max(int(np.floor(per[a] / (radius / REACH))), 2 * REACH + 1)
            cellv[a] = per[a] / nc[a]
    cid, start, order = _bin(pos3, lo, cellv, nc)
    spos, rank = _cell_sorted(pos3, order)
    cand = np.empty(rows.size, dtype=np.int64)
    dummy = np.empty(0, dtype=np.int32)
    _scan_periodic(spos, rank, rows, cid, start, order, nc, REACH, per, radius * radius,
                   cand, dummy, cand, True)
    offset = np.zeros(rows.size, dtype=np.int64)
    np.cumsum(cand[:-1], out=offset[1:])
    buf = np.empty(int(cand.sum()), dtype=np.int32)
    counts = np.empty(rows.size, dtype=np.int64)
    _scan_periodic(spos, rank, rows, cid, start, order, nc, REACH, per, radius * radius,
                   offset, buf, counts, False)
    indptr[rows + 1] = counts
    np.cumsum(indptr, out=indptr)
    indices = np.empty(indptr[-1], dtype=np.int32)
    _compact(rows, _unsigned(offset), buf, _unsigned(indptr), indices)
    return Neighbours(indptr, indices, radius, per[:dim].copy())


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


def brute_force_pairs(pos, radius, period=None):
    """O(N^2) reference for tests: the set of (i, j), i != j, with r_ij < radius."""
    pos = np.asarray(pos, dtype=np.float64)
    d = pos[:, None, :] - pos[None, :, :]
    if period is not None:
        p = np.asarray(period, dtype=float)
        safe = np.where(p > 0, p, 1.0)
        d = np.where(p > 0, d - safe * np.floor(d / safe + 0.5), d)
    d2 = (d**2).sum(-1)
    i, j = np.nonzero(d2 < radius * radius)
    keep = i != j
    return set(zip(i[keep].tolist(), j[keep].tolist()))
