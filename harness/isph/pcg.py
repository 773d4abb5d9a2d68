"""Preconditioned conjugate gradients in one compiled loop: with the diagonal
(Jacobi, :func:`jacobi_cg`) for the small pressure systems (below
:data:`harness.isph.ppe.AMG_MIN` unknowns), with one V-cycle of an AMG hierarchy
(:func:`amg_cg`, :mod:`.multigrid`) above.

The recurrence is scipy's ``scipy.sparse.linalg.cg`` line for line (same
start, same stopping test ||r|| < max(atol, rtol ||b||) checked before each
iteration, same iteration count); only the summation order of the dot products
and norms differs (a sequential sum here, BLAS in scipy), so the two agree to
round-off (``tests/test_pcg.py``).

Why not scipy's: at a few thousand unknowns each scipy iteration carries its
Python overhead (LinearOperator dispatch, the preconditioner as a sparse
diagonal product).  On the n = 40 cavity (2304 particles, 1600 unknowns, one
thread) the PPE solve took 15.7 ms of a 38.7 ms step with scipy's cg and 10.8
of 31.6 ms with this loop.  Above AMG_MIN the V-cycle dominates; scipy's cg with
the cycle in Python was kept there until 2026-12-25, when the cycle was compiled
too (the measurements are in :mod:`.multigrid`'s doc).

``null``: a bool mask of the unknowns carrying the null vector (1 there, 0
elsewhere), or None.  The preconditioned residual is then
projected off that vector, z[null] -= mean(z[null]), as
:func:`harness.isph.ppe._off_null` does for the AMG preconditioner.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .multigrid import csr_arrays, no_levels, product, v_cycle


@njit(cache=True)
def _dot(a, b):
    s = 0.0
    for i in range(a.size):
        s += a[i] * b[i]
    return s


# error_model="numpy": a breakdown (p.q = 0) gives inf / NaN and runs to maxiter,
# as in scipy, instead of raising ZeroDivisionError
@njit(cache=True, error_model="numpy")
def _cg(indptr, indices, data, b, x, inv_diag, levels, atol, maxiter, null):
    """CG from x; the preconditioner is the diagonal when ``levels`` holds no
    transfer operators (:func:`.multigrid.no_levels`), else one V-cycle of them."""
    jacobi = len(levels[4]) == 0
    n = b.size
    r = np.empty(n)
    q = np.empty(n)
    z = np.empty(n)
    p = np.empty(n)
    nonzero_start = False
    for i in range(n):
        if x[i] != 0.0:
            nonzero_start = True
            break
    if nonzero_start:
        product(indptr, indices, data, x, q)
        for i in range(n):
            r[i] = b[i] - q[i]
    else:
        r[:] = b
    n_null = 0
    for i in range(null.size):
        if null[i]:
            n_null += 1
    rho_prev = 0.0
    for it in range(maxiter):
        if np.sqrt(_dot(r, r)) < atol:
            return it, 0
        if jacobi:
            for i in range(n):
                z[i] = inv_diag[i] * r[i]
        else:
            v_cycle(indptr, indices, data, inv_diag, levels, r, z)
        if n_null:
            mean = 0.0
            for i in range(n):
                if null[i]:
                    mean += z[i]
            mean /= n_null
            for i in range(n):
                if null[i]:
                    z[i] -= mean
        rho = _dot(r, z)
        if it > 0:
            beta = rho / rho_prev
            for i in range(n):
                p[i] = p[i] * beta + z[i]
        else:
            p[:] = z
        product(indptr, indices, data, p, q)
        alpha = rho / _dot(p, q)
        for i in range(n):
            x[i] += alpha * p[i]
            r[i] -= alpha * q[i]
        rho_prev = rho
    return maxiter, maxiter


def _solve(name, a, b, x0, rtol, atol, maxiter, null, levels, diagonal):
    b = np.ascontiguousarray(b, dtype=np.float64)
    norm_b = float(np.linalg.norm(b))
    if norm_b == 0.0:
        return b.copy(), 0, 0
    atol = max(float(atol), float(rtol) * norm_b)
    if maxiter is None:
        maxiter = 10 * b.size
    x = np.zeros_like(b) if x0 is None else np.array(x0, dtype=np.float64)
    if a.shape != (b.size, b.size) or x.shape != b.shape:
        # the compiled loop does no bounds checks
        raise ValueError(f"{name}: matrix {a.shape}, b {b.shape}, x0 {x.shape} do not match")
    if null is None:
        mask = np.zeros(0, dtype=np.bool_)
    else:
        mask = np.asarray(null)
        if mask.dtype != np.bool_ or mask.shape != b.shape:
            raise ValueError(f"{name}: null must be a bool mask of shape {b.shape}")
    inv_diag = 1.0 / (a.diagonal() if diagonal is None else diagonal)
    iterations, info = _cg(*csr_arrays(a), b, x, inv_diag, levels, atol, int(maxiter), mask)
    return x, int(info), int(iterations)


def jacobi_cg(a, b, x0=None, *, rtol=1e-5, atol=0.0, maxiter=None, null=None):
    """CG for the CSR matrix ``a`` (symmetric positive definite, on the range of
    the null vector if ``null`` is given) preconditioned by its diagonal.

    Returns (x, info, iterations) with scipy's ``info``: 0 converged, maxiter
    if not.  ``b`` = 0 gives x = 0 at once, as scipy does."""
    return _solve("jacobi_cg", a, b, x0, rtol, atol, maxiter, null, no_levels(), None)


def amg_cg(a, b, hierarchy, x0=None, *, rtol=1e-5, atol=0.0, maxiter=None, null=None,
           diagonal=None):
    """CG for ``a`` as :func:`jacobi_cg`, preconditioned by one V-cycle of
    ``hierarchy`` (a :class:`.multigrid.Hierarchy`, whose finest level is ``a``
    itself: see :mod:`.multigrid`); ``diagonal``: ``a.diagonal()`` if the caller
    has it.  With ``null`` the cycle's output is projected off the null vector
    (as :func:`harness.isph.ppe._off_null` does for scipy's cg)."""
    if hierarchy.size != a.shape[0]:
        raise ValueError(f"amg_cg: matrix {a.shape} does not match the hierarchy's "
                         f"{hierarchy.size} unknowns")
    return _solve("amg_cg", a, b, x0, rtol, atol, maxiter, null, hierarchy.arrays(), diagonal)
