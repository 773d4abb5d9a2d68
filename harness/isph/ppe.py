"""The pressure Poisson equation: Eq. 13 (consistent signs) with the Laplacian of Eq. 14.

Eq. 14 with constant density is (1/rho) times the VISC-01 sum, so the
matrix row of fluid particle i is  sum_j c_ij (P_i - P_j)  with
c_ij = 2 w_ij, w_ij the registry's :func:`harness.operators.pair_weight`
(negative).  We solve A P = -b with A = -L (symmetric positive definite on
a uniform-volume particle set), wall pressures (Adami extrapolation of the
previous iterate) moved to the right-hand side.

Source (Eq. 13 audited): projecting u_{n+1} = u* - dt grad P / rho onto
div u_{n+1} = 0 gives lap P = rho div u* / dt, and density invariance with
the true continuity equation D rho / Dt = -rho div u gives
lap P = (rho_0 - rho*) / dt^2.  The mixed source is therefore

    lap P = alpha (rho_0 - rho*) / dt^2 + (1 - alpha) rho div u* / dt.

Eq. 13 prints (alpha - 1) for the second weight (and the text writes the
continuity equation as D rho/Dt = +rho div u); with alpha = 0.01 that sign
drives the divergence up instead of down:
``tests/test_isph.py::test_projection_reduces_divergence`` shows both.

Null space: with Adami's walls the wall coupling makes A non-singular.  In a
fully periodic box, and with the walls solved in the PPE (:func:`wall_rows`),
A 1 = 0: the source is made compatible (its sum spread over the fluid rows), a
diagonal shift of 1e-10 times the mean diagonal keeps the AMG set-up regular,
CG runs on the range of A (preconditioner projected off the constant), and the
solution is the zero-mean pressure (:meth:`PressureSolver.solve`).
"""
from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
from numba import njit, prange
from scipy.sparse.linalg import LinearOperator, cg

from ..operators import _kernel_weight, _r2, divergence_pair, pair_f, pair_weight, regularised
from .multigrid import Hierarchy
from .pcg import amg_cg, jacobi_cg
from .walls import wall_fluid_pair


@njit(parallel=True, cache=True)
def _count(is_wall, known, rows, indptr, indices, counts, wall_counts):
    for t in prange(rows.size):
        i = rows[t]
        c = 1
        cw = 0
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if is_wall[i] and is_wall[j]:
                continue      # a wall row couples to the fluid only
            if known[j]:
                cw += 1
            else:
                c += 1
        counts[t] = c
        wall_counts[t] = cw


@njit(parallel=True, cache=True)
def _fill(pos, vol, is_wall, known, unknown, rows, kc, eta2, indptr, indices, per,
          rowptr, data, cols, wall_rowptr, wall_data, wall_cols, velocity, sums):
    """The rows of Eq. 14's matrix; with ``sums`` of one row per particle (else
    empty), also Eq. 13's two source sums at the fluid rows from the same pairs:
    Eq. 4's divergence of ``velocity`` into sums[i, 0] and Eq. 1's sum of f = 1 into
    sums[i, 1] (the pair terms of :func:`harness.operators.divergence` and
    :func:`harness.operators.interpolate`)."""
    three = pos.shape[1] == 3
    with_sums = sums.shape[0] > 0
    for t in prange(rows.size):
        i = rows[t]
        k = rowptr[t] + 1
        kw = wall_rowptr[t]
        diag = 0.0
        source_row = with_sums and not is_wall[i]
        div = 0.0
        dens = _kernel_weight(kc, vol[i], 0.0) if source_row else 0.0
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if is_wall[i] and is_wall[j]:
                continue
            if source_row:
                term, r2, f = divergence_pair(pos, velocity, vol, kc, i, j, per, three)
                div += term
                dens += _kernel_weight(kc, vol[j], math.sqrt(r2))
            else:
                r2 = _r2(pos, i, j, per, three)
                f = pair_f(kc, r2, vol[j])
            # 2 pair_weight(kc, r2, vol[j], eta2), from its two factors
            c = 2.0 * regularised(f, r2, eta2)
            diag -= c
            if known[j]:
                wall_data[kw] = c
                wall_cols[kw] = j
                kw += 1
            else:
                data[k] = c
                cols[k] = unknown[j]
                k += 1
        data[rowptr[t]] = diag
        cols[rowptr[t]] = t
        if source_row:
            sums[i, 0] = -div
            sums[i, 1] = dens


