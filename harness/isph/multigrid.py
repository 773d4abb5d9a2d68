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

import numpy as np
from pyamg.relaxation.relaxation import gauss_seidel
from scipy.sparse.linalg import LinearOperator


class VCycle(LinearOperator):
    """One V-cycle of ``ml`` (a pyamg ``MultilevelSolver``) from a zero guess, as a
    preconditioner for scipy's Krylov solvers; ``fine``: the matrix on the finest
    level (default: the one ``ml`` was built from; see the module doc)."""

    def __init__(self, ml, fine=None):
        self.levels = ml.levels
        self.coarse_solver = ml.coarse_solver
        self.fine = ml.levels[0].A if fine is None else fine
        if self.fine.shape != ml.levels[0].A.shape:
            raise ValueError(f"fine-level matrix {self.fine.shape} does not match the "
                             f"hierarchy's {ml.levels[0].A.shape}")
        super().__init__(dtype=self.fine.dtype, shape=self.fine.shape)

    def _matvec(self, b):
        return self._cycle(0, np.ravel(b)).reshape(np.shape(b))

    def _rmatvec(self, b):
        return self._matvec(b)  # symmetric (see the module doc)

    def _cycle(self, lvl, b):
        level = self.levels[lvl]
        if lvl == len(self.levels) - 1:
            return np.asarray(self.coarse_solver(level.A, b)).ravel()
        a = self.fine if lvl == 0 else level.A
        x = np.zeros_like(b)
        gauss_seidel(a, x, b, iterations=1, sweep="forward")
        coarse = self._cycle(lvl + 1, level.R @ (b - a @ x))
        x += level.P @ coarse
        gauss_seidel(a, x, b, iterations=1, sweep="backward")
        return x
