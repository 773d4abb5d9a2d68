"""The operator registry: SPH Laplacian (viscosity-term) models and gradients.

One copy of every formula.  The patch test (:mod:`harness.cases.patch`) and
the ISPH solver call these functions and nothing else.

Notation used in every docstring below (Zheng, Ma & Shao 2018, Section 2):
``r_ij = r_i - r_j``, ``x = r_j - r_i = -r_ij``, ``u_ij = u_i - u_j``,
``V_j = m_j / rho_j``, ``grad_i W_ij = F(r) r_ij`` with ``F = (dW/dr)/r``
(negative inside the support), and the regularised pair weight

    w_ij = V_j F(r) r^2 / (r^2 + eta^2) = V_j (r_ij . grad_i W_ij) / (r^2 + eta^2).

Two moments of that weight appear in the corrected models:

    M_i  = sum_j w_ij x x^T         (d x d; Eq. 19's matrix is -M_i)
    tr M = sum_j w_ij r^2           (Eq. 17's H_bb, negative, ~ -d on a lattice)

Taylor expansion u_j = u_i + g.x + x^T H x / 2 + O(x^3) gives

    2 sum_j w_ij u_ij = -2 g . sum_j w_ij x - sum_j w_ij x^T H x,

and since  int F x x^T dV = -I  (integrate x . grad W by parts), the last term
tends to tr H = lap u: that is VISC-01 (Eq. 15).  VISC-03 removes the first
term with the corrected gradient and rescales by -d / tr M; VISC-04 replaces
the isotropic factor by the full M^{-1}.  Because all of them share the same
w_ij (the same eta, Eq. 19's sums included), VISC-03 and VISC-04 coincide to
round-off on a symmetric lattice, as Section 4.4 of the paper states.

``eta`` defaults to ``ETA_FACTOR * h`` (0.01 h) in every model.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from numba import njit, prange

from .kernels import eval_c, f_c, kernel_constants, kernel_id, support_radius
from .neighbours import Neighbours, find_neighbours

#: default regularisation eta = ETA_FACTOR * h, used by every model
ETA_FACTOR = 0.01
#: rows per parallel chunk in loops that need scratch arrays
CHUNK = 256


# --------------------------------------------------------------------------
# small dense helpers (d = 2 or 3)
# --------------------------------------------------------------------------
@njit(cache=True)
def _inverse_sym(m, d, out):
    """Inverse of the symmetric d x d moment matrix ``m`` into ``out``.

    Returns False when m is (nearly) singular -- fewer than d independent
    neighbour directions -- in which case ``out`` holds the isotropic
    inverse d / tr(m) * I instead, i.e. the correction is switched off.
    """
    tr = 0.0
    for a in range(d):
        tr += m[a, a]
    if d == 2:
        det = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
        scale = (tr / 2.0) ** 2
        if tr != 0.0 and abs(det) > 1e-10 * scale:
            out[0, 0] = m[1, 1] / det
            out[1, 1] = m[0, 0] / det
            out[0, 1] = -m[0, 1] / det
            out[1, 0] = -m[1, 0] / det
            return True
    else:
        c00 = m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1]
        c01 = m[1, 2] * m[2, 0] - m[1, 0] * m[2, 2]
        c02 = m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]
        det = m[0, 0] * c00 + m[0, 1] * c01 + m[0, 2] * c02
        scale = abs(tr / 3.0) ** 3
        if tr != 0.0 and abs(det) > 1e-10 * scale:
            out[0, 0] = c00 / det
            out[1, 0] = c01 / det
            out[2, 0] = c02 / det
            out[0, 1] = (m[0, 2] * m[2, 1] - m[0, 1] * m[2, 2]) / det
            out[1, 1] = (m[0, 0] * m[2, 2] - m[0, 2] * m[2, 0]) / det
            out[2, 1] = (m[0, 1] * m[2, 0] - m[0, 0] * m[2, 1]) / det
            out[0, 2] = (m[0, 1] * m[1, 2] - m[0, 2] * m[1, 1]) / det
            out[1, 2] = (m[0, 2] * m[1, 0] - m[0, 0] * m[1, 2]) / det
            out[2, 2] = (m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]) / det
            return True
    for a in range(d):
        for b in range(d):
            out[a, b] = 0.0
        out[a, a] = d / tr if tr != 0.0 else 0.0
    return False


@njit(cache=True, inline="always")
def _sep(pos, i, j, a, per):
    """x_a = (r_j - r_i)_a, the minimum image on periodic axes (per[a] > 0)."""
    x = pos[j, a] - pos[i, a]
    if per[a] > 0.0:
        x -= per[a] * math.floor(x / per[a] + 0.5)
    return x


@njit(cache=True, inline="always")
def _r2(pos, i, j, per, three):
    """|r_j - r_i|^2 (minimum image), summed per axis written out: in a loop over
    range(d), d known only at run time, the pair loops ran slower (40k, 2D)."""
    x0 = _sep(pos, i, j, 0, per)
    x1 = _sep(pos, i, j, 1, per)
    r2 = x0 * x0 + x1 * x1
    if three:
        x2 = _sep(pos, i, j, 2, per)
        r2 += x2 * x2
    return r2


@njit(cache=True, inline="always")
def pair_weight(kc, r2, vol_j, eta2):
    """w_ij = V_j F(r) r^2 / (r^2 + eta^2) = V_j (r_ij . grad_i W_ij)/(r^2 + eta^2).

    The one place the regularised pair weight is written: VISC-01 (Eq. 15),
    VISC-03 (Eq. 17), the moment matrix of Eq. 19, the corrected gradient and
    the PPE Laplacian of Eq. 14 (harness.isph.ppe) all use it, or its two factors
    :func:`pair_f` and :func:`regularised` where the sums need V_j F(r) as well
    (:func:`_moment_sums`).
    """
    return regularised(pair_f(kc, r2, vol_j), r2, eta2)


@njit(cache=True, inline="always")
def pair_f(kc, r2, vol_j):
    """V_j F(r): V_j grad_i W_ij = V_j F(r) r_ij (Eq. 2's pair term, F = (dW/dr)/r)."""
    return vol_j * f_c(kc, math.sqrt(r2))


@njit(cache=True, inline="always")
def regularised(f, r2, eta2):
    """The pair weight from f = V_j F(r): f r^2 / (r^2 + eta^2) (:func:`pair_weight`)."""
    return f * r2 / (r2 + eta2)


def _per(nb, pos):
    if nb.period is None:
        return np.zeros(pos.shape[1])
    return np.ascontiguousarray(nb.period, dtype=np.float64)


# --------------------------------------------------------------------------
# Laplacian models: one compiled pair loop each, same signature
#   (pos, vals, vol, h, kid, eta2, indptr, indices, rows, per, out)
# per: box length per axis for periodic neighbours (0 = open), see _sep
# --------------------------------------------------------------------------
@njit(parallel=True, cache=True, fastmath=True)
def _visc01(pos, vals, vol, h, kid, eta2, indptr, indices, rows, per, out):
    d = pos.shape[1]
    kc = kernel_constants(kid, h, d)
    k = vals.shape[1]
    for t in prange(rows.size):
        i = rows[t]
        # components 0 and 1 (a velocity, a scalar) summed in scalars, further ones
        # in out (see _interpolate)
        s0 = 0.0
        s1 = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            r2 = 0.0
            for a in range(d):
                dx = _sep(pos, i, j, a, per)
                r2 += dx * dx
            w = pair_weight(kc, r2, vol[j], eta2)
            s0 += w * (vals[i, 0] - vals[j, 0])
            if k > 1:
                s1 += w * (vals[i, 1] - vals[j, 1])
            for c in range(2, k):
                out[i, c] += w * (vals[i, c] - vals[j, c])
        out[i, 0] = 2.0 * s0
        if k > 1:
            out[i, 1] = 2.0 * s1
        for c in range(2, k):
            out[i, c] *= 2.0


@njit(parallel=True, cache=True, fastmath=True)
def _visc02(pos, vals, vol, h, kid, eta2, indptr, indices, rows, per, out):
    d = pos.shape[1]
    kc = kernel_constants(kid, h, d)
    k = vals.shape[1]
    for t in prange(rows.size):
        i = rows[t]
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            r2 = 0.0
            for a in range(d):
                dx = _sep(pos, i, j, a, per)
                r2 += dx * dx
            r = math.sqrt(r2)
            d2w = eval_c(kc, r)[2]
            lapw = d2w + (d - 1) * f_c(kc, r)
            for c in range(k):
                out[i, c] += vol[j] * lapw * (vals[j, c] - vals[i, c])


@njit(parallel=True, cache=True, fastmath=True)
def _visc02_printed(pos, vals, vol, h, kid, eta2, indptr, indices, rows, per, out):
    d = pos.shape[1]
    kc = kernel_constants(kid, h, d)
    k = vals.shape[1]
    for t in prange(rows.size):
        i = rows[t]
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            r2 = 0.0
            for a in range(d):
                dx = _sep(pos, i, j, a, per)
                r2 += dx * dx
            r = math.sqrt(r2)
            fac = eval_c(kc, r)[2] - f_c(kc, r)
            for c in range(k):
                out[i, c] += vol[j] * fac * (vals[i, c] - vals[j, c])


@njit(cache=True, fastmath=True, inline="always")
def _moment_sums(pos, vals, vol, kc, eta2, indptr, indices, per, i, m, b, s, rhs, gc,
                 with_gc):
    """The sums of particle i shared by VISC-03 and the corrected gradient.

    m = sum_j w_ij x x^T (Eq. 19's matrix is -m), b = sum_j w_ij x,
    s = sum_j w_ij u_ij, rhs = sum_j w_ij (u_j - u_i) x  (x = r_j - r_i); with
    ``with_gc`` also gc = sum_j V_j F(r) r_ij = -sum_j pair_f x, Eq. 2 of f = 1
    (the shifting's concentration gradient, from the same pass; pair_f is the
    factor of Eq. 2's pair term that :func:`_plain_gradient_pair` returns too).

    m and b are summed in scalars, one loop per dimension: summed into the
    arrays, whose stores the compiler cannot keep in registers, the corrected
    gradient took 1.6-2.3 times as long (40k particles, 2D and 3D).
    """
    k = vals.shape[1]
    s[:] = 0.0
    rhs[:] = 0.0
    if pos.shape[1] == 2:
        # components 0 and 1 (a pressure, a velocity: the solver's cases) are summed
        # in scalars too, further ones in rhs and s (corrected gradient of a velocity
        # at 40k: 14.8 -> 12.5 ms)
        m00 = m01 = m11 = b0 = b1 = 0.0
        s0 = s1 = r00 = r01 = r10 = r11 = 0.0
        g0 = g1 = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            x0 = _sep(pos, i, j, 0, per)
            x1 = _sep(pos, i, j, 1, per)
            r2 = x0 * x0 + x1 * x1
            f = pair_f(kc, r2, vol[j])
            w = regularised(f, r2, eta2)
            if with_gc:
                g0 -= f * x0
                g1 -= f * x1
            wx0 = w * x0
            wx1 = w * x1
            b0 += wx0
            b1 += wx1
            m00 += wx0 * x0
            m01 += wx0 * x1
            m11 += wx1 * x1
            du = vals[j, 0] - vals[i, 0]
            s0 -= w * du
            r00 += wx0 * du
            r10 += wx1 * du
            if k > 1:
                du = vals[j, 1] - vals[i, 1]
                s1 -= w * du
                r01 += wx0 * du
                r11 += wx1 * du
            for c in range(2, k):
                du = vals[j, c] - vals[i, c]
                s[c] -= w * du
                rhs[0, c] += wx0 * du
                rhs[1, c] += wx1 * du
        m[0, 0], m[0, 1], m[1, 0], m[1, 1] = m00, m01, m01, m11
        b[0], b[1] = b0, b1
        s[0], rhs[0, 0], rhs[1, 0] = s0, r00, r10
        if k > 1:
            s[1], rhs[0, 1], rhs[1, 1] = s1, r01, r11
        if with_gc:
            gc[0], gc[1] = g0, g1
        return
    m00 = m01 = m02 = m11 = m12 = m22 = b0 = b1 = b2 = 0.0
    g0 = g1 = g2 = 0.0
    for p in range(indptr[i], indptr[i + 1]):
        j = indices[p]
        x0 = _sep(pos, i, j, 0, per)
        x1 = _sep(pos, i, j, 1, per)
        x2 = _sep(pos, i, j, 2, per)
        r2 = x0 * x0 + x1 * x1 + x2 * x2
        f = pair_f(kc, r2, vol[j])
        w = regularised(f, r2, eta2)
        if with_gc:
            g0 -= f * x0
            g1 -= f * x1
            g2 -= f * x2
        wx0 = w * x0
        wx1 = w * x1
        wx2 = w * x2
        b0 += wx0
        b1 += wx1
        b2 += wx2
        m00 += wx0 * x0
        m01 += wx0 * x1
        m02 += wx0 * x2
        m11 += wx1 * x1
        m12 += wx1 * x2
        m22 += wx2 * x2
        for c in range(k):
            du = vals[j, c] - vals[i, c]
            s[c] -= w * du
            rhs[0, c] += wx0 * du
            rhs[1, c] += wx1 * du
            rhs[2, c] += wx2 * du
    m[0, 0], m[0, 1], m[0, 2] = m00, m01, m02
    m[1, 0], m[1, 1], m[1, 2] = m01, m11, m12
    m[2, 0], m[2, 1], m[2, 2] = m02, m12, m22
    b[0], b[1], b[2] = b0, b1, b2
    if with_gc:
        gc[0], gc[1], gc[2] = g0, g1, g2


@njit(parallel=True, cache=True, fastmath=True)
def _visc03(pos, vals, vol, h, kid, eta2, indptr, indices, rows, per, out):
    d = pos.shape[1]
    kc = kernel_constants(kid, h, d)
    k = vals.shape[1]
    for ch in prange((rows.size + CHUNK - 1) // CHUNK):
        # scratch allocated once per chunk of rows, not once per particle
        m = np.empty((d, d))
        b = np.empty(d)
        s = np.empty(k)
        rhs = np.empty((d, k))
        minv = np.empty((d, d))
        for t in range(ch * CHUNK, min((ch + 1) * CHUNK, rows.size)):
            i = rows[t]
            _moment_sums(pos, vals, vol, kc, eta2, indptr, indices, per, i, m, b, s, rhs,
                         b, False)
            tr = 0.0
            for a in range(d):
                tr += m[a, a]
            if tr == 0.0:
                for c in range(k):
                    out[i, c] = 0.0
                continue
            _inverse_sym(m, d, minv)
            for c in range(k):
                # corrected gradient g = M^{-1} rhs (Eqs. 18-19); g . b removes
                # the first-order Taylor term from the VISC-01 sum
                gb = 0.0
                for a in range(d):
                    ga = 0.0
                    for bb in range(d):
                        ga += minv[a, bb] * rhs[bb, c]
                    gb += ga * b[a]
                out[i, c] = -d / tr * (2.0 * s[c] + 2.0 * gb)


@njit(cache=True, fastmath=True, inline="always")
def _visc04_sums(pos, vals, vol, kc, eta2, indptr, indices, per, i, m, tt):
    """Eq. 20's sums of particle i, with q_ij = V_j F(r) / (r^2 + eta^2):
    m = sum_j q_ij r^2 x x^T and tt = sum_j q_ij x x^T (u_i - u_j), upper
    triangle of tt only.  m is summed in scalars, one loop per dimension, for
    the reason given in :func:`_moment_sums`."""
    k = vals.shape[1]
    tt[:] = 0.0
    if pos.shape[1] == 2:
        # components 0 and 1 in scalars too, further ones in tt (as in _moment_sums)
        m00 = m01 = m11 = 0.0
        a00 = a01 = a11 = c00 = c01 = c11 = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            x0 = _sep(pos, i, j, 0, per)
            x1 = _sep(pos, i, j, 1, per)
            r2 = x0 * x0 + x1 * x1
            q = vol[j] * f_c(kc, math.sqrt(r2)) / (r2 + eta2)
            q00 = q * x0 * x0
            q01 = q * x0 * x1
            q11 = q * x1 * x1
            m00 += q00 * r2
            m01 += q01 * r2
            m11 += q11 * r2
            du = vals[i, 0] - vals[j, 0]
            a00 += q00 * du
            a01 += q01 * du
            a11 += q11 * du
            if k > 1:
                du = vals[i, 1] - vals[j, 1]
                c00 += q00 * du
                c01 += q01 * du
                c11 += q11 * du
            for c in range(2, k):
                du = vals[i, c] - vals[j, c]
                tt[0, 0, c] += q00 * du
                tt[0, 1, c] += q01 * du
                tt[1, 1, c] += q11 * du
        m[0, 0], m[0, 1], m[1, 0], m[1, 1] = m00, m01, m01, m11
        tt[0, 0, 0], tt[0, 1, 0], tt[1, 1, 0] = a00, a01, a11
        if k > 1:
            tt[0, 0, 1], tt[0, 1, 1], tt[1, 1, 1] = c00, c01, c11
        return
    m00 = m01 = m02 = m11 = m12 = m22 = 0.0
    for p in range(indptr[i], indptr[i + 1]):
        j = indices[p]
        x0 = _sep(pos, i, j, 0, per)
        x1 = _sep(pos, i, j, 1, per)
        x2 = _sep(pos, i, j, 2, per)
        r2 = x0 * x0 + x1 * x1 + x2 * x2
        q = vol[j] * f_c(kc, math.sqrt(r2)) / (r2 + eta2)
        q00 = q * x0 * x0
        q01 = q * x0 * x1
        q02 = q * x0 * x2
        q11 = q * x1 * x1
        q12 = q * x1 * x2
        q22 = q * x2 * x2
        m00 += q00 * r2
        m01 += q01 * r2
        m02 += q02 * r2
        m11 += q11 * r2
        m12 += q12 * r2
        m22 += q22 * r2
        for c in range(k):
            du = vals[i, c] - vals[j, c]
            tt[0, 0, c] += q00 * du
            tt[0, 1, c] += q01 * du
            tt[0, 2, c] += q02 * du
            tt[1, 1, c] += q11 * du
            tt[1, 2, c] += q12 * du
            tt[2, 2, c] += q22 * du
    m[0, 0], m[0, 1], m[0, 2] = m00, m01, m02
    m[1, 0], m[1, 1], m[1, 2] = m01, m11, m12
    m[2, 0], m[2, 1], m[2, 2] = m02, m12, m22


@njit(parallel=True, cache=True, fastmath=True)
def _visc04(pos, vals, vol, h, kid, eta2, indptr, indices, rows, per, out):
    d = pos.shape[1]
    kc = kernel_constants(kid, h, d)
    k = vals.shape[1]
    for ch in prange((rows.size + CHUNK - 1) // CHUNK):
        m = np.empty((d, d))
        tt = np.empty((d, d, k))
        minv = np.empty((d, d))
        for t in range(ch * CHUNK, min((ch + 1) * CHUNK, rows.size)):
            i = rows[t]
            _visc04_sums(pos, vals, vol, kc, eta2, indptr, indices, per, i, m, tt)
            if m[0, 0] == 0.0:
                for c in range(k):
                    out[i, c] = 0.0
                continue
            _inverse_sym(m, d, minv)
            for c in range(k):
                acc = 0.0
                for a in range(d):
                    acc += minv[a, a] * tt[a, a, c]
                    for bb in range(a + 1, d):
                        acc += 2.0 * minv[a, bb] * tt[a, bb, c]
                out[i, c] = -2.0 * acc


@dataclass(frozen=True)
class Model:
    """A registered Laplacian model."""

    name: str
    equation: str
    summary: str
    loop: Callable
    public: bool = True


_REGISTRY: dict[str, Model] = {}


def register(model: Model) -> None:
    """Add a model to the registry (see README, 'Adding a viscosity model')."""
    if model.name in _REGISTRY:
        raise ValueError(f"model {model.name!r} is already registered")
    _REGISTRY[model.name] = model


register(Model(
    "VISC-01", "Eq. 15",
    "Morris (1997) / Cummins & Rudman (1999) hybrid: 2 sum V_j u_ij (r_ij.grad W)/(r^2+eta^2)",
    _visc01))
register(Model(
    "VISC-02", "Eq. 16 (consistent form)",
    "Gotoh et al. (2014) direct form: sum V_j (u_j - u_i) (W'' + (d-1) W'/r)",
    _visc02))
register(Model(
    "VISC-03", "Eqs. 17-19 (prefactor -d/H_bb)",
    "Schwaiger (2008): -d/tr(M) [VISC-01 sum + 2 (corrected grad u) . sum w_ij x]",
    _visc03))
register(Model(
    "VISC-04", "Eqs. 19-20",
    "Oger et al. (2007) renormalised: 2 sum V_j u_ij (r_ij . Gamma grad W)/(r^2+eta^2)",
    _visc04))
register(Model(
    "VISC-02-printed", "Eq. 16 as printed",
    "Eq. 16 exactly as printed: sum V_j (u_i - u_j)(W'' - W'/r); inconsistent "
    "(tends to -2 lap u in 2D), kept only to show the misprint",
    _visc02_printed, public=False))

#: names of the public viscosity models (documented variants excluded)
MODELS: tuple[str, ...] = tuple(m.name for m in _REGISTRY.values() if m.public)
#: every registered name, variants included
ALL_MODELS: tuple[str, ...] = tuple(_REGISTRY)


def get_model(name: str) -> Model:
    """The registered model ``name``; ValueError listing the known ones otherwise."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(
            f"unknown viscosity model {name!r}; known models: {', '.join(_REGISTRY)}"
        ) from None


# --------------------------------------------------------------------------
# public API
# --------------------------------------------------------------------------
def _prepare(pos, values, volume, h, kernel, eta, neighbours, targets):
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] not in (2, 3):
        raise ValueError(f"pos must have shape (N, 2) or (N, 3), got {pos.shape}")
    n = pos.shape[0]
    vals = np.asarray(values, dtype=np.float64)
    no_components = vals.ndim == 2 and vals.shape[1] == 0  # the loops write component 0
    if vals.ndim not in (1, 2) or vals.shape[0] != n or no_components:
        raise ValueError(f"values must have shape ({n},) or ({n}, k) with k >= 1 to "
                         f"match pos, got {vals.shape}")
    scalar = vals.ndim == 1
    vals = np.ascontiguousarray(vals.reshape(n, 1) if scalar else vals)
    vol = np.asarray(volume, dtype=np.float64)
    if vol.shape != (n,) or not vol.flags.writeable or not vol.flags.c_contiguous:
        # always a writable C array: numba compiles a loop once per argument type,
        # and a read-only one (np.broadcast_to's view) is another type (about 12 s
        # of compile per loop and type)
        vol = np.array(np.broadcast_to(vol, (n,)), dtype=np.float64)
    h = float(h)
    if not h > 0:
        raise ValueError(f"smoothing length h must be positive, got {h}")
    kid = kernel_id(kernel)
    eta = ETA_FACTOR * h if eta is None else float(eta)
    radius = support_radius(kernel, h)
    if neighbours is None:
        neighbours = find_neighbours(pos, radius, targets)
    elif not isinstance(neighbours, Neighbours):
        raise TypeError("neighbours must be a harness.neighbours.Neighbours")
    elif neighbours.radius < radius * (1 - 1e-12):
        raise ValueError(
            f"neighbour radius {neighbours.radius} is smaller than the kernel "
            f"support {radius}")
    if targets is None:
        rows = np.arange(n, dtype=np.int64)
    else:
        targets = np.asarray(targets)
        rows = (np.flatnonzero(targets) if targets.dtype == bool
                else targets.astype(np.int64).ravel())
    return pos, vals, scalar, vol, h, kid, eta, neighbours, rows


def _finish(out, rows, scalar):
    if rows.size != out.shape[0]:
        mask = np.ones(out.shape[0], dtype=bool)
        mask[rows] = False
        out[mask] = np.nan
    return out[:, 0] if scalar else out


def laplacian(model, pos, values, volume, h, *, kernel="cubic", eta=None,
              neighbours=None, targets=None):
    """Laplacian of ``values`` at every particle by the registered ``model``.

    ``values`` is (N,) or (N, k) -- a velocity field gives its viscous term
    component-wise; ``volume`` is V = m/rho, a scalar or (N,).  ``neighbours``
    is a :class:`~harness.neighbours.Neighbours` whose radius covers the
    kernel support (built here when omitted).  With ``targets`` (bool mask or
    indices) only those particles are evaluated (all others act as
    neighbours) and the rest of the result is NaN.  A particle with no
    neighbours gets 0.
    """
    m = get_model(model)
    pos, vals, scalar, vol, h, kid, eta, nb, rows = _prepare(
        pos, values, volume, h, kernel, eta, neighbours, targets)
    out = np.zeros_like(vals)
    m.loop(pos, vals, vol, h, kid, eta * eta, nb.loop_indptr, nb.loop_indices, rows, _per(nb, pos), out)
    return _finish(out, rows, scalar)


@njit(cache=True)
def _gradient_corrected(pos, vals, vol, h, kid, eta2, indptr, indices, rows, per, out):
    _gradient_corrected_gc(pos, vals, vol, h, kid, eta2, indptr, indices, rows, per, out,
                           np.empty((0, pos.shape[1])), False)


@njit(parallel=True, cache=True, fastmath=True)
def _gradient_corrected_gc(pos, vals, vol, h, kid, eta2, indptr, indices, rows, per, out,
                           grad_c, with_gc):
    """The corrected gradient into out; with ``with_gc`` also Eq. 2's gradient of
    f = 1 into grad_c (see _moment_sums)."""
    d = pos.shape[1]
    kc = kernel_constants(kid, h, d)
    k = vals.shape[1]
    for ch in prange((rows.size + CHUNK - 1) // CHUNK):
        m = np.empty((d, d))
        b = np.empty(d)
        s = np.empty(k)
        rhs = np.empty((d, k))
        minv = np.empty((d, d))
        gc = np.empty(d)
        for t in range(ch * CHUNK, min((ch + 1) * CHUNK, rows.size)):
            i = rows[t]
            _moment_sums(pos, vals, vol, kc, eta2, indptr, indices, per, i, m, b, s, rhs,
                         gc, with_gc)
            if with_gc:
                for a in range(d):
                    grad_c[i, a] = gc[a]
            _inverse_sym(m, d, minv)
            for c in range(k):
                for a in range(d):
                    g = 0.0
                    for bb in range(d):
                        g += minv[a, bb] * rhs[bb, c]
                    out[i, c, a] = g


@njit(cache=True, fastmath=True, inline="always")
def _plain_gradient_pair(pos, vol, kc, i, j, per, three):
    """(V_j F(r), r_i - r_j per axis): V_j grad_i W_ij = V_j F(r) r_ij of Eq. 2."""
    # r_i - r_j per axis, written out: in a loop over range(d), d known only at run
    # time, this kernel ran at half speed (40k particles, 2D)
    x0 = -_sep(pos, i, j, 0, per)
    x1 = -_sep(pos, i, j, 1, per)
    x2 = -_sep(pos, i, j, 2, per) if three else 0.0
    return pair_f(kc, x0 * x0 + x1 * x1 + x2 * x2, vol[j]), x0, x1, x2


@njit(parallel=True, cache=True, fastmath=True)
def _gradient_plain(pos, vals, vol, h, kid, eta2, indptr, indices, rows, per, out):
    d = pos.shape[1]
    three = d == 3
    kc = kernel_constants(kid, h, d)
    k = vals.shape[1]
    for t in prange(rows.size):
        i = rows[t]
        # component 0 (the shifting's concentration gradient, every step) in a loop of
        # its own, summed in scalars, as in _interpolate; further ones in out, in a
        # second loop
        g0 = 0.0
        g1 = 0.0
        g2 = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            f, x0, x1, x2 = _plain_gradient_pair(pos, vol, kc, i, j, per, three)
            fv = vals[j, 0] * f
            g0 += fv * x0
            g1 += fv * x1
            g2 += fv * x2
        out[i, 0, 0] = g0
        out[i, 0, 1] = g1
        if three:
            out[i, 0, 2] = g2
        if k > 1:
            for p in range(indptr[i], indptr[i + 1]):
                j = indices[p]
                f, x0, x1, x2 = _plain_gradient_pair(pos, vol, kc, i, j, per, three)
                for c in range(1, k):
                    fv = vals[j, c] * f
                    out[i, c, 0] += fv * x0
                    out[i, c, 1] += fv * x1
                    if three:
                        out[i, c, 2] += fv * x2


def gradient(pos, values, volume, h, *, corrected=True, kernel="cubic", eta=None,
             neighbours=None, targets=None):
    """Gradient of ``values``: shape (N, d) for scalar values, (N, k, d) otherwise.

    ``corrected=True``: Eqs. 18-19, sum_j V_j (u_j - u_i) Gamma_i grad_i W_ij
    with Eq. 18's missing V_j restored and the pair weight regularised like
    every other operator (r^2/(r^2+eta^2)); exact for linear fields on any
    layout.  Written as M_i^{-1} sum_j w_ij (u_j - u_i) x, since Gamma_i = -M_i^{-1}.
    ``corrected=False``: Eq. 2 as printed, sum_j V_j u_j grad_i W_ij.
    """
    pos, vals, scalar, vol, h, kid, eta, nb, rows = _prepare(
        pos, values, volume, h, kernel, eta, neighbours, targets)
    out = np.zeros((pos.shape[0], vals.shape[1], pos.shape[1]))
    loop = _gradient_corrected if corrected else _gradient_plain
    loop(pos, vals, vol, h, kid, eta * eta, nb.loop_indptr, nb.loop_indices, rows, _per(nb, pos), out)
    out = _finish(out, rows, False)
    return out[:, 0, :] if scalar else out


@njit(cache=True, fastmath=True, inline="always")
def divergence_pair(pos, vals, vol, kc, i, j, per, three):
    """(V_j F(r) u_ij . r_ij, |r_ij|^2, V_j F(r)): Eq. 4's pair term (summed and
    negated, the divergence), the squared distance and :func:`pair_f`, from one
    pass over the axes.  The one place the term is written: :func:`divergence` and
    the source sums of the PPE assembly
    (:func:`harness.isph.ppe.assemble`, which builds its matrix entry from the
    same f)."""
    x0 = -_sep(pos, i, j, 0, per)
    x1 = -_sep(pos, i, j, 1, per)
    r2 = x0 * x0 + x1 * x1
    udotr = (vals[i, 0] - vals[j, 0]) * x0 + (vals[i, 1] - vals[j, 1]) * x1
    if three:
        x2 = -_sep(pos, i, j, 2, per)
        r2 += x2 * x2
        udotr += (vals[i, 2] - vals[j, 2]) * x2
    f = pair_f(kc, r2, vol[j])
    return f * udotr, r2, f


@njit(cache=True, fastmath=True, inline="always")
def _divergence_pair(pos, vals, vol, kc, i, j, per, three):
    """(V_j F(r) u_ij . r_ij, |r_ij|): :func:`divergence_pair`'s term and the distance."""
    term, r2, _ = divergence_pair(pos, vals, vol, kc, i, j, per, three)
    return term, math.sqrt(r2)


@njit(parallel=True, cache=True, fastmath=True)
def _divergence(pos, vals, vol, h, kid, eta2, indptr, indices, rows, per, out):
    d = pos.shape[1]
    three = d == 3
    kc = kernel_constants(kid, h, d)
    for t in prange(rows.size):
        i = rows[t]
        acc = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            acc += _divergence_pair(pos, vals, vol, kc, i, j, per, three)[0]
        out[i, 0] = -acc


def divergence(pos, velocity, volume, h, *, kernel="cubic", neighbours=None,
               targets=None, corrected=False):
    """Eq. 4 with constant density: div u_i = -sum_j V_j u_ij . grad_i W_ij.

    ``corrected=True``: the trace of the corrected gradient (Eqs. 18-19,
    :func:`gradient`), exact for linear velocity fields on any layout.  Eq. 4
    is exact for them only where sum_j V_j x_ij grad_i W_ij is -I, e.g. on a
    full lattice: for the shear u = (y, 0) on rows sliding past each other (a
    Couette flow) it is sum_j V_j y_ij d_x W_ij, not zero.
    """
    if corrected:
        grad = gradient(pos, velocity, volume, h, corrected=True, kernel=kernel,
                        neighbours=neighbours, targets=targets)
        if grad.ndim != 3 or grad.shape[1] != grad.shape[2]:
            raise ValueError("velocity must have one component per dimension")
        return np.einsum("naa->n", grad)
    pos, vals, _, vol, h, kid, eta, nb, rows = _prepare(
        pos, velocity, volume, h, kernel, 0.0, neighbours, targets)
    if vals.shape[1] != pos.shape[1]:
        raise ValueError("velocity must have one component per dimension")
    out = np.zeros((pos.shape[0], 1))
    _divergence(pos, vals, vol, h, kid, 0.0, nb.loop_indptr, nb.loop_indices, rows, _per(nb, pos), out)
    return _finish(out, rows, True)


@njit(parallel=True, cache=True, fastmath=True)
def _pressure_gradient(pos, vals, vol, h, kid, eta2, indptr, indices, rows, per, out):
    d = pos.shape[1]
    three = d == 3
    kc = kernel_constants(kid, h, d)
    for t in prange(rows.size):
        i = rows[t]
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            x0 = -_sep(pos, i, j, 0, per)
            x1 = -_sep(pos, i, j, 1, per)
            x2 = -_sep(pos, i, j, 2, per) if three else 0.0
            f = (vol[j] * f_c(kc, math.sqrt(x0 * x0 + x1 * x1 + x2 * x2))
                 * (vals[i, 0] + vals[j, 0]))
            out[i, 0] += f * x0
            out[i, 1] += f * x1
            if three:
                out[i, 2] += f * x2


def pressure_gradient(pos, pressure, volume, h, *, kernel="cubic", neighbours=None,
                      targets=None):
    """Eq. 3 with constant density rho: grad P_i = sum_j V_j (P_i + P_j) grad_i W_ij."""
    pos, vals, _, vol, h, kid, eta, nb, rows = _prepare(
        pos, pressure, volume, h, kernel, 0.0, neighbours, targets)
    out = np.zeros((pos.shape[0], pos.shape[1]))
    _pressure_gradient(pos, vals, vol, h, kid, 0.0,
        nb.loop_indptr, nb.loop_indices, rows, _per(nb, pos), out)
    return _finish(out, rows, False)


def gradient_and_concentration_gradient(pos, values, volume, h, *, kernel="cubic",
                                        eta=None, neighbours=None, targets=None):
    """(:func:`gradient` of ``values``, corrected, and grad C = sum_j V_j grad_i W_ij,
    Eq. 2 of f = 1 as :func:`gradient` with ``corrected=False`` gives it), at
    ``targets`` (NaN elsewhere), from one pass over the pairs: the shifting needs
    both at the same positions (Lind et al.'s grad C for the shift, the velocity's
    gradient for the carry)."""
    pos, vals, scalar, vol, h, kid, eta, nb, rows = _prepare(
        pos, values, volume, h, kernel, eta, neighbours, targets)
    out = np.zeros((pos.shape[0], vals.shape[1], pos.shape[1]))
    grad_c = np.zeros((pos.shape[0], pos.shape[1]))
    _gradient_corrected_gc(pos, vals, vol, h, kid, eta * eta, nb.loop_indptr, nb.loop_indices, rows,
                           _per(nb, pos), out, grad_c, True)
    out = _finish(out, rows, False)
    return (out[:, 0, :] if scalar else out), _finish(grad_c, rows, False)


@njit(cache=True, fastmath=True, inline="always")
def _kernel_weight(kc, vol_j, r):
    """V_j W(r), the pair term of Eq. 1 (of f = 1)."""
    return vol_j * eval_c(kc, r)[0]


@njit(cache=True, fastmath=True, inline="always")
def _interpolation_weight(pos, vol, kc, i, j, per, three):
    """V_j W_ij of Eq. 1."""
    return _kernel_weight(kc, vol[j], math.sqrt(_r2(pos, i, j, per, three)))


@njit(parallel=True, cache=True, fastmath=True)
def _interpolate(pos, vals, vol, h, kid, eta2, indptr, indices, rows, per, out):
    d = pos.shape[1]
    three = d == 3
    kc = kernel_constants(kid, h, d)
    k = vals.shape[1]
    for t in prange(rows.size):
        i = rows[t]
        w0 = _kernel_weight(kc, vol[i], 0.0)
        # component 0 (the solver's density, every step) in a loop of its own, summed
        # in a scalar: with the other components' loop inside it, this loop took
        # twice as long even when there were none (40k particles, 2D: 4.8 -> 2.4 ms)
        acc = w0 * vals[i, 0]
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            acc += _interpolation_weight(pos, vol, kc, i, j, per, three) * vals[j, 0]
        out[i, 0] = acc
        if k > 1:
            for c in range(1, k):
                out[i, c] = w0 * vals[i, c]
            for p in range(indptr[i], indptr[i + 1]):
                j = indices[p]
                w = _interpolation_weight(pos, vol, kc, i, j, per, three)
                for c in range(1, k):
                    out[i, c] += w * vals[j, c]


def interpolate(pos, values, volume, h, *, kernel="cubic", neighbours=None,
                targets=None):
    """Eq. 1: f_i = sum_j V_j f_j W_ij, the self term j = i included."""
    pos, vals, scalar, vol, h, kid, eta, nb, rows = _prepare(
        pos, values, volume, h, kernel, 0.0, neighbours, targets)
    out = np.zeros_like(vals)
    _interpolate(pos, vals, vol, h, kid, 0.0, nb.loop_indptr, nb.loop_indices, rows, _per(nb, pos), out)
    return _finish(out, rows, scalar)


def moment_trace(pos, volume, h, *, kernel="cubic", eta=None, neighbours=None,
                 targets=None):
    """H_bb of Eq. 17 per particle: sum_j w_ij r_ij^2 (about -d on a lattice).

    Exposed so tests and the formula audit can show that the printed
    prefactor H_bb^{-1}/kappa is not unity on a lattice while -kappa/H_bb is.
    """
    pos, _, _, vol, h, kid, eta, nb, rows = _prepare(
        pos, np.zeros(len(pos)), volume, h, kernel, eta, neighbours, targets)
    out = np.zeros((pos.shape[0], 1))
    _moment_trace(pos, vol, h, kid, eta * eta, nb.loop_indptr, nb.loop_indices, rows, _per(nb, pos), out)
    return _finish(out, rows, True)


@njit(parallel=True, cache=True, fastmath=True)
def _moment_trace(pos, vol, h, kid, eta2, indptr, indices, rows, per, out):
    d = pos.shape[1]
    kc = kernel_constants(kid, h, d)
    for t in prange(rows.size):
        i = rows[t]
        acc = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            r2 = 0.0
            for a in range(d):
                dx = _sep(pos, i, j, a, per)
                r2 += dx * dx
            acc += pair_weight(kc, r2, vol[j], eta2) * r2
        out[i, 0] = acc