@njit(parallel=True, cache=True)
def _wall_rows(pos, vol, is_wall, rho, gvec, kc, eta2, indptr, indices, per, weight, rhs):
    """For every wall particle w: weight = sum_f C_wf over its fluid neighbours and
    rhs = rho sum_f C_wf g . (r_w - r_f), with C_wf = -2 w_wf > 0 the PPE's pair
    weight (zero for other particles)."""
    for i in prange(pos.shape[0]):
        weight[i] = 0.0
        rhs[i] = 0.0
        if not is_wall[i]:
            continue
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if is_wall[j]:
                continue
            r2, gr = wall_fluid_pair(pos, i, j, gvec, per)
            c = -2.0 * pair_weight(kc, r2, vol[j], eta2)
            weight[i] += c
            rhs[i] += rho * c * gr


def wall_rows(pos, vol, is_wall, rho, gvec, kc, eta2, nb, per):
    """The walls the PPE solves for and the right-hand sides of their rows.

    A wall particle w with fluid within its kernel support gets the row
    sum_f C_wf (P_w - P_f) = rho sum_f C_wf g . (r_w - r_f): Adami's wall pressure
    (Adami, Hu & Adams 2012, Eq. 27, fixed walls) as a condition instead of an
    extrapolation, weighted with the PPE's own pair weights C_wf = -2 w_wf
    instead of W_wf.  Any positive weights make it exact for a hydrostatic
    pressure; these make the joint matrix symmetric, C_wf being the fluid row's
    coefficient of P_w too (equal volumes).  Returns (coupled, rhs): the bool mask
    of the walls with fluid within their kernel support and the rhs per particle.
    """
    n = len(pos)
    weight, rhs = np.empty(n), np.empty(n)
    _wall_rows(pos, vol, is_wall, float(rho), np.ascontiguousarray(gvec, dtype=float), kc,
               eta2, nb.loop_indptr, nb.loop_indices, per, weight, rhs)
    return is_wall & (weight > 0.0), rhs


