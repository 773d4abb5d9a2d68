"""The PPE preconditioner's V-cycle, on a pyamg hierarchy, compiled.

pyamg builds the hierarchy (Ruge-Stueben or smoothed aggregation); this module
copies its levels into arrays (:class:`Hierarchy`) and applies the cycle in one
compiled call (:func:`v_cycle`), so that :mod:`.pcg` runs whole CG solves
without returning to Python.  Its Gauss-Seidel sweep is pyamg's,
x_i += (b_i - sum_j a_ij x_j) / a_ii row by row (pyamg sums the off-diagonal
terms and divides: the same to round-off), and its sparse products run on both
cores above PARALLEL_ROWS rows (row by row, so the result does not depend on the
number of threads).  Before 2026-12-25 the cycle walked pyamg's levels in
Python and called pyamg's Gauss-Seidel and scipy's products; on 22 systems
captured from the 40k lattice cavity the compiled cycle inside the compiled CG
takes 14.3-15.9 against 21.5-22.5 ms per solve (set-up excluded), the same CG
iterations, solutions within 4e-16 of each other (relative).  Most of that is
the index arrays' type: numba tests every signed index for a negative value to
wrap, so the arrays are held unsigned (a 40k sparse product: 0.35 ms against
scipy's 0.6 ms and 1.1-1.4 ms for the same loop with signed indices).

Three reasons not to use ``MultilevelSolver.aspreconditioner``:

* pyamg applies a preconditioner as ``solve(b, maxiter=1)``, which forms the
  fine-level residual b - A x twice more per application for its stopping test
  (an initial one at x = 0 and a final one), each a sparse product over the
  largest matrix.  Measured on a 32k-unknown system captured from the dx = 0.005
  cylinder campaign: 1.9 ms each, in a V-cycle of 13 ms.
* Python: every level's smoothing and products are separate calls, and CG's
  own loop (scipy's) is Python too.
* The smoothing is one forward Gauss-Seidel sweep before the coarse-grid
  correction and one backward sweep after it.  That cycle is a symmetric
  operator when A is symmetric, R = P^T and the coarsest solve is symmetric
  (pyamg's default, the pseudo-inverse), and positive definite since Gauss-Seidel
  converges on a symmetric positive definite A and the pseudo-inverse is positive
  semi-definite on the coarsest level; so CG may use it (tests).  pyamg's default
  symmetric sweep on both sides does twice the smoothing work for about 10 % fewer
  CG iterations on the campaign's systems (V-cycle 20 against 13 ms).
* The finest level smooths and forms its residual with the matrix being solved
  (``fine``), not with the one the hierarchy was built from.  The hierarchy is
  rebuilt every few steps (:class:`.ppe.PressureSolver`); in between, the
  particles have moved and the PPE matrix with them.  Only the transfer
  operators and the coarse levels need be old: in the developed dx = 0.005
  cylinder flow this takes 15.5 instead of 20.4 CG iterations per step (two
  solves, 40 steps from the same state) and 15-27 % less PPE time.

Why CG may still use the cycle (symmetric positive definite for any symmetric
positive definite A): with M = D + L the forward Gauss-Seidel matrix and
C = P A_c^+ P^T the coarse-grid correction (A_c symmetric positive
semi-definite, whether or not it equals P^T A P), one V-cycle applies

    B = M^-T (M + M^T - A) M^-1 + X C X^T,   X = I - M^-T A,

and M + M^T - A = D, the positive diagonal, so the first term is positive
definite and the second positive semi-definite (tests).
"""
from __future__ import annotations

import functools

import numpy as np
import scipy.linalg
from numba import njit, prange, types
from numba.typed import List
from scipy.sparse.linalg import LinearOperator

#: sparse products with at least this many rows run on numba's threads (the same
#: result either way: each row is one thread's sum)
PARALLEL_ROWS = 8000

_INDEX = types.uint32[::1]
_VALUES = types.float64[::1]


