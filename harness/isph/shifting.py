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
Taylor-Green at 100^2 (VISC-03, lattice start, 57 % of the shifts at the
clip) the mean of |dr|^2 / (4 dt) is 0.64 % of nu, and the measured decay
rate moves from 0.41 % too slow (first order) to 0.47 % too fast (second
order), with the L1 velocity error at t = 2 from 1.19 % to 0.57 %.
"""
from __future__ import annotations

import numpy as np

from .. import operators


def shift_vectors(pos, velocity, fluid, volume, h, dt, a_coeff, max_shift, *, kernel,
                  neighbours):
    """delta r for the fluid particles (zero for walls), clipped to max_shift."""
    n = len(pos)
    grad_c = operators.gradient(pos, np.ones(n), volume, h, corrected=False, kernel=kernel,
                                neighbours=neighbours, targets=fluid)
    speed = np.linalg.norm(velocity, axis=1)
    dr = np.zeros_like(pos)
    dr[fluid] = -(a_coeff * h * dt) * speed[fluid, None] * grad_c[fluid]
    length = np.linalg.norm(dr, axis=1)
    too_far = length > max_shift
    if too_far.any():
        dr[too_far] *= (max_shift / length[too_far])[:, None]
    return dr


def carry_velocity(pos, velocity_ext, dr, fluid, volume, h, *, kernel, neighbours,
                   order=1):
    """u_i + (delta r_i . grad) u_i for fluid particles, plus
    (1/2) delta r_i . H_i . delta r_i with ``order=2``."""
    if order not in (1, 2):
        raise ValueError(f"carry order must be 1 or 2, got {order!r}")
    # the Hessian needs the gradient at the fluid's neighbours too (walls included)
    grad_u = operators.gradient(pos, velocity_ext, volume, h, corrected=True, kernel=kernel,
                                neighbours=neighbours, targets=None if order == 2 else fluid)
    out = velocity_ext.copy()
    out[fluid] += np.einsum("ncd,nd->nc", grad_u[fluid], dr[fluid])
    if order == 2:
        n, k, d = grad_u.shape
        hess = operators.gradient(pos, grad_u.reshape(n, k * d), volume, h, corrected=True,
                                  kernel=kernel, neighbours=neighbours,
                                  targets=fluid).reshape(n, k, d, d)
        out[fluid] += 0.5 * np.einsum("ncab,na,nb->nc", hess[fluid], dr[fluid], dr[fluid])
    return out