def assemble(pos, vol, is_wall, kc, eta2, nb, per, solved=None, velocity=None):
    """A (unknowns x unknowns, CSR), the coupling W to the known pressures
    (unknowns x all particles, CSR, known columns only) and the unknowns' indices;
    with ``velocity``, also (div u, sum_j V_j W_ij) at the fluid particles (NaN at
    the walls) from the same pass over the pairs: Eq. 4 and Eq. 1 of f = 1, the
    source terms of Eq. 13 at these positions (the solver's step and its reference
    density take them from here).

    The unknowns are the fluid particles, then the walls in ``solved`` (a bool
    mask; default none).  A fluid row is Eq. 14's Laplacian; a solved wall's row
    couples to its fluid neighbours only, and a solved wall with none within the
    kernel support this step gets the decoupled row (mean fluid diagonal) P_w = 0:
    the set of unknowns stays the same from step to step as the fluid moves in and
    out of the walls' support, so an AMG hierarchy built on an earlier step still
    numbers the same particles.  With
    the right-hand side -b + wall_term(W, P) (b the fluid rows' source of
    :func:`source`, the solved walls' rows those of :func:`wall_rows`),
    A P_u = rhs reproduces L_i(P) = b_i for the known wall pressures held in P.
    """
    fluid = np.flatnonzero(~is_wall).astype(np.int64)
    if solved is None:
        rows, known = fluid, is_wall
    else:
        rows = np.concatenate([fluid, np.flatnonzero(solved)]).astype(np.int64)
        known = is_wall & ~solved
    unknown = np.full(len(pos), -1, dtype=np.int64)
    unknown[rows] = np.arange(rows.size)
    counts = np.empty(rows.size, dtype=np.int64)
    wall_counts = np.empty(rows.size, dtype=np.int64)
    _count(is_wall, known, rows, nb.loop_indptr, nb.loop_indices, counts, wall_counts)
    rowptr = np.zeros(rows.size + 1, dtype=np.int64)
    np.cumsum(counts, out=rowptr[1:])
    wall_rowptr = np.zeros(rows.size + 1, dtype=np.int64)
    np.cumsum(wall_counts, out=wall_rowptr[1:])
    # scipy keeps 32-bit indices where they fit, and would copy 64-bit ones into them
    largest = max(int(rowptr[-1]), int(wall_rowptr[-1]), len(pos))
    index = np.int32 if largest < np.iinfo(np.int32).max else np.int64
    rowptr, wall_rowptr = rowptr.astype(index), wall_rowptr.astype(index)
    data = np.empty(rowptr[-1])
    cols = np.empty(rowptr[-1], dtype=index)
    wall_data = np.empty(wall_rowptr[-1])
    wall_cols = np.empty(wall_rowptr[-1], dtype=index)
    if velocity is None:
        vel, sums = np.zeros((0, pos.shape[1])), np.zeros((0, 2))
    else:
        vel = np.ascontiguousarray(velocity, dtype=np.float64)
        if vel.shape != pos.shape:
            raise ValueError(f"velocity must have the shape of pos {pos.shape}, got {vel.shape}")
        sums = np.full((len(pos), 2), np.nan)
    _fill(pos, vol, is_wall, known, unknown, rows, kc, eta2, nb.loop_indptr, nb.loop_indices, per,
          rowptr, data, cols, wall_rowptr, wall_data, wall_cols, vel, sums)
    if solved is not None:
        diag = data[rowptr[:-1]]
        lone = diag == 0.0
        if lone.any():
            # a lone row's off-diagonal entries (skin pairs) are zero too
            data[rowptr[:-1][lone]] = diag[:fluid.size].mean()
    a = sp.csr_matrix((data, cols, rowptr), shape=(rows.size, rows.size))
    coupling = sp.csr_matrix((wall_data, wall_cols, wall_rowptr), shape=(rows.size, len(pos)))
    # the neighbour lists carry a skin beyond the kernel support, whose pairs have
    # c_ij = 0 exactly: 14 % of the entries in the developed dx = 0.005 cylinder flow.
    # Dropped, they no longer cost a pass in every smoothing sweep and sparse product.
    # Ruge-Stueben (classical interpolation, measured before direct became the
    # default) builds the same hierarchy (solutions equal to 2e-16 relative, 8-12 %
    # less PPE time); smoothed aggregation's strength test (theta = 0) counted stored
    # zeros as connections, so its aggregates change and its solutions move within
    # the CG tolerance
    a.eliminate_zeros()
    coupling.eliminate_zeros()
    if velocity is None:
        return a, coupling, rows
    return a, coupling, rows, sums[:, 0].copy(), sums[:, 1].copy()


def wall_term(coupling, pressure):
    """The wall pressures' part of the PPE right-hand side: -sum_w c_iw P_w."""
    return -(coupling @ pressure)


def source(rho, alpha, dt, density_ratio, div_u):
    """Right-hand side of Eq. 13 with the consistent sign (see module doc)."""
    return alpha * rho * (1.0 - density_ratio) / dt**2 + (1.0 - alpha) * rho * div_u / dt


def source_printed(rho, alpha, dt, density_ratio, div_u):
    """Eq. 13 exactly as printed, (alpha - 1) on the divergence term: tests only."""
    return alpha * rho * (1.0 - density_ratio) / dt**2 + (alpha - 1.0) * rho * div_u / dt


#: systems smaller than this use Jacobi-preconditioned CG: more iterations, but
#: each is a bare sparse product, cheaper than pyamg's Python-level V-cycle.
#: Measured per cavity step (set-up every 10 steps included), Jacobi against
#: Ruge-Stueben: 2.4 / 4.6 ms at 400 unknowns, 4.5 / 4.9 at 900, 7.8 / 7.9 at
#: 1600, 20 / 13 at 3600, 42 / 22 at 6400 (smoothed aggregation, the earlier
#: choice, lost to Jacobi up to about 8000).  Those Jacobi times are scipy's cg;
#: the compiled loop (:func:`.pcg.jacobi_cg`, since 2026-12-19) is faster, so the
#: crossover may now lie higher: not re-measured, and kept at 2000 so that the
#: AMG-solved systems of the committed records stay on the AMG path.
AMG_MIN = 2000


