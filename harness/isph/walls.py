"""Wall boundary conditions (Adami, Hu & Adams 2012, J. Comput. Phys. 231:7057).

Walls are several layers of fixed particles covering the kernel support.

* No-slip for the viscous term: a wall particle carries the ghost velocity
  u_g = 2 u_w - u~_w, where u~_w = sum_f u_f W_wf / sum_f W_wf is the Shepard
  average of the surrounding fluid (Adami 2012, Eqs. 22-23).
* Wall pressure: p_w = [sum_f p_f W_wf + (g - a_w) . sum_f rho r_wf W_wf] /
  sum_f W_wf (Adami 2012, Eq. 27; fixed walls, a_w = 0), r_wf = r_w - r_f.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..kernels import eval_c
from ..operators import _sep


@njit(parallel=True, cache=True)
def ghost_velocity(pos, vel, is_wall, kc, indptr, indices, per, out):
    """out = fluid velocity for fluid particles, 2 u_w - u~_w for wall particles."""
    n, d = vel.shape
    for i in prange(n):
        if not is_wall[i]:
            for a in range(d):
                out[i, a] = vel[i, a]
            continue
        sw = 0.0
        su = np.zeros(d)
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if is_wall[j]:
                continue
            r2 = 0.0
            for a in range(d):
                x = _sep(pos, i, j, a, per)
                r2 += x * x
            w = eval_c(kc, np.sqrt(r2))[0]
            sw += w
            for a in range(d):
                su[a] += w * vel[j, a]
        for a in range(d):
            avg = su[a] / sw if sw > 0.0 else vel[i, a]
            out[i, a] = 2.0 * vel[i, a] - avg


@njit(cache=True, inline="always")
def wall_fluid_pair(pos, i, j, gvec, per):
    """|r_w - r_f|^2 and g . (r_w - r_f) for wall i and fluid j: the distance and
    the gravity head of Eq. 27 (also the PPE's solved-wall rows, ppe.wall_rows)."""
    r2 = 0.0
    gr = 0.0
    for a in range(pos.shape[1]):
        x = _sep(pos, i, j, a, per)  # r_j - r_i = -r_wf
        r2 += x * x
        gr -= gvec[a] * x
    return r2, gr


@njit(parallel=True, cache=True)
def wall_pressure(pos, pressure, is_wall, rho, gvec, kc, indptr, indices, per):
    """Set the pressure of every wall particle from its fluid neighbours (in place)."""
    n = pos.shape[0]
    for i in prange(n):
        if not is_wall[i]:
            continue
        sw = 0.0
        sp = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if is_wall[j]:
                continue
            r2, gr = wall_fluid_pair(pos, i, j, gvec, per)
            w = eval_c(kc, np.sqrt(r2))[0]
            sw += w
            sp += w * (pressure[j] + rho * gr)
        pressure[i] = sp / sw if sw > 0.0 else 0.0