def unsigned32(index):
    """A CSR index array as uint32 (a view when it is int32), so that numba's loops
    skip the negative-index wrap (see the module doc)."""
    index = np.ascontiguousarray(index)
    if index.dtype == np.int32 or index.dtype == np.uint32:
        return index.view(np.uint32)
    if index.size and (index.min() < 0 or index.max() > np.iinfo(np.uint32).max):
        raise ValueError("CSR index out of the uint32 range")
    return index.astype(np.uint32)


def csr_arrays(a):
    """(indptr, indices, data) of the CSR matrix ``a`` for the compiled loops."""
    a = a.tocsr()
    return unsigned32(a.indptr), unsigned32(a.indices), \
        np.ascontiguousarray(a.data, dtype=np.float64)


@njit(cache=True, inline="always")
def _row_product(indptr, indices, data, v, i):
    s = 0.0
    for k in range(indptr[i], indptr[i + 1]):
        s += data[k] * v[indices[k]]
    return s


@njit(cache=True)
def _product_serial(indptr, indices, data, v, out):
    for i in range(out.size):
        out[i] = _row_product(indptr, indices, data, v, i)


@njit(cache=True, parallel=True)
def _product_parallel(indptr, indices, data, v, out):
    for i in prange(out.size):
        out[i] = _row_product(indptr, indices, data, v, i)


@njit(cache=True)
def product(indptr, indices, data, v, out):
    """out = A v for A in CSR arrays."""
    if out.size >= PARALLEL_ROWS:
        _product_parallel(indptr, indices, data, v, out)
    else:
        _product_serial(indptr, indices, data, v, out)


@njit(cache=True)
def gauss_seidel(indptr, indices, data, inv_diag, x, b, forward):
    """One Gauss-Seidel sweep in place, rows in order (``forward``) or reversed."""
    n = x.size
    for t in range(n):
        i = t if forward else n - 1 - t
        s = b[i]
        for k in range(indptr[i], indptr[i + 1]):
            s -= data[k] * x[indices[k]]
        x[i] += s * inv_diag[i]


@njit(cache=True)
def v_cycle(f_ptr, f_idx, f_val, f_inv, levels, b, z):
    """z = B b: one V-cycle from a zero guess, the finest level's matrix given as
    (f_ptr, f_idx, f_val) with its inverse diagonal f_inv; ``levels``: the tuple
    of :meth:`Hierarchy.arrays`."""
    a_ptr, a_idx, a_val, a_inv, r_ptr, r_idx, r_val, p_ptr, p_idx, p_val, \
        rhs, sol, res, coarse = levels
    top = len(r_ptr)                     # levels above the coarsest
    rhs[0][:] = b
    for lvl in range(top):
        ip, ii, vv, inv = (f_ptr, f_idx, f_val, f_inv) if lvl == 0 else \
            (a_ptr[lvl], a_idx[lvl], a_val[lvl], a_inv[lvl])
        x, bl, r = sol[lvl], rhs[lvl], res[lvl]
        x[:] = 0.0
        gauss_seidel(ip, ii, vv, inv, x, bl, True)
        product(ip, ii, vv, x, r)
        for i in range(r.size):
            r[i] = bl[i] - r[i]
        product(r_ptr[lvl], r_idx[lvl], r_val[lvl], r, rhs[lvl + 1])
    bc, xc = rhs[top], sol[top]
    for i in range(xc.size):             # the coarsest level: pyamg's pseudo-inverse
        s = 0.0
        for j in range(bc.size):
            s += coarse[i, j] * bc[j]
        xc[i] = s
    for lvl in range(top - 1, -1, -1):
        ip, ii, vv, inv = (f_ptr, f_idx, f_val, f_inv) if lvl == 0 else \
            (a_ptr[lvl], a_idx[lvl], a_val[lvl], a_inv[lvl])
        x, r = sol[lvl], res[lvl]
        product(p_ptr[lvl], p_idx[lvl], p_val[lvl], sol[lvl + 1], r)
        for i in range(x.size):
            x[i] += r[i]
        gauss_seidel(ip, ii, vv, inv, x, rhs[lvl], False)
    z[:] = sol[0]


