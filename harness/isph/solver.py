"""The two-step projection ISPH solver of Section 2 (Eqs. 7-14).

One step, from (r_n, u_n, p_n):

1. neighbours at r_n; wall ghost velocities (Adami 2012, or at mirror points,
   ``wall_ghost``); viscous term
   lap u by the configured registry model (targets: fluid);
2. prediction (Eqs. 7-9): u* = u_n + dt (nu lap u + g), r* = r_n + dt u*;
3. neighbours at r*; wall pressures extrapolated from the last pressure;
   density ratio rho*/rho_0 (Eq. 1 summation over the reference density of
   t = 0) and div u* (Eq. 4, or the corrected divergence; walls at their
   predicted velocity u_w + dt g, or at u_w, ``wall_prediction``); the density
   and Eq. 4's divergence come from the pass over the pairs that fills the PPE
   matrix (:func:`.ppe.assemble`);
4. PPE (Eqs. 13-14, consistent signs, see :mod:`.ppe`) for the fluid
   pressure; wall pressures updated from it (with ``wall_pressure_sweeps``,
   that many more solves, each with the wall pressures of the last);
5. correction (Eqs. 10-11): u_{n+1} = u* - dt grad p / rho at r*
   (``pressure_theta`` < 1: u* holds -(1 - theta) dt grad p_n / rho, the solve is
   for theta p_{n+1}; see :class:`.config.SolverConfig`);
6. position update (Eq. 12): r_{n+1} = r_n + dt (u_n + u_{n+1}) / 2;
7. shifting (Lind et al. 2012) at r_{n+1}, if enabled;
8. every ``reorder_every`` steps, the fluid particles renumbered in cell order
   (:meth:`Solver.reorder`).

Neighbour lists carry a skin (at least ``skin`` dx beyond the support) so the
list built for shifting serves the next step's viscous term; the shift is
clipped below half of ``skin``, so no pair can be missed.  The list built at r*
serves r_{n+1} as well while r_{n+1} - r* (second order in dt) and the shift
together stay within half the list's skin (:meth:`Solver._r_star_list_holds`): one
neighbour search per step instead of two.  The skin of the next search is sized
from the last step's r_{n+1} - r* (:meth:`Solver._next_skin`), so that in a developed
flow, where that move outgrows ``skin``'s room, the r* list still serves; results do
not depend on the skin beyond the order of sums (every operator, and the
second-order carry's band next to walls, counts only pairs within the support).
Each step checks at its end that the list it carries still holds (a constraint's
reflection can move a particle further than the shift) and searches anew if not.

A run stops with :class:`SolverDiverged` (reason and step) on NaN,
|u| > 10 u_ref, a fluid particle leaving the domain, or a PPE that does not
converge.  Checkpoints are written atomically every ``checkpoint_every``
steps; :meth:`Solver.resume` continues from the last one.
"""
from __future__ import annotations

import functools
import math
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from .. import operators
from ..kernels import kernel_constants, kernel_id, support_radius
from ..neighbours import MIN_PERIOD_RADII, find_neighbours
from . import arrays, mirror, ppe, shifting, walls
from .config import SolverConfig
from .state import FlowState

#: below this many particles a step runs on one numba thread: the parallel
#: regions are then so short that waking a second thread costs more than it
#: saves, and on a shared machine a descheduled thread stalls every region
PARALLEL_MIN = 20000

SERIES = ("t", "kinetic_energy", "max_div", "density_error", "ppe_iterations",
          "ppe_residual", "max_speed", "reflections", "shift_clipped")


@functools.lru_cache(maxsize=1)
def _blas_controller():
    """threadpoolctl's view of the loaded BLAS libraries (found once per process)."""
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


class SolverDiverged(RuntimeError):
    """The run blew up; ``reason`` and ``step`` say how and when."""

    def __init__(self, reason: str, step: int, t: float):
        super().__init__(f"diverged at step {step} (t = {t:.6g}): {reason}")
        self.reason = reason
        self.step = step
        self.t = t


