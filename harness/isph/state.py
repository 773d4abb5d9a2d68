"""The flow state and its checkpoints."""
from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class FlowState:
    """Particles: fluid ones move; wall ones are fixed with a prescribed velocity.

    ``velocity`` of a wall particle is its prescribed (wall) velocity.
    """

    pos: np.ndarray
    velocity: np.ndarray
    is_wall: np.ndarray
    pressure: np.ndarray = None
    t: float = 0.0
    step: int = 0
    #: reference summation density / rho per particle (measured at t = 0; NaN at
    #: walls since 2026-12-22, which have none: checkpoints from before hold finite
    #: values there, which nothing reads)
    density_ref: np.ndarray = None
    series: dict = field(default_factory=dict)
    #: solver wall time spent on this run so far, over every resumed leg
    wall_s: float = 0.0
    #: the solver process's CPU time (all its threads) over the steps from
    #: ``timers_from_step`` on; unlike wall_s, a paused or out-competed process
    #: does not inflate it
    cpu_s: float = 0.0
    #: per-phase wall seconds (neighbours, viscous, ppe_solve, ...) over the same steps
    timers: dict = field(default_factory=dict)
    #: the step CPU and phase timing began: 0, or the step of a checkpoint written
    #: before they were checkpointed (the legs before it are not in them)
    timers_from_step: int = 0
    #: CG iterations of every PPE solve (sweeps included) over the steps from
    #: ``ppe_from_step`` on: every step, where the series samples every k-th
    ppe_iterations: int = 0
    #: 0, or the step of a checkpoint written before ``ppe_iterations`` was kept
    ppe_from_step: int = 0
    #: wall_pressure = "ppe": the walls solved with the PPE so far (a mask over all
    #: particles; the solver grows it, never shrinks it).  Checkpointed, because the
    #: set a resumed run would find anew from its positions is not the one the run
    #: had: another matrix, another preconditioner, a result off by the CG tolerance
    ppe_walls: np.ndarray = None
    #: pressure_theta < 1: grad p / rho of the last step on each particle (zero on
    #: walls), the explicit part of the next step's pressure impulse; None before
    #: the first step (which then projects fully) and with theta = 1.  It stays with
    #: its particle through the position update and the shift (unlike the velocity,
    #: it is not Taylor-carried: an O(|dr| |grad grad p|) error of the explicit part)
    grad_p: np.ndarray = None
    #: the skin (absolute) the solver's next neighbour search takes, sized from the
    #: last step's move (Solver._next_skin); None: the configured least skin.
    #: Checkpointed so that a resumed run's searches take the skins the
    #: uninterrupted run's take; with the fresh search after every checkpoint
    #: (Solver.run) a killed run resumes bit for bit
    skin: float | None = None

    def __post_init__(self):
        self.pos = np.ascontiguousarray(self.pos, dtype=np.float64)
        n, d = self.pos.shape
        self.velocity = np.ascontiguousarray(self.velocity, dtype=np.float64).reshape(n, d)
        self.is_wall = np.asarray(self.is_wall, dtype=bool).reshape(n)
        if self.pressure is None:
            self.pressure = np.zeros(n)
        if self.ppe_walls is not None:
            self.ppe_walls = np.asarray(self.ppe_walls, dtype=bool).reshape(n)
        if self.grad_p is not None:
            self.grad_p = np.ascontiguousarray(self.grad_p, dtype=np.float64).reshape(n, d)

    @property
    def fluid(self) -> np.ndarray:
        return ~self.is_wall

    def renumber(self, perm) -> None:
        """Put particle perm[k] at index k in every per-particle array (``is_wall``
        included, so a permutation that moves walls stays consistent)."""
        for name in ("pos", "velocity", "is_wall", "pressure", "density_ref", "ppe_walls",
                     "grad_p"):
            values = getattr(self, name)
            if values is not None:
                setattr(self, name, values[perm])

    def save(self, path) -> None:
        """Write a checkpoint atomically (temporary file, then rename)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".npz")
        os.close(fd)
        try:
            series = {f"series_{k}": np.asarray(v) for k, v in self.series.items()}
            timers = {f"timer_{k}": float(v) for k, v in self.timers.items()}
            extra = {} if self.ppe_walls is None else {"ppe_walls": self.ppe_walls}
            if self.grad_p is not None:
                extra["grad_p"] = self.grad_p
            if self.skin is not None:
                extra["skin"] = self.skin
            np.savez(tmp, pos=self.pos, velocity=self.velocity, is_wall=self.is_wall,
                     pressure=self.pressure, t=self.t, step=self.step,
                     density_ref=self.density_ref, wall_s=self.wall_s, cpu_s=self.cpu_s,
                     timers_from_step=self.timers_from_step,
                     ppe_iterations=self.ppe_iterations, ppe_from_step=self.ppe_from_step,
                     **series, **timers, **extra)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    @classmethod
    def load(cls, path) -> "FlowState":
        with np.load(path, allow_pickle=False) as z:
            series = {k[len("series_"):]: z[k].tolist() for k in z.files
                      if k.startswith("series_")}
            return cls(pos=z["pos"], velocity=z["velocity"], is_wall=z["is_wall"],
                       pressure=z["pressure"], t=float(z["t"]), step=int(z["step"]),
                       density_ref=z["density_ref"], series=series,
                       # checkpoints written before wall_s existed: the legs before are lost
                       wall_s=float(z["wall_s"]) if "wall_s" in z.files else 0.0,
                       # and before CPU and phase timers: they count from its step
                       cpu_s=float(z["cpu_s"]) if "cpu_s" in z.files else 0.0,
                       timers={k[len("timer_"):]: float(z[k]) for k in z.files
                               if k.startswith("timer_")},
                       # before 2026-12-19 the set was not kept: found anew on resume
                       ppe_walls=z["ppe_walls"] if "ppe_walls" in z.files else None,
                       grad_p=z["grad_p"] if "grad_p" in z.files else None,
                       skin=float(z["skin"]) if "skin" in z.files else None,
                       timers_from_step=(int(z["timers_from_step"]) if "cpu_s" in z.files
                                         else int(z["step"])),
                       **({"ppe_iterations": int(z["ppe_iterations"]),
                           "ppe_from_step": int(z["ppe_from_step"])}
                          if "ppe_iterations" in z.files
                          else {"ppe_iterations": 0, "ppe_from_step": int(z["step"])}))
