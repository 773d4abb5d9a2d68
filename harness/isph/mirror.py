"""Mirror-point ghost velocities: the no-slip wall as a linear continuation.

Adami, Hu & Adams (2012, Eqs. 22-23) give a wall particle w the ghost velocity
2 u_w - u~_w with u~_w the Shepard mean of the fluid *around w*.  That mean is
taken over a one-sided neighbourhood centred outside the fluid, so it is
neither the fluid velocity at w's mirror image nor a linear continuation: for
u = y above a wall at y = 0 (n = 20) the ghosts at depths 0.5, 1.5 and 2.5 dx
are -0.54, -0.50 and 0 dx instead of -0.5, -1.5 and -2.5 dx.  The viscous
term of the first fluid rows then sees a kinked profile, which is a wall slip.

Here the fluid velocity is instead interpolated at w's mirror point m (w
reflected across the wall) by a linear moving-least-squares fit,

    u(m) = e_0 . M^-1 sum_j V_j W(m - r_j) p_j u_j,
    M = sum_j V_j W(m - r_j) p_j p_j^T,   p_j = (1, r_j - m),

over the fluid particles j within the kernel support of m, and the ghost is
u_g = 2 u_w - u(m) (Marrone et al. 2011, Comput. Methods Appl. Mech. Engrg.
200:1526, interpolate the fluid at the mirror points of their fixed ghost
particles by MLS).

The wall velocity u_w is the wall particle's prescribed velocity.  That is
the wall's velocity at the foot point (m + w) / 2 wherever, as in every case
here, each wall moves (or rests) as a whole.  For a field linear on both
sides of the wall the ghost is then that field at w, to round-off
(tests/test_isph_mirror.py).  It is an odd continuation about the wall value,
so a profile's curvature at the wall flips sign, as with Adami's ghosts.

The geometry comes from the case: a list of :class:`BoxWalls` and
:class:`CircleWall` that each reflect the wall particles they own.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from ..kernels import eval_c
from ..operators import _sep
from .probes import with_points

#: the fit is degenerate (fluid neighbours on a line, or a single one) where the
#: determinant of M scaled to a unit diagonal falls below this; the Shepard mean
#: of the same neighbours is used there.  Collinear neighbours give about 1e-16;
#: the smallest values met in the cases are 0.61 (disordered channel, n = 20) and
#: 0.26 (cavity with cylinder, n = 40), so 1e-3 leaves both sides a wide margin
DEGENERATE = 1e-3


@dataclass(frozen=True)
class BoxWalls:
    """Walls on the faces lo[a], hi[a] of a box along the axes in ``axes``
    (None: every axis of the positions).

    A wall particle outside the box on an axis is reflected across that face;
    outside on two axes (an edge or corner), across both, i.e. through it.
    """

    lo: tuple
    hi: tuple
    axes: tuple | None = None

    def reflect(self, pos):
        m = pos.copy()
        owned = np.zeros(len(pos), dtype=bool)
        axes = range(pos.shape[1]) if self.axes is None else self.axes
        for a in axes:
            below, above = pos[:, a] < self.lo[a], pos[:, a] > self.hi[a]
            m[below, a] = 2.0 * self.lo[a] - pos[below, a]
            m[above, a] = 2.0 * self.hi[a] - pos[above, a]
            owned |= below | above
        return m, owned


@dataclass(frozen=True)
class CircleWall:
    """A solid disc (in 3D with a 2D centre: a cylinder along z): a particle at
    radius r < R is reflected to 2R - r on its ray."""

    centre: tuple
    radius: float

    def reflect(self, pos):
        c = np.asarray(self.centre, dtype=float)
        d = pos[:, :len(c)] - c
        r = np.linalg.norm(d, axis=1)
        owned = r < self.radius
        m = pos.copy()
        scale = np.where(owned, (2.0 * self.radius - r) / np.maximum(r, 1e-300), 1.0)
        m[:, :len(c)] = c + d * scale[:, None]
        return m, owned


def mirror_points(wall_pos, walls):
    """Mirror point of every wall particle; each must be owned by one of ``walls``.

    The first wall in the list that owns a particle reflects it.
    """
    m = np.full_like(wall_pos, np.nan)
    done = np.zeros(len(wall_pos), dtype=bool)
    for wall in walls:
        mw, owned = wall.reflect(wall_pos)
        take = owned & ~done
        m[take] = mw[take]
        done |= take
    if not done.all():
        k = int(np.flatnonzero(~done)[0])
        raise ValueError(f"{int((~done).sum())} wall particle(s) lie behind no wall of the "
                         f"mirror geometry (the first at {wall_pos[k].tolist()})")
    return m


@njit(parallel=True, cache=True)
def _mls_linear(allpos, vals, fluid, vol, kc, n_part, indptr, indices, per, out):
    """Linear MLS value of ``vals`` (fluid particles) at the points allpos[n_part:]."""
    d = allpos.shape[1]
    k = vals.shape[1]
    for t in prange(out.shape[0]):
        i = n_part + t
        mat = np.zeros((d + 1, d + 1))
        rhs = np.zeros((d + 1, k))
        p = np.zeros(d + 1)
        p[0] = 1.0
        for q in range(indptr[i], indptr[i + 1]):
            j = indices[q]
            if j >= n_part or not fluid[j]:
                continue
            r2 = 0.0
            for a in range(d):
                x = _sep(allpos, i, j, a, per)
                p[a + 1] = x
                r2 += x * x
            w = vol[j] * eval_c(kc, np.sqrt(r2))[0]
            for a in range(d + 1):
                for b in range(d + 1):
                    mat[a, b] += w * p[a] * p[b]
                for c in range(k):
                    rhs[a, c] += w * p[a] * vals[j, c]
        sw = mat[0, 0]
        if sw <= 0.0:
            for c in range(k):
                out[t, c] = np.nan
            continue
        # scale-free test: det of N = D M D with D = diag(M)^(-1/2), which lies in
        # [0, 1]; the fit solves N (D^-1 x) = D rhs with N's Cholesky factor
        scale = np.empty(d + 1)
        scale[0] = 1.0 / np.sqrt(sw)
        for a in range(1, d + 1):
            scale[a] = 1.0 / np.sqrt(mat[a, a]) if mat[a, a] > 0.0 else 0.0
        for a in range(d + 1):
            for b in range(d + 1):
                mat[a, b] *= scale[a] * scale[b]
            for c in range(k):
                rhs[a, c] *= scale[a]
        low = np.zeros((d + 1, d + 1))
        if _cholesky(mat, low) < DEGENERATE:
            for c in range(k):
                out[t, c] = rhs[0, c] / (scale[0] * sw)   # the Shepard mean
            continue
        _cholesky_solve(low, rhs)
        for c in range(k):
            out[t, c] = scale[0] * rhs[0, c]


@njit(cache=True)
def _cholesky(a, low):
    """Lower Cholesky factor of the symmetric matrix ``a`` into ``low``; returns
    det(a), or 0 where a is not positive definite (no factor then).  Written out,
    not np.linalg: the matrices are 3 x 3 or 4 x 4, and numba's LAPACK bindings
    cost 25 s of compile and an allocation per call."""
    n = a.shape[0]
    det = 1.0
    for j in range(n):
        s = a[j, j]
        for m in range(j):
            s -= low[j, m] * low[j, m]
        if not s > 0.0:
            return 0.0
        low[j, j] = np.sqrt(s)
        det *= s
        for i in range(j + 1, n):
            s = a[i, j]
            for m in range(j):
                s -= low[i, m] * low[j, m]
            low[i, j] = s / low[j, j]
    return det


@njit(cache=True)
def _cholesky_solve(low, b):
    """Solve (low low^T) x = b in place, column by column of b."""
    n = low.shape[0]
    for c in range(b.shape[1]):
        for i in range(n):
            s = b[i, c]
            for m in range(i):
                s -= low[i, m] * b[m, c]
            b[i, c] = s / low[i, i]
        for i in range(n - 1, -1, -1):
            s = b[i, c]
            for m in range(i + 1, n):
                s -= low[m, i] * b[m, c]
            b[i, c] = s / low[i, i]


def mls_at(pos, values, fluid, points, volume, h, kc, kernel="cubic", period=None):
    """Linear MLS interpolation of the fluid's ``values`` at ``points`` (NaN where no
    fluid particle is within the kernel support)."""
    n = len(pos)
    vals = np.ascontiguousarray(np.asarray(values, dtype=float).reshape(n, -1))
    allpos, vol, nb, per = with_points(pos, points, volume, h, kernel, period)
    out = np.empty((len(points), vals.shape[1]))
    _mls_linear(allpos, vals, np.asarray(fluid, dtype=bool), vol, kc, n, nb.loop_indptr,
                nb.loop_indices, per, out)
    return out


def ghost_velocity(pos, vel, is_wall, mirror, volume, h, kc, kernel="cubic", period=None):
    """Fluid velocity for fluid particles; 2 u_w - u(m) for wall particles, u(m) the
    linear MLS fluid velocity at the particle's mirror point ``mirror`` (rows of the
    wall particles, in order).  A mirror point with no fluid within reach gets u_w."""
    out = vel.copy()
    wall = np.flatnonzero(is_wall)
    u_m = mls_at(pos, vel, ~is_wall, mirror, volume, h, kc, kernel, period)
    u_w = vel[wall]
    ghost = 2.0 * u_w - u_m
    lost = ~np.isfinite(u_m).all(axis=1)
    ghost[lost] = u_w[lost]
    out[wall] = ghost
    return out
