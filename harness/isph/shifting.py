"""Fickian particle shifting (Lind, Xu, Stansby & Rogers 2012, J. Comput. Phys. 231:1499).

delta r_i = -D grad C_i,  D = A h |u_i| dt,  C_i = sum_j V_j W_ij, so
grad C_i = sum_j V_j grad_i W_ij (Eq. 2 of the paper applied to f = 1).
Particles move down the concentration gradient, toward uniform spacing; on a
uniform lattice grad C = 0 and nothing moves.  The shift is clipped to
``max_shift`` and the velocity is carried along by a first-order Taylor
correction u_i += (delta r_i . grad) u_i with the corrected gradient.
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


def carry_velocity(pos, velocity_ext, dr, fluid, volume, h, *, kernel, neighbours):
    """u_i + (delta r_i . grad) u_i for fluid particles."""
    grad_u = operators.gradient(pos, velocity_ext, volume, h, corrected=True, kernel=kernel,
                                neighbours=neighbours, targets=fluid)
    out = velocity_ext.copy()
    out[fluid] += np.einsum("ncd,nd->nc", grad_u[fluid], dr[fluid])
    return out
