"""Solver parameters, with the defaults and where each comes from."""
from __future__ import annotations

from dataclasses import dataclass, field

from ..operators import ALL_MODELS, ETA_FACTOR


@dataclass(frozen=True)
class SolverConfig:
    """Parameters of one ISPH run.

    ``alpha``: weight of the density-invariance term of the mixed PPE source
    (Eq. 13; the paper's 0.01) at the limit step, scaled with dt below it
    (:meth:`alpha_effective`).  ``dt``: fixed time step, or None for
    min(cfl h / u_ref, visc h^2 / nu).  ``shifting``: Lind et al. (2012)
    Fickian shifting with coefficient ``shift_a`` (their A = 2), clipped to
    ``shift_max`` dx per step.  ``pressure_gradient``: "corrected" (Eqs.
    18-19 on P_j - P_i, insensitive to the pressure level) or "symmetric"
    (Eq. 3).  ``amg_every``: steps between rebuilds of the AMG preconditioner.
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
    shifting: bool = True
    shift_a: float = 2.0
    shift_max: float = 0.1
    pressure_gradient: str = "corrected"
    ppe_rtol: float = 1e-8
    ppe_maxiter: int = 2000
    amg_every: int = 10
    skin: float = 0.2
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
        if not 0.0 <= self.alpha <= 1.0:
            raise ValueError(f"alpha must lie in [0, 1], got {self.alpha}")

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
        A |u| dt / h plays the role of the viscous number.  Its time error is
        first order in sigma: Taylor-Green at 50^2 (A = 20, VISC-03) gives a
        decay-rate error linear in dt below dt = 0.002 (sigma = 1.5), and above
        it the shift saturates at :meth:`shift_clip`.  With the default CFL
        step (0.25 h / u_ref) sigma = 0.25 A, 5 at A = 20: the shift is then
        clip-limited where |u| ~ u_ref (the ``shift_clipped`` series says how
        often).
        """
        dt = self.time_step() if dt is None else dt
        return self.shift_a * self.u_ref * dt / self.h if self.shifting else 0.0

    def limit_step(self) -> float:
        """The step from the CFL and viscous limits, min(cfl h/u_ref, visc h^2/nu)."""
        return min(self.cfl * self.h / self.u_ref, self.visc_number * self.h**2 / self.nu)

    def time_step(self) -> float:
        if self.dt is not None:
            return float(self.dt)
        return self.limit_step()

    def alpha_effective(self, dt: float) -> float:
        """alpha of Eq. 13 for a step dt: ``alpha`` at the limit step, and
        ``alpha dt / limit_step`` below it.

        The density term alpha (rho_0 - rho*) / dt^2 relaxes a density error
        by the fraction alpha per step, i.e. over the time dt / alpha, which
        shrinks with dt: with a fixed alpha the velocity it injects, about
        alpha h (delta rho / rho) / dt, grows as 1/dt.  Measured (Taylor-Green,
        50^2, VISC-03, A = 20): at dt = 0.00025, alpha = 0.01 gives a decay
        rate 3.8 % too fast and L1 6.9 %, alpha = 0 gives 0.45 % and 1.1 %.
        Holding the relaxation time at limit_step / alpha instead keeps the
        paper's alpha = 0.01 at the limit step (so runs with the default step
        are unchanged) and makes smaller steps converge.  Steps above the limit
        step keep ``alpha``."""
        return self.alpha * min(1.0, dt / self.limit_step())