def _empty_lists():
    """A :class:`Hierarchy`'s typed lists, empty: the level matrices (indptr,
    indices, data, inverse diagonal), the restrictions and the prolongations
    (indptr, indices, data each), the work vectors (rhs, solution, residual)."""
    kinds = (_INDEX, _INDEX, _VALUES, _VALUES) + (_INDEX, _INDEX, _VALUES) * 2 + (_VALUES,) * 3
    return [List.empty_list(t) for t in kinds]


@functools.cache
def no_levels():
    """The ``levels`` tuple of no hierarchy (no transfer operators), typed as a
    :class:`Hierarchy`'s: :mod:`.pcg` passes it for the Jacobi preconditioner, so
    that one compiled CG serves both."""
    return (*_empty_lists(), np.zeros((0, 0)))


class Hierarchy:
    """A pyamg ``MultilevelSolver``'s levels as arrays for :func:`v_cycle`: the
    matrices (below the finest), restrictions, prolongations and inverse
    diagonals as unsigned CSR arrays, a work vector per level, and the coarsest
    level's pseudo-inverse (pyamg's default coarse solver, computed here once)."""

    def __init__(self, ml):
        lv = ml.levels
        if len(lv) < 2:
            raise ValueError("the hierarchy has a single level; the V-cycle needs two")
        self.size = lv[0].A.shape[0]
        every = _empty_lists()
        matrices, transfer, work = every[:4], every[4:10], every[10:]
        for lvl, level in enumerate(lv):
            n = level.A.shape[0]
            for w in work:
                w.append(np.zeros(n))
            if lvl == len(lv) - 1:
                break
            if lvl:
                matrix = (*csr_arrays(level.A), 1.0 / level.A.diagonal())
            else:   # the finest level smooths with the matrix being solved (v_cycle's f_*)
                matrix = (np.zeros(1, np.uint32), np.zeros(0, np.uint32), np.zeros(0),
                          np.zeros(0))
            for target, arr in zip(matrices, matrix):
                target.append(arr)
            for k, arr in enumerate(csr_arrays(level.R) + csr_arrays(level.P)):
                transfer[k].append(arr)
        coarse = np.ascontiguousarray(scipy.linalg.pinv(lv[-1].A.toarray()))
        self._arrays = (*every, coarse)

    def arrays(self):
        """The tuple :func:`v_cycle` takes as ``levels``."""
        return self._arrays


class VCycle(LinearOperator):
    """One V-cycle of ``ml`` (a pyamg ``MultilevelSolver``) from a zero guess, as a
    preconditioner for scipy's Krylov solvers; ``fine``: the matrix on the finest
    level (default: the one ``ml`` was built from; see the module doc).  The
    pressure solver does not go through this operator (:mod:`.pcg` calls
    :func:`v_cycle` inside its compiled CG); it is the cycle for scipy's solvers
    and for the tests."""

    def __init__(self, ml, fine=None):
        self.hierarchy = Hierarchy(ml)
        self.fine = ml.levels[0].A if fine is None else fine
        if self.fine.shape != ml.levels[0].A.shape:
            raise ValueError(f"fine-level matrix {self.fine.shape} does not match the "
                             f"hierarchy's {ml.levels[0].A.shape}")
        self._fine = csr_arrays(self.fine)
        self._inv = 1.0 / self.fine.diagonal()
        super().__init__(dtype=np.float64, shape=self.fine.shape)

    def _matvec(self, b):
        shape = np.shape(b)
        b = np.ascontiguousarray(np.ravel(b), dtype=np.float64)
        z = np.empty_like(b)
        v_cycle(*self._fine, self._inv, self.hierarchy.arrays(), b, z)
        return z.reshape(shape)

    def _rmatvec(self, b):
        return self._matvec(b)  # symmetric (see the module doc)
