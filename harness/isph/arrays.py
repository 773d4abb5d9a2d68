"""Compiled per-particle updates of the step, each one pass over the arrays.

NumPy's ``np.add(..., where=mask)`` and ``einsum`` over (N, d) arrays took 0.3-0.6
ms each at 40k particles, and the step calls them nine times (about 3 ms of a 70 ms
step, 2026-12-22); these loops do the same arithmetic in the same order, so results
are the same bit for bit.
"""
from __future__ import annotations

import math

from numba import njit

from ..neighbours import image_distance2


@njit(cache=True)
def add_where(target, increment, mask):
    """target[i] += increment[i] for every i with mask[i] (rows elsewhere untouched,
    even where ``increment`` holds NaN there)."""
    n, d = target.shape
    for i in range(n):
        if mask[i]:
            for a in range(d):
                target[i, a] += increment[i, a]


@njit(cache=True)
def largest_move(built, pos, per):
    """max_i |pos_i - built_i|, by the minimum image on the axes with per > 0."""
    largest = 0.0
    for i in range(pos.shape[0]):
        s = image_distance2(pos, i, built, i, per)
        if s > largest:
            largest = s
    return math.sqrt(largest)


@njit(cache=True)
def wrap(pos, per):
    """pos[:, a] = np.mod(pos[:, a], per[a]) in place on the axes with per[a] > 0
    (numba's float % follows Python's, which is NumPy's np.mod)."""
    n, d = pos.shape
    for a in range(d):
        length = per[a]
        if length > 0.0:
            for i in range(n):
                pos[i, a] = pos[i, a] % length


@njit(cache=True)
def largest_speed2(velocity, pos, mask):
    """(max |u_i|^2 over mask, or inf if a masked velocity is not finite; whether
    every position is finite)."""
    n, d = velocity.shape
    largest = 0.0
    finite = True
    for i in range(n):
        for a in range(d):
            if not math.isfinite(pos[i, a]):
                finite = False
        if mask[i]:
            s = 0.0
            for a in range(d):
                s += velocity[i, a] * velocity[i, a]
            if not math.isfinite(s):
                largest = math.inf
            elif s > largest:
                largest = s
    return largest, finite


@njit(cache=True)
def add_first_order_carry(out, grad_u, dr, mask):
    """out[i, c] += sum_a grad_u[i, c, a] dr[i, a] for every i with mask[i]: the
    shifting's first-order Taylor carry (:func:`.shifting.carry_velocity`)."""
    n, k, d = grad_u.shape
    for i in range(n):
        if mask[i]:
            for c in range(k):
                s = 0.0
                for a in range(d):
                    s += grad_u[i, c, a] * dr[i, a]
                out[i, c] += s
