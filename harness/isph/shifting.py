"""Fickian particle shifting (Lind, Xu, Stansby & Rogers 2012, J. Comput. Phys. 231:1499).

delta r_i = -D grad C_i,  D = A h |u_i| dt,  C_i = sum_j V_j W_ij, so
grad C_i = sum_j V_j grad_i W_ij (Eq. 2 of the paper applied to f = 1).
Particles move down the concentration gradient, toward uniform spacing; on a
uniform lattice grad C = 0 and nothing moves.  The shift is clipped to
``max_shift`` and the velocity is carried along by a Taylor correction with
the corrected gradient: first order, u_i += (delta r_i . grad) u_i (Lind et
al.), or second order, adding (1/2) delta r_i . H_i . delta r_i with the
Hessian H_i the corrected gradient of the corrected gradient.

Why the second-order term matters: the first-order carry drops
(1/2) dr . H . dr, which for shifts of random direction averages to
(|dr|^2 / 4) lap u in 2D, so every shift takes that much out of the carried
velocity: anti-diffusion with a viscosity |dr|^2 / (4 dt) per step.  In
Taylor-Green at 100^2 at the viscous-limit step (lattice start, 57 % of the
shifts at the clip) the mean of |dr|^2 / (4 dt) is 0.64 % of nu.  Measured
(suite taylor_green_carry): the decay-rate error changes sign rather than
size (VISC-03 -0.41 % -> +0.47 %, VISC-01 -0.41 % -> +0.41 %), while the L1
velocity error at t = 2 halves (1.19 % -> 0.57 %, 1.35 % -> 0.75 %).  At
dt = 0.0005 (shifts below the clip, |dr|^2 / dt small) the order makes no
difference.  Next to walls the second-order term is left out
(:func:`near_walls`).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .. import operators
from ..kernels import support_radius
from .arrays import add_first_order_carry


def shift_vectors(pos, velocity, fluid, volume, h, dt, a_coeff, max_shift, *, kernel,
                  neighbours, grad_c=None):
    """(delta r, at_clip): the shifts of the fluid particles (zero for walls), clipped
    to max_shift, and how many of them are at the clip.  ``grad_c``: the
    concentration gradient at ``pos`` if already known (the solver's, from
    :func:`harness.operators.gradient_and_concentration_gradient`)."""
    if grad_c is None:
        grad_c = operators.gradient(pos, np.ones(len(pos)), volume, h, corrected=False,
                                    kernel=kernel, neighbours=neighbours, targets=fluid)
    dr = np.empty_like(pos)
    at_clip = _fickian_shift(grad_c, np.ascontiguousarray(velocity, dtype=float),
                             np.ascontiguousarray(fluid, dtype=np.bool_),
                             float(a_coeff * h * dt), float(max_shift), dr)
    return dr, int(at_clip)


@njit(parallel=True, cache=True)
def _fickian_shift(grad_c, velocity, fluid, coeff, max_shift, dr):
    """dr_i = -coeff |u_i| grad C_i (coeff = A h dt) on the fluid, scaled back to
    max_shift where longer, 0 elsewhere; returns the count at the clip (length at
    least max_shift (1 - 1e-9), so that a Fickian shift a rounding below the clip
    counts too).  Per particle in one pass: the same operations, in the same order,
    as the numpy expressions before 2026-12-22 (2.4 -> ~0.2 ms at 40k)."""
    n, d = dr.shape
    count = 0
    for i in prange(n):
        if not fluid[i]:
            for a in range(d):
                dr[i, a] = 0.0
            continue
        speed = 0.0
        for a in range(d):
            speed += velocity[i, a] * velocity[i, a]
        scale = -coeff * math.sqrt(speed)
        length = 0.0
        for a in range(d):
            dr[i, a] = scale * grad_c[i, a]
            length += dr[i, a] * dr[i, a]
        length = math.sqrt(length)
        if length > max_shift:
            f = max_shift / length
            for a in range(d):
                dr[i, a] *= f
        if length >= max_shift * (1.0 - 1e-9):
            count += 1
    return count


#: orders of the velocity carry :func:`carry_velocity` implements
CARRY_ORDERS = (1, 2)


def near_walls(fluid, neighbours, levels=2, *, pos=None, reach=None):
    """Fluid particles within ``levels`` neighbour hops of a wall particle; with
    ``pos`` and ``reach`` (the kernel support), each hop only to particles closer
    than ``reach``: the stencil of the gradient and of the Hessian, whatever skin
    the list carries beyond it.

    The second-order carry leaves them at first order: a wall particle's
    velocity is Adami's ghost 2 u_w - u~, which mirrors the profile across
    the wall and so flips the sign of its curvature (the mirror-point ghosts of
    :mod:`.mirror` are exact for linear profiles but flip curvature too).  The gradient at a fluid
    particle next to a wall sees that mirror, and the Hessian one hop further
    sees it through that gradient (channel, u = y (1 - y), n = 20: d2u/dy2 =
    +4.1 and -0.9 on the first two fluid rows instead of -2; -1.94 on the third).
    """
    if (pos is None) != (reach is None):
        raise ValueError("near_walls needs both pos and reach, or neither")
    mark = ~fluid
    for _ in range(levels):
        mark = mark | neighbours.touching(mark, pos, reach)
    return mark & fluid


def carry_velocity(pos, velocity_ext, dr, fluid, volume, h, *, kernel, neighbours,
                   order=1, grad_u=None):
    """u_i + (delta r_i . grad) u_i for fluid particles; with ``order=2`` also
    (1/2) delta r_i . H_i . delta r_i, except next to walls (:func:`near_walls`).
    ``grad_u``: the corrected gradient of ``velocity_ext`` at the fluid particles if
    already known."""
    if order not in CARRY_ORDERS:
        raise ValueError(f"carry order must be one of {CARRY_ORDERS}, got {order!r}")
    if grad_u is None:
        grad_u = operators.gradient(pos, velocity_ext, volume, h, corrected=True,
                                    kernel=kernel, neighbours=neighbours, targets=fluid)
    out = velocity_ext.copy()
    add_first_order_carry(out, grad_u, dr, fluid)
    if order == 2:
        # every neighbour of these is fluid with only fluid neighbours, so the
        # gradients the Hessian differences are all wall-free
        inner = fluid & ~near_walls(fluid, neighbours, pos=pos,
                                    reach=support_radius(kernel, h))
        n, k, d = grad_u.shape
        hess = operators.gradient(pos, grad_u.reshape(n, k * d), volume, h, corrected=True,
                                  kernel=kernel, neighbours=neighbours,
                                  targets=inner).reshape(n, k, d, d)
        out[inner] += 0.5 * np.einsum("ncab,na,nb->nc", hess[inner], dr[inner], dr[inner])
    return out