#: the AMG hierarchies :class:`PressureSolver` can build.  Measured on one 40k
#: cavity system (rtol 1e-8, one BLAS thread, the second core busy): Ruge-Stueben
#: 6 CG iterations, solve 104 ms, set-up 159 ms; smoothed aggregation 12
#: iterations, 201 ms, 228 ms.  The Eq. 14 matrix is an M-matrix-like
#: Laplacian with a strong diagonal, the case classical AMG was made for.
#: "ruge_stuben_direct" (the default since 2026-12-22) is the same Ruge-Stueben
#: coarsening with direct instead of classical interpolation (Ruge & Stueben 1987;
#: pyamg's ``interpolation="direct"``): on 30 systems captured from the 40k lattice
#: cavity and 30 from the developed n = 200 cylinder flow (docs/speed.md), set-up
#: 43 against 78 ms and 36 against 73 ms, CG iterations 5.70 against 5.80 and 7.73
#: against 7.53, the same levels and operator complexity.  "ruge_stuben" (classical
#: interpolation) is the hierarchy of every record before 2026-12-22.
AMG_METHODS = ("ruge_stuben_direct", "ruge_stuben", "smoothed_aggregation")

#: how a hierarchy is applied as the CG preconditioner: "forward_backward", one
#: forward Gauss-Seidel sweep before the coarse-grid correction and one backward
#: after (:mod:`.multigrid`; since 2026-12-17 its finest level smooths with
#: the matrix being solved, not the one the hierarchy was built from, between
#: rebuilds; since 2026-12-25 the cycle and CG are compiled, :mod:`.pcg`);
#: "pyamg_symmetric", pyamg's own
#: ``aspreconditioner`` with a symmetric sweep on each side, the cycle of every
#: record before 2026-12-15.  Measured on 24 systems captured from the dx = 0.005
#: cylinder campaign (docs/speed.md).
PPE_CYCLES = ("forward_backward", "pyamg_symmetric")


def _amg_hierarchy(a, method):
    import pyamg

    if method == "ruge_stuben_direct":
        return pyamg.ruge_stuben_solver(a, interpolation="direct")
    if method == "ruge_stuben":
        return pyamg.ruge_stuben_solver(a)
    return pyamg.smoothed_aggregation_solver(a, symmetry="symmetric")


def _off_null(precond, null):
    """The preconditioner followed by the projection off the null vector (1 on
    ``null``): P M with P = I - e e^T / |e|^2.  CG hands it residuals orthogonal
    to e (its start is projected), on which P M equals P M P, symmetric positive
    definite there.

    The shifted matrix's near-null mode has the eigenvalue 1e-10 d; the source has
    no part in it, but M r has, and CG then spends iterations resolving a mode the
    solution is projected off anyway.  On PPE systems captured from the Re = 100
    cavity with solved walls (n = 50): 21-23 iterations without the projection,
    12-14 with it, the same as CG on the unshifted singular matrix."""
    def apply(r):
        z = np.asarray(precond @ r, dtype=float).ravel()
        z[null] -= z[null].mean()
        return z

    return LinearOperator(precond.shape, matvec=apply, rmatvec=apply, dtype=float)


def compatible_system(a, rhs, null, absorb=None):
    """(A + 1e-10 mean(diag A) I, rhs made compatible) for a singular PPE, as
    :meth:`PressureSolver.solve` solves it: the sum of ``rhs`` over the ``null``
    rows (a bool mask) is taken off evenly on the rows of ``absorb`` within them
    (default all of them), and the diagonal shift keeps the AMG set-up regular."""
    spread = null if absorb is None else null & np.asarray(absorb, dtype=bool)
    if not spread.any():
        raise ValueError("absorb selects none of the null rows")
    rhs = np.array(rhs, dtype=float)
    rhs[spread] -= rhs[null].sum() / np.count_nonzero(spread)
    return a + sp.identity(a.shape[0], format="csr") * (1e-10 * a.diagonal().mean()), rhs


