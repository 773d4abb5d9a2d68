"""The PPE preconditioner's V-cycle, on a pyamg hierarchy.

pyamg builds the hierarchy (Ruge-Stueben or smoothed aggregation) and does the
smoothing (its compiled Gauss-Seidel); this module only walks the levels.  Two
reasons not to use ``MultilevelSolver.aspreconditioner``:

* pyamg applies a preconditioner as ``solve(b, maxiter=1)``, which forms the
  fine-level residual b - A x twice more per application for its stopping test
  (an initial one at x = 0 and a final one), each a sparse product over the
  largest matrix.  Measured on a 32k-unknown system captured from the dx = 0.005
  cylinder campaign: 1.9 ms each, in a V-cycle of 13 ms.
* The smoothing is one forward Gauss-Seidel sweep before the coarse-grid
  correction and one backward sweep after it.  That cycle is a symmetric
  operator when A is symmetric, R = P^T and the coarsest solve is symmetric
  (pyamg's default, the pseudo-inverse), and positive definite since Gauss-Seidel
  converges on a symmetric positive definite A and the pseudo-inverse is positive
  semi-definite on the coarsest level; so CG may use it (tests).  pyamg's default
  symmetric sweep on both sides does twice the smoothing work for about 10 % fewer
  CG iterations on the campaign's systems (V-cycle 20 against 13 ms).
"""
from __future__ import annotations

import numpy as np
from pyamg.relaxation.relaxation import gauss_seidel
from scipy.sparse.linalg import LinearOperator


class VCycle(LinearOperator):
    """One V-cycle of ``ml`` (a pyamg ``MultilevelSolver``) from a zero guess, as a
    preconditioner for scipy's Krylov solvers."""

    def __init__(self, ml):
        self.levels = ml.levels
        self.coarse_solver = ml.coarse_solver
        a = ml.levels[0].A
        super().__init__(dtype=a.dtype, shape=a.shape)

    def _matvec(self, b):
        return self._cycle(0, np.ravel(b)).reshape(np.shape(b))

    def _rmatvec(self, b):
        return self._matvec(b)  # symmetric (see the module doc)

    def _cycle(self, lvl, b):
        level = self.levels[lvl]
        if lvl == len(self.levels) - 1:
            return np.asarray(self.coarse_solver(level.A, b)).ravel()
        x = np.zeros_like(b)
        gauss_seidel(level.A, x, b, iterations=1, sweep="forward")
        coarse = self._cycle(lvl + 1, level.R @ (b - level.A @ x))
        x += level.P @ coarse
        gauss_seidel(level.A, x, b, iterations=1, sweep="backward")
        return x