class Solver:
    """Advance a :class:`FlowState` with a :class:`SolverConfig`.

    ``domain``: (lo, hi) arrays; a fluid particle outside [lo - 2h, hi + 2h]
    on a non-periodic axis counts as a blow-up.  ``wall_geometry``: the walls
    (:class:`.mirror.BoxWalls`, :class:`.mirror.CircleWall`), needed with
    ``wall_ghost = "mirror"``.
    """

    def __init__(self, config: SolverConfig, state: FlowState, *, domain=None,
                 checkpoint: str | Path | None = None, checkpoint_every: int = 0,
                 series_every: int = 1, constraint=None, wall_geometry=None,
                 observer=None):
        self.cfg = config
        self.state = state
        d = state.pos.shape[1]
        self.dim = d
        self.h = config.h
        self.kid = kernel_id(config.kernel)
        self.kc = kernel_constants(self.kid, self.h, d)
        self.support = support_radius(config.kernel, self.h)
        self.radius = self.support + config.skin * config.dx
        self.volume = np.full(len(state.pos), config.dx**d)
        self.gvec = np.zeros(d)
        self.gvec[:len(config.gravity)] = config.gravity
        self.per = np.zeros(d)
        if config.period:
            self.per[:] = config.period
        self.periodic = self.per.any()
        self.domain = domain
        #: optional kinematic no-penetration safeguard: constraint(pos, vel, fluid)
        #: modifies positions/velocities in place and returns how many it moved
        self.constraint = constraint
        #: optional diagnostic observer(stage, pos, velocity, fluid), called at the
        #: stages of harness.isph.budget.STAGES in every step with the step's own
        #: arrays: valid only during the call (the step goes on changing them), and
        #: the observer must not modify them
        self.observer = observer
        self.reflections = int(state.series.get("reflections", [0])[-1]) \
            if state.series.get("reflections") else 0
        self.dt = config.time_step()
        self.alpha = config.alpha_effective(self.dt)
        self.checkpoint = Path(checkpoint) if checkpoint else None
        self.checkpoint_every = int(checkpoint_every)
        if self.checkpoint_every and self.checkpoint_every % config.amg_every:
            raise ValueError("checkpoint_every must be a multiple of amg_every "
                             "(so a resumed run rebuilds its preconditioner on the same steps)")
        self.series_every = max(1, int(series_every))
        self.pressure_solver = ppe.PressureSolver(config.ppe_rtol, config.ppe_maxiter,
                                                  config.amg_every, config.ppe_amg,
                                                  config.ppe_cycle)
        # the state's own dict, so a checkpoint carries the phase times of every leg
        self.timers = state.timers = defaultdict(float, state.timers)
        self._nb = self._nb_at = None
        self._clipped = 0.0
        self._ppe_iterations, self._ppe_residual = 0, 0.0
        #: > 0: resumed from a checkpoint at this step
        self.resumed_at_step = int(state.step)
        # a checkpoint from before wall_s existed: the steps before it were not timed
        self._untimed_steps = self.resumed_at_step if state.step and state.wall_s == 0.0 else 0
        if state.density_ref is None:
            # set-up, not a step: untimed, so the phase timers add up to the steps' wall time
            state.density_ref = self._density(state.pos, self._neighbours(state.pos, timed=False))
        for key in SERIES:
            state.series.setdefault(key, [])
        self.fluid = state.fluid
        self._n_fluid = int(np.count_nonzero(self.fluid))
        if config.pressure_theta == 1.0:
            state.grad_p = None     # a theta < 1 checkpoint resumed at theta = 1
        #: wall_pressure = "ppe": the walls solved with the PPE, a set fixed at the
        #: start (every wall within the kernel support plus dx of the fluid; grown
        #: if the fluid ever comes nearer), see ppe.assemble; held (and
        #: checkpointed) by the state, a resumed run continues with the same set
        if config.wall_pressure == "ppe" and state.is_wall.any():
            if state.ppe_walls is None:
                near = find_neighbours(state.pos, self.support + config.dx,
                                       targets=state.is_wall,
                                       period=self.per if self.periodic else None)
                state.ppe_walls = near.touching(self.fluid)
        else:
            state.ppe_walls = None
        # (N, 1) masks for NumPy's where=: a masked update as a boolean fancy index
        # (u[fluid] += ...) gathers and scatters copies, about 10x the time at 40k
        self._fluid_col = self.fluid[:, None]
        self._wall_col = ~self._fluid_col
        self._mirror = None
        if config.wall_ghost == "mirror" and state.is_wall.any():
            if hasattr(wall_geometry, "reflect"):   # one wall, not a sequence of them
                wall_geometry = (wall_geometry,)
            if not wall_geometry:
                raise ValueError("wall_ghost = 'mirror' needs the wall geometry "
                                 "(Solver(..., wall_geometry=[...]))")
            # wall particles never move, so their mirror points are fixed
            self._mirror = mirror.mirror_points(state.pos[state.is_wall], wall_geometry)

    @property
    def timed_steps(self) -> int:
        """The steps that ``state.wall_s`` covers."""
        return int(self.state.step) - self._untimed_steps

    @property
    def ppe_iterations_per_step(self) -> float:
        """CG iterations per step (every solve of every step) over the steps that
        ``state.ppe_iterations`` covers (NaN: none)."""
        steps = int(self.state.step) - int(self.state.ppe_from_step)
        return self.state.ppe_iterations / steps if steps > 0 else float("nan")

    @property
    def cpu_per_step(self) -> float:
        """CPU seconds per step over the steps ``state.cpu_s`` covers (NaN: none)."""
        steps = int(self.state.step) - int(self.state.timers_from_step)
        return self.state.cpu_s / steps if steps > 0 else float("nan")

    # ------------------------------------------------------------ helpers
    @property
    def skin(self) -> float:
        """The skin of the next search (absolute): from ``skin`` dx up to
        :meth:`_skin_cap`, sized by :meth:`_next_skin`; held by the state (one
        taken over from another configuration is held within this one's bounds)."""
        s = self.state.skin
        return self._bounded_skin(self.cfg.skin * self.cfg.dx if s is None else s)

    def _bounded_skin(self, skin):
        """``skin`` held within [``skin`` dx, :meth:`_skin_cap`]."""
        return min(max(skin, self.cfg.skin * self.cfg.dx), self._skin_cap())

    def _neighbours(self, pos, timed=True):
        t0 = time.perf_counter()
        nb = find_neighbours(pos, self.support + self.skin,
                             period=self.per if self.periodic else None)
        if timed:
            self.timers["neighbours"] += time.perf_counter() - t0
        return nb

    def _density(self, pos, nb):
        """sum_j V_j W_ij at the fluid particles (Eq. 1 of f = 1; NaN at walls) by the
        loop the step's PPE source comes from (:func:`.ppe.assemble`, with a zero
        velocity), so that a reference density taken with it is met exactly by a
        layout that has not moved (tests/test_isph_density_ref.py)."""
        return ppe.assemble(pos, self.volume, self.state.is_wall, self.kc, self.cfg.eta**2,
                            nb, self._per(nb), velocity=np.zeros_like(pos))[4]

    def _wrap(self, pos):
        if self.periodic:
            arrays.wrap(pos, self.per)
        return pos

    def _ghost(self, pos, vel, nb):
        if self._mirror is not None:
            return mirror.ghost_velocity(pos, vel, self.state.is_wall, self._mirror,
                                         self.volume, self.h, self.kc, self.cfg.kernel,
                                         self.per if self.periodic else None)
        out = np.empty_like(vel)
        walls.ghost_velocity(pos, vel, self.state.is_wall, self.kc, nb.loop_indptr, nb.loop_indices,
                             self._per(nb), out)
        return out

    def _add_fluid(self, target, increment):
        """target[fluid] += increment[fluid], in place (rows of walls untouched)."""
        arrays.add_where(target, increment, self.fluid)

    def _per(self, nb):
        return operators._per(nb, self.state.pos)

    def _largest_move(self, built, pos):
        """max_i |pos_i - built_i|, by the minimum image across a periodic wrap."""
        return arrays.largest_move(built, pos, self.per)

    def _list_holds(self, built, pos, room):
        """Whether a neighbour list built at ``built`` still holds every pair within
        the support at ``pos``: a pair is missed only if its two particles close the
        whole skin between them, so each may move ``room`` <= half the skin (the
        largest move strictly below)."""
        return self._largest_move(built, pos) < room

    def _room(self, radius):
        """How far a particle may move, before the shift, from where a list of this
        ``radius`` was built: half its skin, less the shift's clip."""
        room = 0.5 * (radius - self.support)
        if self.cfg.shifting:
            room -= self.cfg.shift_clip()
        return room

    def _r_star_list_holds(self, r_star, r_new, nb=None):
        """Whether the list built at r* may serve r_{n+1} and, after the shift, the
        next step: r_{n+1} - r* is -dt^2 (nu lap u + grad p / rho) / 2 plus the old
        pressure's part, second order in dt, and the shift may add ``shift_clip``,
        so the r* list serves while r_{n+1} - r* stays below half its skin less the
        clip (:meth:`_room`; ``nb`` None: a list of ``skin`` dx).  Whatever moves
        particles after that (a constraint's reflection) is checked at the end of
        the step (:meth:`_list_holds`), before the record and the next step use the
        list.  Results are the same up to the order of sums.  Also sizes the next
        search's skin from the move (:meth:`_next_skin`, into the state), so a stub
        of this check in a test leaves the skin where it was."""
        move = self._largest_move(r_star, r_new)
        room = self._room(self.radius if nb is None else nb.radius)
        self.state.skin = self._next_skin(move)
        return move < room

    #: the next search's room is this many times the last step's r_{n+1} - r*
    SKIN_MARGIN = 1.5

    def _skin_cap(self):
        """The largest skin a search takes: twice ``skin`` dx (beyond it the pair
        loops' extra pairs cost about a second search, measured on the developed
        n = 200 cylinder flow), and within the periodic box's limit of
        :data:`~harness.neighbours.MIN_PERIOD_RADII` search radii."""
        cap = 2.0 * self.cfg.skin * self.cfg.dx
        if self.periodic:
            box = float(self.per[self.per > 0].min()) / MIN_PERIOD_RADII * (1 - 1e-9)
            cap = min(cap, box - self.support)
        return max(cap, self.cfg.skin * self.cfg.dx)

    def _next_skin(self, move):
        """The skin whose room (:meth:`_room`) is SKIN_MARGIN times ``move``, the
        last step's largest r_{n+1} - r*, within [``skin`` dx, :meth:`_skin_cap`].
        From a lattice start that move is tiny and the skin stays at ``skin`` dx; in
        the developed n = 200 cylinder cavity it reaches 0.024 dx against the
        default room of 0.01 dx, and two searches per step became one (a skin of
        about 0.25 dx)."""
        return self._bounded_skin(2.0 * (self.SKIN_MARGIN * move
                                         + (self.cfg.shift_clip() if self.cfg.shifting
                                            else 0.0)))

    def _wall_pressure(self, pos, pressure, nb, g):
        walls.wall_pressure(pos, pressure, self.state.is_wall, self.cfg.rho, g,
                            self.kc, nb.loop_indptr, nb.loop_indices, self._per(nb))

    # ------------------------------------------------------------ the step
    def step(self):
        """One projection step (see the module docstring)."""
        import numba

        threads = 1 if len(self.state.pos) < PARALLEL_MIN else numba.config.NUMBA_NUM_THREADS
        old = numba.get_num_threads()
        numba.set_num_threads(threads)
        try:
            # one BLAS thread: the parallel work is numba's; OpenBLAS threads beside it
            # (or beside another process) spin, and a 40k-vector norm in pyamg's V-cycle
            # took 10 ms instead of 20 us (PPE solve 0.93 s -> 0.21 s per step at 40k)
            with _blas_controller().limit(limits=1, user_api="blas"):
                self._step()
        finally:
            numba.set_num_threads(old)

    def _step(self):
        cfg, st, dt = self.cfg, self.state, self.dt
        fluid, h, kernel = self.fluid, self.h, cfg.kernel
        tm = self.timers

        self._check()
        obs = self.observer
        if obs is not None:
            obs("start", st.pos, st.velocity, fluid)
        nb = self._nb if self._nb is not None else self._neighbours(st.pos)
        t0 = time.perf_counter()
        u_ext = self._ghost(st.pos, st.velocity, nb)
        lap_u = operators.laplacian(cfg.model, st.pos, u_ext, self.volume, h, kernel=kernel,
                                    eta=cfg.eta, neighbours=nb, targets=fluid)
        tm["viscous"] += time.perf_counter() - t0

        u_star = st.velocity.copy()
        self._add_fluid(u_star, dt * (cfg.nu * lap_u + self.gvec))
        if obs is not None:
            obs("viscous", st.pos, u_star, fluid)
        # pressure_theta < 1: the old pressure's share of the impulse, explicit; the
        # solve below is then for theta p_{n+1}.  The first step has no old pressure
        # and projects fully (theta_step = 1)
        theta = cfg.pressure_theta if st.grad_p is not None else 1.0
        if theta < 1.0:
            self._add_fluid(u_star, -(1.0 - theta) * dt * st.grad_p)
        r_star = st.pos.copy()
        self._add_fluid(r_star, dt * u_star)
        self._wrap(r_star)
        if not np.isfinite(r_star).all():
            raise SolverDiverged("NaN in the predicted velocity", st.step, st.t)

        nb_s = self._neighbours(r_star)
        t0 = time.perf_counter()
        # the solve is for theta p_{n+1} (a new array; at theta = 1 the same values:
        # a product with 1.0 is exact), and so is the walls' share of g (Adami's
        # Eq. 27, the PPE's wall rows, and the walls' predicted velocity in div u*,
        # u_w + theta dt g, since the old pressure's part held (1 - theta) dt g)
        pressure = theta * st.pressure
        g_solve = theta * self.gvec
        solve_walls = cfg.wall_pressure == "ppe" and st.is_wall.any()
        if not solve_walls:
            self._wall_pressure(r_star, pressure, nb_s, g_solve)
        u_div = u_star
        if cfg.wall_prediction == "body_force" and self.gvec.any():
            u_div = u_star.copy()
            u_div[~fluid] += theta * dt * self.gvec
        solved, singular, absorb = None, not st.is_wall.any(), None
        if solve_walls:
            coupled, wall_rhs = ppe.wall_rows(r_star, self.volume, st.is_wall, cfg.rho,
                                              g_solve, self.kc, cfg.eta**2, nb_s,
                                              self._per(nb_s))
            if (coupled & ~st.ppe_walls).any():
                st.ppe_walls = st.ppe_walls | coupled   # a new size: a new hierarchy
            solved = st.ppe_walls
        # the matrix and Eq. 13's two source sums from one pass over the pairs (the
        # fluid's; the PPE rows of solved walls take neither): the density is
        # _density()'s, the divergence operators.divergence()'s to round-off
        a, coupling, rows, div, density = ppe.assemble(
            r_star, self.volume, st.is_wall, self.kc, cfg.eta**2, nb_s, self._per(nb_s),
            solved, velocity=u_div)
        if cfg.divergence == "corrected":
            div = operators.divergence(r_star, u_div, self.volume, h, kernel=kernel,
                                       neighbours=nb_s, targets=fluid, corrected=True)
        ratio = density / st.density_ref
        b = ppe.source(cfg.rho, self.alpha, dt, ratio[rows], div[rows])
        if solve_walls:
            # the system is A P = -b (+ wall term): a solved wall's row holds -rhs.
            # No Dirichlet value anywhere: A is singular on the fluid and the walls
            # coupled to it (the other solved walls' rows are decoupled, P_w = 0)
            wall_row = ~fluid[rows]
            b[wall_row] = -wall_rhs[rows[wall_row]]
            singular = fluid[rows] | coupled[rows]
            absorb = fluid[rows]    # the walls' Neumann rows stay as they are
        tm["ppe_assembly"] += time.perf_counter() - t0

        iterations, residual = 0, 0.0
        for sweep in range(cfg.wall_pressure_sweeps + 1):
            if sweep:
                # extrapolate the wall pressures again from this step's solution, so
                # the next solve's boundary data no longer lag (same matrix)
                t0 = time.perf_counter()
                self._wall_pressure(r_star, pressure, nb_s, g_solve)
                tm["ppe_assembly"] += time.perf_counter() - t0
            wall_term = ppe.wall_term(coupling, pressure)
            t0 = time.perf_counter()
            p_f, ok = self.pressure_solver.solve(a, -b + wall_term, pressure[rows], st.step,
                                                 singular=singular, same_matrix=sweep > 0,
                                                 absorb=absorb)
            tm["ppe_solve"] += time.perf_counter() - t0
            if not ok or not np.isfinite(p_f).all():
                ps = self.pressure_solver
                why = f": {ps.last_reason}" if ps.last_reason else ""
                raise SolverDiverged(
                    f"PPE did not converge (residual {ps.last_residual:.2e} "
                    f"after {ps.last_iterations} iterations){why}", st.step, st.t)
            pressure[rows] = p_f
            iterations += self.pressure_solver.last_iterations
            residual = max(residual, self.pressure_solver.last_residual)
        # the step's PPE cost: every solve's CG iterations, the worst residual
        self._ppe_iterations, self._ppe_residual = iterations, residual
        st.ppe_iterations += iterations

        t0 = time.perf_counter()
        if not solve_walls:
            self._wall_pressure(r_star, pressure, nb_s, g_solve)
        if cfg.pressure_gradient == "corrected":
            grad_p = operators.gradient(r_star, pressure, self.volume, h, corrected=True,
                                        kernel=kernel, neighbours=nb_s, targets=fluid)
        else:
            grad_p = operators.pressure_gradient(r_star, pressure, self.volume, h,
                                                 kernel=kernel, neighbours=nb_s,
                                                 targets=fluid)
        u_new = u_star.copy()
        self._add_fluid(u_new, -dt / cfg.rho * grad_p)
        r_new = st.pos.copy()
        self._add_fluid(r_new, 0.5 * dt * (st.velocity + u_new))
        self._wrap(r_new)
        tm["correction"] += time.perf_counter() - t0
        if obs is not None:
            obs("projected", r_new, u_new, fluid)

        if self._r_star_list_holds(r_star, r_new, nb_s):
            nb_n, nb_at = nb_s, r_star
        else:
            nb_n, nb_at = self._neighbours(r_new), r_new.copy()
        if cfg.shifting:
            t0 = time.perf_counter()
            clip = cfg.shift_clip()
            u_ext_n = self._ghost(r_new, u_new, nb_n)
            # the shift's grad C and the carry's velocity gradient from one pass
            grad_u, grad_c = operators.gradient_and_concentration_gradient(
                r_new, u_ext_n, self.volume, h, kernel=kernel, neighbours=nb_n,
                targets=fluid)
            dr, at_clip = shifting.shift_vectors(r_new, u_new, fluid, self.volume, h, dt,
                                                 cfg.shift_a, clip, kernel=kernel,
                                                 neighbours=nb_n, grad_c=grad_c)
            # a shift at the clip is not the Fickian one: a large fraction means the
            # clip, not A, sets how far particles move (see SolverConfig.shift_clip)
            self._clipped = at_clip / max(self._n_fluid, 1)
            u_new = shifting.carry_velocity(r_new, u_ext_n, dr, fluid, self.volume, h,
                                            kernel=kernel, neighbours=nb_n,
                                            order=cfg.shift_carry, grad_u=grad_u)
            np.copyto(u_new, st.velocity, where=self._wall_col)
            r_new = self._wrap(r_new + dr)
            tm["shifting"] += time.perf_counter() - t0

        if self.constraint is not None:
            self.reflections += int(self.constraint(r_new, u_new, fluid))
        if obs is not None:
            obs("shifted", r_new, u_new, fluid)
        if cfg.wall_pressure_sweeps and st.is_wall.any():
            # no particle holds a Dirichlet value, so the level of P is free and drifts
            # by the source's mean with every wall extrapolation, once per solve.  The
            # corrected gradient does not see it, and wall data shifted by c shift the
            # PPE solution by c (tests), so pinning the fluid mean to 0 changes the
            # result only within the CG tolerance (rtol |rhs|, and |rhs| holds the
            # level's wall term).  Only with sweeps, so that sweeps = 0 keeps the
            # pressure level every committed record was run with
            pressure -= pressure[fluid].mean()
        if cfg.pressure_theta < 1.0:
            # the next step's explicit part: grad p_{n+1} / rho, p_{n+1} = solved / theta
            st.grad_p = np.where(self._fluid_col, grad_p / (cfg.rho * theta), 0.0)
            pressure = pressure / theta
        st.pos, st.velocity, st.pressure = r_new, u_new, pressure
        if not self._list_holds(nb_at, r_new, 0.5 * (nb_n.radius - self.support)):
            # moved beyond the half skin since the list was built (a constraint's
            # reflection): search where the particles are, for the record and the
            # next step
            nb_n, nb_at = self._neighbours(r_new), r_new.copy()
        self._nb, self._nb_at = nb_n, nb_at
        st.step += 1
        st.t += dt
        self._check()
        if st.step % self.series_every == 0:
            self._record(r_star, u_star, nb_s, ratio)
        if cfg.reorder_every and st.step % cfg.reorder_every == 0:
            t0 = time.perf_counter()
            self.reorder()
            tm["neighbours"] += time.perf_counter() - t0

    def reorder(self):
        """Renumber the fluid particles in row-major order of the neighbour-radius cells.

        The flow carries particles far from their first neighbours, and the pair loops
        and the PPE's sparse rows then read memory all over: in the dx = 0.005 cylinder
        cavity at t = 13 the median index distance of a neighbour pair was 1,460, and 16
        after this renumbering, which made the step 17 % cheaper (0.48 -> 0.40 s).  Only
        fluid particles move between the fluid slots, so wall particles (and their
        mirror points) keep their indices.  The physics is the same; sums run in another
        order, so results differ at round-off.  The next step searches neighbours anew
        and builds a new PPE hierarchy: one built for the old numbering would still be
        a valid preconditioner, but a poor one.
        """
        st = self.state
        slots = np.flatnonzero(self.fluid)
        cells = np.floor((st.pos[slots] - st.pos.min(axis=0)) / self.radius).astype(np.int64)
        perm = np.arange(len(st.pos))
        perm[slots] = slots[np.lexsort(cells.T)]  # the last axis is the primary key
        st.renumber(perm)
        self._nb = self._nb_at = None
        self.pressure_solver.reset()

    def _record(self, r_star, u_star, nb_s, ratio):
        st, fluid = self.state, self.fluid
        div_new = operators.divergence(st.pos, st.velocity, self.volume, self.h,
                                       kernel=self.cfg.kernel, neighbours=self._nb,
                                       targets=fluid)
        s = st.series
        s["t"].append(st.t)
        s["kinetic_energy"].append(float(0.5 * self.cfg.rho * (self.volume[fluid] *
                                         (st.velocity[fluid] ** 2).sum(1)).sum()))
        s["max_div"].append(float(np.abs(div_new[fluid]).max()))
        s["density_error"].append(float(np.abs(ratio[fluid] - 1.0).max()))
        s["ppe_iterations"].append(int(self._ppe_iterations))
        s["ppe_residual"].append(float(self._ppe_residual))
        s["max_speed"].append(float(np.sqrt((st.velocity[fluid] ** 2).sum(1).max())))
        s["reflections"].append(self.reflections)
        # a resumed pre-existing checkpoint may lack earlier entries of this series
        s["shift_clipped"].append(self._clipped)

    def _check(self):
        st, fluid = self.state, self.fluid
        # the largest fluid |u|^2 is inf if any fluid velocity is not finite
        speed2, finite = arrays.largest_speed2(st.velocity, st.pos, fluid)
        if not (math.isfinite(speed2) and finite):
            raise SolverDiverged("NaN in the velocity or positions", st.step, st.t)
        vmax = math.sqrt(speed2)
        if vmax > 10.0 * self.cfg.u_ref:
            raise SolverDiverged(f"|u| = {vmax:.3g} > 10 u_ref", st.step, st.t)
        if self.domain is not None:
            lo, hi = (np.asarray(v, dtype=float) for v in self.domain)
            margin = 2.0 * self.h
            p = st.pos[fluid]
            open_axes = self.per == 0
            out = ((p < lo - margin) | (p > hi + margin))[:, open_axes].any(axis=1)
            if out.any():
                raise SolverDiverged(f"{int(out.sum())} fluid particle(s) left the domain",
                                     st.step, st.t)

    # ------------------------------------------------------------ running
    def run(self, t_end: float, *, callback=None):
        """Advance to t_end (to within half a step); checkpoints as configured.

        ``callback(solver)`` is called after every step; if it returns True the
        run stops there.  Returns the state.
        """
        n_steps = int(round(t_end / self.dt))
        while self.state.step < n_steps:
            t_step, c_step = time.perf_counter(), time.process_time()
            self.step()
            self.state.wall_s += time.perf_counter() - t_step
            self.state.cpu_s += time.process_time() - c_step
            if (self.checkpoint is not None and self.checkpoint_every
                    and self.state.step % self.checkpoint_every == 0):
                t0 = time.perf_counter()
                self.state.save(self.checkpoint)
                # the next step searches at r_n, as a run resumed from this checkpoint
                # must (it has no list): so the two sum in the same order and a killed
                # run resumes bit for bit, for one search per checkpoint
                self._nb = self._nb_at = None
                self.timers["checkpoint"] += time.perf_counter() - t0
            if callback is not None and callback(self):
                break
        return self.state

    @classmethod
    def resume(cls, config, initial_state, checkpoint, **kw):
        """A solver starting from ``checkpoint`` if it exists, else from ``initial_state``."""
        checkpoint = Path(checkpoint)
        state = FlowState.load(checkpoint) if checkpoint.exists() else initial_state
        return cls(config, state, checkpoint=checkpoint, **kw)

    def probe(self, points, field="velocity"):
        """Shepard-normalised SPH interpolation of a fluid field at arbitrary points."""
        from .probes import shepard

        values = getattr(self.state, field)
        return shepard(self.state.pos, values, self.fluid, np.asarray(points, dtype=float),
                       self.volume, self.h, self.cfg.kernel,
                       self.per if self.periodic else None)