class PressureSolver:
    """CG preconditioned by one V-cycle of a pyamg hierarchy (``amg``: one of
    :data:`AMG_METHODS`, rebuilt every few steps; ``cycle``: one of
    :data:`PPE_CYCLES`; "forward_backward" compiled, :func:`.pcg.amg_cg`), or by
    the diagonal (Jacobi, compiled: :func:`.pcg.jacobi_cg`) below AMG_MIN
    unknowns."""

    def __init__(self, rtol=1e-8, maxiter=2000, rebuild_every=10, amg="ruge_stuben_direct",
                 cycle="forward_backward"):
        if amg not in AMG_METHODS:
            raise ValueError(f"unknown AMG method {amg!r}; known: {', '.join(AMG_METHODS)}")
        if cycle not in PPE_CYCLES:
            raise ValueError(f"unknown PPE cycle {cycle!r}; known: {', '.join(PPE_CYCLES)}")
        self.cycle = cycle
        self.rtol = rtol
        self.maxiter = maxiter
        self.rebuild_every = rebuild_every
        self.amg = amg
        self.reset()
        self.last_iterations = 0
        self.last_residual = 0.0
        self.last_reason = ""

    def reset(self):
        """Forget the hierarchy: the next solve builds one (after a renumbering)."""
        self._ml = None
        self._hierarchy = None
        self._size = None

    def solve(self, a, rhs, x0, step, singular=False, same_matrix=False, absorb=None):
        """CG for a x = rhs from x0; ``same_matrix``: ``a`` is the matrix of the
        last call (another right-hand side), so its hierarchy is kept.

        ``singular``: True when a 1 = 0, or a bool mask of the unknowns on which the
        null vector is 1 (0 elsewhere, rows decoupled from them).  The right-hand
        side is then made compatible (zero sum on the null rows) by spreading its
        sum evenly over the rows in ``absorb`` (a bool mask within the null rows;
        default all of them), CG runs on the range of ``a`` (:func:`_off_null`, and
        from the projected initial residual, so that round-off along the null
        vector cannot stall it), and the solution has zero mean on the null rows.
        ``absorb``: the solved walls' rows are Neumann conditions whose weights
        sum_f C_wf can be tiny for a wall at the edge of the fluid's support; a
        share of the fluid's incompatible source there set such a wall's pressure
        to 1.7e3 in a cavity whose pressures lie within +-1.5 (n = 50, step 7)."""
        self.last_reason = ""
        diagonal = a.diagonal()
        empty = int((diagonal <= 0).sum())
        if empty:
            # a fluid particle that lost every neighbour: the system is singular
            self.last_iterations, self.last_residual = 0, float("nan")
            self.last_reason = f"{empty} fluid particle(s) without neighbours"
            return np.asarray(x0, dtype=float), False
        null = None
        if isinstance(singular, np.ndarray):
            null = singular.astype(bool)
        elif singular:
            null = np.ones(a.shape[0], dtype=bool)
        if null is not None:
            a, rhs = compatible_system(a, rhs, null, absorb)
            diagonal = a.diagonal()
        small = a.shape[0] < AMG_MIN
        if not small and (self._ml is None or self._size != a.shape[0]
                          or (step % self.rebuild_every == 0 and not same_matrix)):
            self._ml = _amg_hierarchy(a, self.amg)
            self._size = a.shape[0]
            self._hierarchy = (Hierarchy(self._ml) if self.cycle == "forward_backward"
                               else None)
        norm_b = np.linalg.norm(rhs)
        if norm_b == 0.0:
            self.last_iterations, self.last_residual = 0, 0.0
            return np.zeros_like(rhs), True
        if small:
            def krylov(b, x_start, rtol, atol, null):
                return jacobi_cg(a, b, x_start, rtol=rtol, atol=atol,
                                 maxiter=self.maxiter, null=null)
        elif self._hierarchy is not None:
            def krylov(b, x_start, rtol, atol, null):
                return amg_cg(a, b, self._hierarchy, x_start, rtol=rtol, atol=atol,
                              maxiter=self.maxiter, null=null, diagonal=diagonal)
        else:                                  # "pyamg_symmetric"
            precond = self._ml.aspreconditioner(cycle="V")

            def krylov(b, x_start, rtol, atol, null):
                iters = [0]

                def count(_):
                    iters[0] += 1

                m = precond if null is None else _off_null(precond, null)
                x, info = cg(a, b, x0=x_start, rtol=rtol, atol=atol, maxiter=self.maxiter,
                             M=m, callback=count)
                return x, info, iters[0]

        if null is None:
            x, info, self.last_iterations = krylov(rhs, x0, self.rtol, 0.0, None)
        else:
            # the correction from x0, with the same stopping test |rhs - a x| <= rtol |rhs|
            x = np.array(x0, dtype=float)
            r0 = rhs - a @ x
            r0[null] -= r0[null].mean()
            dx, info, self.last_iterations = krylov(r0, None, 0.0, self.rtol * norm_b, null)
            x += dx
            x[null] -= x[null].mean()
        self.last_residual = float(np.linalg.norm(rhs - a @ x) / norm_b)
        return x, info == 0
