"""Solver parameters, with the defaults and where each comes from."""
from __future__ import annotations

from dataclasses import dataclass, field

from ..operators import ALL_MODELS, ETA_FACTOR
from .ppe import AMG_METHODS, PPE_CYCLES
from .shifting import CARRY_ORDERS

#: how Eq. 13's alpha depends on dt (SolverConfig.alpha_effective)
ALPHA_SCALINGS = ("step", "time", "advective")
#: how wall particles get their no-slip ghost velocity (see :mod:`.walls`, :mod:`.mirror`)
WALL_GHOSTS = ("adami", "mirror")
#: the velocity divergence in the PPE source (operators.divergence)
DIVERGENCES = ("plain", "corrected")
#: the wall particles' velocity in div u* (SolverConfig.wall_prediction)
WALL_PREDICTIONS = ("body_force", "fixed")
#: how wall particles get their pressure (SolverConfig.wall_pressure)
WALL_PRESSURES = ("adami", "ppe")


@dataclass(frozen=True)
class SolverConfig:
    """Parameters of one ISPH run.

    ``alpha``: weight of the density-invariance term of the mixed PPE source
    (Eq. 13; the paper's 0.01); ``alpha_scaling`` "step" (as printed: the
    same alpha at every dt), "time" (scaled with dt below the limit step) or
    "advective" (scaled with dt below the advective step), see
    :meth:`alpha_effective`.  ``dt``: fixed time step, or None for
    min(cfl h / u_ref, visc h^2 / nu).  ``shifting``: Lind et al. (2012)
    Fickian shifting with coefficient ``shift_a`` (their A = 2), clipped to
    ``shift_max`` dx per step, the velocity carried by a Taylor correction of
    order ``shift_carry`` (1: Lind et al.; 2: with the Hessian, see
    :mod:`.shifting`).  ``pressure_gradient``: "corrected" (Eqs.
    18-19 on P_j - P_i, insensitive to the pressure level) or "symmetric"
    (Eq. 3).  ``ppe_amg``: the PPE's AMG preconditioner (pyamg Ruge-Stueben with
    direct or classical interpolation, or smoothed aggregation,
    :data:`.ppe.AMG_METHODS`); ``amg_every``: steps between
    its rebuilds; ``ppe_cycle``: how its V-cycle smooths (:data:`.ppe.PPE_CYCLES`;
    the solution is the same to the CG tolerance, the cost is not).
    ``skin``: the neighbour lists' least reach beyond the kernel support, in dx;
    it sets the shift's clip (:meth:`shift_clip`), and the solver widens the
    skin of a search, up to twice this, when the last step's r_{n+1} - r* needs it
    (:meth:`.solver.Solver._next_skin`; results do not depend on it beyond the order
    of sums).
    ``wall_ghost``: the no-slip ghost velocity of wall particles, "adami" (2 u_w
    minus the Shepard mean of the fluid around the wall particle, :mod:`.walls`)
    or "mirror" (2 u_w minus the linear MLS fluid velocity at its mirror point,
    :mod:`.mirror`; the solver then needs the wall geometry).
    ``divergence``: div u* in the PPE source (Eq. 13), "plain" (Eq. 4) or
    "corrected" (trace of the corrected gradient, exact for linear fields; see
    :func:`harness.operators.divergence`).  The ``max_div`` series is Eq. 4's
    either way, so that runs compare.  ``wall_prediction``: the wall particles'
    velocity in that div u*: "body_force" (the default, u_w + dt g, the walls
    predicted like the fluid, Eq. 7, without the viscous term) or "fixed" (u_w,
    before 2026-12-17).  Adami's wall pressure (Eq. 27 there) is the pressure
    that holds a wall particle against g - a_w, so u_w + dt g is the wall's
    velocity before that pressure's correction, as u* is the fluid's; with "fixed"
    the uniform dt g of every fluid particle next to a wall reads as a divergence
    of order dt g / h, and the PPE answers it with a pressure that is not
    hydrostatic (tank at rest, n = 20, CFL step: max |u| 1.1e-2 sqrt(gH) at
    t = 1 against 1.2e-4; tests/test_isph_wall_prediction.py).  Strictly this
    holds for the wall-normal part, which Eq. 27's g term sets; along a wall the
    extrapolated pressure follows the fluid's, so dt g is the consistent tangential
    value only where the fluid's pressure balances g along the wall (the tank's
    side walls), and in Poiseuille (g along the walls, p flat) it would be u_w.
    The tangential wall value enters div u* only through the lattice's asymmetry:
    it moved Poiseuille's velocities by at most 1e-6 over 300 steps (n = 20, a
    reviewing helper).  Without a body force the two are the same.
    ``wall_pressure``: "adami" (the default), the wall pressures extrapolated
    from the fluid's by Adami's Eq. 27 (:mod:`.walls`) from the last solve, or
    "ppe", the walls next to the fluid solved with it, each with Eq. 27 as a
    condition weighted by the PPE's pair weights, so that the matrix stays
    symmetric (:func:`.ppe.wall_rows`, added 2026-12-17: from p = 0 the lagged
    extrapolation needs about n / 1.5 steps to reach the hydrostatic pressure,
    the solved walls one).  No particle then holds a Dirichlet value, so the
    system is singular like a periodic one and the solution has zero mean.  In
    a moving flow its sources do not sum to zero (Eq. 4's difference form is not
    conservative: 8-10 % of the right-hand side in a cavity at n = 50); the
    excess is spread over the fluid rows, so the wall rows keep their condition
    (:meth:`.ppe.PressureSolver.solve`, ``absorb``; docs/solver.md).
    ``wall_pressure_sweeps``: extra PPE solves per step, each with the wall
    pressures extrapolated (Adami) from the solve before it; 0 (the default)
    leaves them one solve behind.  With
    sweeps the pressure is shifted to zero fluid mean after every step, which
    the corrected gradient does not see (so sweeps need it; see
    :class:`.solver.Solver`).  The ``ppe_iterations`` series counts every
    solve of a step.  ``reorder_every``: every that many steps the fluid particles
    are renumbered in cell order (0: never), so that neighbours stay near each other
    in memory as the flow mixes them (:meth:`.solver.Solver.reorder`; the PPE
    hierarchy is rebuilt on the step after it, which a multiple of ``amg_every``
    does anyway).  ``pressure_theta``: the weight of the new pressure in the
    step's pressure impulse, u_{n+1} = u_n + dt (nu lap u + g)
    - dt ((1 - theta) grad p_n + theta grad p_{n+1}) / rho; 1 (the default) is
    Section 2's projection (Eqs. 7-11), 0.5 Crank-Nicolson.  With theta = 1 a
    step loses the kinetic energy dt^2 sum V |grad p|^2 / rho^2 wherever the
    discrete divergence and gradient are adjoint (u_{n+1} is then orthogonal to
    grad p): the projection turns the velocity like implicit Euler.  The
    explicit part (1 - theta) grad p_n gains (1 - theta)^2 of it back, so the
    loss is (2 theta - 1) of it; the pressure's even-odd mode, p_{n+1}
    = (p_needed - (1 - theta) p_n) / theta, decays by (1 - theta) / theta per
    step (undamped at 0.5).  See :class:`.solver.Solver` and
    docs/verification-flows.md (Taylor-Green).  With walls the solve is for
    theta p_{n+1} there too: Adami's Eq. 27 and the PPE's wall rows take theta g,
    and the walls' predicted velocity in div u* is u_w + theta dt g.
    """

    model: str
    dx: float
    nu: float
    rho: float = 1.0
    gravity: tuple = (0.0, 0.0)
    kernel: str = "cubic"
    h_factor: float = 1.3
    eta_factor: float = ETA_FACTOR
    dt: float | None = None
    cfl: float = 0.25
    visc_number: float = 0.125
    u_ref: float = 1.0
    alpha: float = 0.01
    alpha_scaling: str = "step"
    shifting: bool = True
    shift_a: float = 2.0
    shift_max: float = 0.1
    shift_carry: int = 1
    pressure_gradient: str = "corrected"
    ppe_rtol: float = 1e-8
    ppe_amg: str = "ruge_stuben_direct"
    ppe_cycle: str = "forward_backward"
    ppe_maxiter: int = 2000
    amg_every: int = 10
    skin: float = 0.2
    wall_ghost: str = "adami"
    divergence: str = "plain"
    wall_pressure_sweeps: int = 0
    wall_prediction: str = "body_force"
    wall_pressure: str = "adami"
    reorder_every: int = 100
    pressure_theta: float = 1.0
    period: tuple = field(default_factory=tuple)

    def __post_init__(self):
        if self.model not in ALL_MODELS:
            raise ValueError(f"unknown viscosity model {self.model!r}; known: "
                             f"{', '.join(ALL_MODELS)}")
        for name in ("dx", "nu", "rho", "h_factor", "cfl", "u_ref"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if self.pressure_gradient not in ("corrected", "symmetric"):
            raise ValueError("pressure_gradient must be 'corrected' or 'symmetric'")
        for name, allowed in (("alpha_scaling", ALPHA_SCALINGS), ("ppe_amg", AMG_METHODS),
                              ("ppe_cycle", PPE_CYCLES),
                              ("shift_carry", CARRY_ORDERS), ("wall_ghost", WALL_GHOSTS),
                              ("divergence", DIVERGENCES),
                              ("wall_prediction", WALL_PREDICTIONS),
                              ("wall_pressure", WALL_PRESSURES)):
            value = getattr(self, name)
            if value not in allowed:
                raise ValueError(f"{name} must be one of {', '.join(map(str, allowed))}, "
                                 f"got {value!r}")
        sweeps = self.wall_pressure_sweeps
        if not (isinstance(sweeps, int) and not isinstance(sweeps, bool) and sweeps >= 0):
            raise ValueError(f"wall_pressure_sweeps must be an integer >= 0, got {sweeps!r}")
        if sweeps and self.wall_pressure == "ppe":
            raise ValueError("wall_pressure_sweeps re-extrapolate Adami's wall pressures; "
                             "with wall_pressure = 'ppe' the walls are solved for (use 0)")
        if sweeps and self.pressure_gradient != "corrected":
            # the sweeps pin the free pressure level, which Eq. 3 (P_i + P_j) would feel
            raise ValueError("wall_pressure_sweeps needs pressure_gradient = 'corrected'")
        for name, least in (("reorder_every", 0), ("amg_every", 1)):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= least):
                raise ValueError(f"{name} must be an integer >= {least}, got {value!r}")
        if not 0.0 <= self.alpha <= 1.0:
            raise ValueError(f"alpha must lie in [0, 1], got {self.alpha}")
        if not 0.5 <= self.pressure_theta <= 1.0:
            raise ValueError("pressure_theta must lie in [0.5, 1] (1: Section 2's "
                             f"projection, 0.5: Crank-Nicolson), got {self.pressure_theta!r}")

    @property
    def h(self) -> float:
        return self.h_factor * self.dx

    @property
    def eta(self) -> float:
        return self.eta_factor * self.h

    def shift_clip(self) -> float:
        """Largest shift per step: ``shift_max`` dx, and below half the neighbour
        skin, so that no pair is missed between neighbour searches."""
        return min(self.shift_max, 0.45 * self.skin) * self.dx

    def shift_number(self, dt: float | None = None) -> float:
        """sigma = A u_ref dt / h, the diffusion number of the Fickian shift.

        The shift is explicit diffusion, D = A h |u| dt per step, so D / h^2 =
        A |u| dt / h plays the role of the viscous number.  Above about 1 the
        shift saturates at :meth:`shift_clip`: in Taylor-Green at 50^2
        (A = 20, VISC-03) 76 % of the shifts sit at the clip at sigma = 5,
        17 % at sigma = 1.5, 0.3 % at 0.77 and none at 0.38.  Where the CFL limit
        sets the step (0.25 h / u_ref), sigma = 0.25 A, 5 at A = 20: the shift
        is then clip-limited where |u| ~ u_ref (the ``shift_clipped`` series
        says how often).  u_ref is the flow's speed scale; in the hydrostatic
        tank it is the wave speed sqrt(g H), far above the particle speeds, so
        sigma there overstates the shift.
        """
        dt = self.time_step() if dt is None else dt
        return self.shift_a * self.u_ref * dt / self.h if self.shifting else 0.0

    def advective_step(self) -> float:
        """The CFL limit alone, cfl h / u_ref."""
        return self.cfl * self.h / self.u_ref

    def limit_step(self) -> float:
        """The step from the CFL and viscous limits, min(cfl h/u_ref, visc h^2/nu)."""
        return min(self.advective_step(), self.visc_number * self.h**2 / self.nu)

    def time_step(self) -> float:
        if self.dt is not None:
            return float(self.dt)
        return self.limit_step()

    def alpha_effective(self, dt: float) -> float:
        """alpha of Eq. 13 for a step dt.

        "step": ``alpha`` at every dt, as printed.  The density term
        alpha (rho_0 - rho*) / dt^2 then relaxes a density error by the
        fraction alpha per step, over the time dt / alpha, which shrinks with
        dt: the velocity it injects, about alpha h (delta rho / rho) / dt,
        grows as 1/dt.  Where the particles disorder this is noise
        (Taylor-Green, 50^2, VISC-03, A = 20, dt = 0.00025: decay rate 3.8 %
        too fast, L1 6.9 %; with alpha = 0: 0.45 %, 1.1 %); where they stay
        ordered it damped the hydrostatic tank's drift while the walls sat at
        u_w in div u* (``wall_prediction = "fixed"``: spurious velocity 8.7e-5
        with it and 1.3e-3 without at dt = 0.002); with the walls predicted the
        drift is 8.7e-7 with it and 1.6e-6 with "time" (VISC-03, n = 20).

        "time": ``alpha dt / limit_step`` below the limit step, so the
        relaxation time stays limit_step / alpha whatever dt (Taylor-Green
        as above: 0.42 %, 1.1 %).  At the limit step both are the paper's
        alpha, so runs with the default step are the same under either.

        "advective": ``alpha dt / advective_step`` below the CFL step, so the
        relaxation time is advective_step / alpha also where the viscous limit
        sets the step.  It differs from "time" only there: in the channel
        flows (nu = 1) the viscous step at n = 40 is 1/62 of the CFL step, and
        the printed alpha, 62 times stronger per unit time, turns the
        summation density's near-wall artefact (rows sliding past the wall
        rows: rho*/rho_0 swings by 1-1.6 % at incompressible spacing) into
        normal velocities of 4e-2 U with shifting (4e-3 without).  Couette,
        VISC-03, n = 40, steady relative L2 error: "step" 2.9e-3, "advective"
        4.6e-4, alpha = 0 5.0e-4, no shifting 4.8e-4.  At the default step where
        the CFL limit sets it (cavity, Taylor-Green at 50^2, the tank) all three
        agree; at a fixed smaller dt "step" differs from the other two.
        """
        if self.alpha_scaling == "step":
            return self.alpha
        ref = self.limit_step() if self.alpha_scaling == "time" else self.advective_step()
        return self.alpha * min(1.0, dt / ref)
