"""What an OpenFOAM reference case is: geometry, Re, mesh and the time schedule.

Two geometries (Section 5 of Zheng, Ma & Shao 2018):

* ``cavity``: the unit square, lid U0 = 1 on y = 1, nu = U0 L / Re, n x n
  uniform cells.  Case id ``cavity-re<Re>-n<n>``.
* ``cylinder``: the same cavity with a cylinder of diameter 0.5 at its centre,
  meshed as a 4-block O-grid of n (tangential) x n (radial) cells per block.
  Case id ``cylinder-re<Re>-n<n>`` (4 x n x n cells).

The time step follows a Courant number (``COURANT`` = 0.9, the reached maximum
is recorded: about 0.88 on the cavity) on the smallest cell; the steady state
does not depend on it;
the run goes on in segments of ``CHECK_INTERVAL`` s of simulated time until
the steady-state criterion max_cells |U(t) - U(t - CHECK_INTERVAL)| <=
``STEADY_TOL`` U0 holds (and t >= ``T_MIN``), or ``t_max(Re)`` is reached --
which of the two ended the run is recorded.  (Measured for issue 3: t = 40 is
not steady at Re = 1000 -- u_min still moved 0.8 % between t = 30 and 40.)
An explicit ``end_time`` replaces the schedule by one fixed-length run (used
for the CI cases).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

U0 = 1.0
L = 1.0
THICKNESS = 0.1         # extent in z of the one-cell-thick 2D mesh
COURANT = 0.9           # target Courant number U0 dt / h_min (PISO is stable below 1)
CHECK_INTERVAL = 5.0    # s of simulated time between steady-state checks
STEADY_TOL = 1e-4       # max |U(t) - U(t - 5 s)| / U0 for "steady"
T_MIN = 10.0
T_MAX = {100: 60.0, 400: 120.0, 1000: 200.0}   # default cap for other Re: 200 s
CYLINDER_D = 0.5
CYLINDER_CENTRE = (0.5, 0.5)  # the geometry the SPH cylinder case uses too
CYLINDER_RADIUS = CYLINDER_D / 2
CYLINDER_GRADING = 0.5  # radial cell size at the cylinder / at the cavity wall
GEOMETRIES = ("cavity", "cylinder")

_ID = re.compile(r"^(?P<geometry>cavity|cylinder)-re(?P<re>\d+)-n?(?P<n>\d+)"
                 r"(?:-t(?P<t>\d+(?:\.\d*)?(?:e-?\d+)?))?$")


class SpecError(ValueError):
    """An invalid case specification (a user mistake)."""


@dataclass(frozen=True)
class CaseSpec:
    geometry: str
    re: int
    n: int
    end_time: float | None = None     # None: run to the steady-state criterion
    courant: float = COURANT
    steady_tol: float = STEADY_TOL
    check_interval: float = CHECK_INTERVAL
    extra: dict = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self):
        if self.geometry not in GEOMETRIES:
            raise SpecError(f"geometry = {self.geometry!r}: expected one of {GEOMETRIES}")
        if not (isinstance(self.re, int) and self.re > 0):
            raise SpecError(f"re = {self.re!r}: expected a positive integer")
        if not (isinstance(self.n, int) and self.n >= 4):
            raise SpecError(f"n = {self.n!r}: expected an integer >= 4")
        if self.geometry == "cavity" and self.n % 2:
            raise SpecError(f"n = {self.n}: the cavity needs an even n (the centre lines "
                            "are then cell faces, sampled as the mean of two columns)")
        if self.end_time is not None and not self.end_time > 0:
            raise SpecError(f"end_time = {self.end_time!r}: expected > 0")
        if not 0 < self.courant <= 1:
            raise SpecError(f"courant = {self.courant!r}: expected 0 < Co <= 1")

    # ---------------------------------------------------------------- naming
    @property
    def case_id(self) -> str:
        base = f"{self.geometry}-re{self.re}-n{self.n}"
        if self.end_time is not None:
            base += f"-t{self.end_time:g}"
        return base

    @property
    def cells(self) -> int:
        return self.n * self.n * (4 if self.geometry == "cylinder" else 1)

    @property
    def mesh_label(self) -> str:
        return f"{self.n}x{self.n}" if self.geometry == "cavity" else f"4x{self.n}x{self.n}"

    # ---------------------------------------------------------------- physics
    @property
    def nu(self) -> float:
        return U0 * L / self.re

    @property
    def h_min(self) -> float:
        """The cell size that limits the time step (along the flow).

        Cavity: L/n.  Cylinder: the tangential cell size on the body,
        (pi/2)(d/2)/n -- the flow runs along the walls, so the (smaller) radial
        size at the body barely enters the Courant number; the Courant number
        reached is read from the log and recorded.
        """
        if self.geometry == "cavity":
            return L / self.n
        return 0.5 * math.pi * (CYLINDER_D / 2) / self.n

    @property
    def delta_t(self) -> float:
        """dt <= Co h_min / U0, rounded so that a check interval is a whole number of steps."""
        span = self.end_time if self.end_time is not None else self.check_interval
        steps = math.ceil(span / (self.courant * self.h_min / U0) - 1e-9)
        return span / steps

    @property
    def t_max(self) -> float:
        if self.end_time is not None:
            return self.end_time
        return T_MAX.get(self.re, 200.0)

    def schedule(self) -> dict:
        return {"courant_target": self.courant, "delta_t": self.delta_t,
                "end_time": self.end_time, "check_interval": self.check_interval,
                "steady_tol": self.steady_tol, "t_min": T_MIN, "t_max": self.t_max}


def parse_case_id(text: str) -> CaseSpec:
    """'cavity-re100-n32' (or 'cavity-re100-32'; '-t<T>' for a fixed end time) -> CaseSpec."""
    m = _ID.match(text.strip())
    if not m:
        raise SpecError(f"case {text!r}: expected <geometry>-re<Re>-n<n>, e.g. cavity-re100-n32 "
                        f"(geometry one of {', '.join(GEOMETRIES)})")
    end = float(m["t"]) if m["t"] else None
    return CaseSpec(m["geometry"], int(m["re"]), int(m["n"]), end_time=end)


#: The references the suites use (committed under reference/openfoam/).
SUITE_CASES = tuple(
    [CaseSpec("cavity", re_, n) for re_ in (100, 400, 1000) for n in (32, 64, 128, 256)]
    + [CaseSpec("cylinder", 1000, n) for n in (32, 64, 128)]
    # at Co = 0.9 the Re = 100 4 x 64^2 O-grid diverged at t = 0.1 (Courant 10 in the
    # start-up transient); Co = 0.45 runs to the steady state
    + [CaseSpec("cylinder", 100, 32), CaseSpec("cylinder", 100, 64, courant=0.45)]
)

#: Cheap enough to rebuild in ``harness reference check`` (seconds to a minute each).
CHEAP_CASES = tuple(s for s in SUITE_CASES if s.cells <= 64 * 64 and s.re <= 400
                    and s.geometry == "cavity")
