"""Lid-driven cavity, with or without a cylinder (Section 5 of Zheng, Ma & Shao 2018).

Unit square, lid (y = 1) moving at U0 = 1, nu = U0 L / Re; walls are
``LAYERS`` rows of fixed particles around the box (the lid rows, corners
included, move with the lid).  With ``cylinder = true`` a cylinder of
diameter 0.5 at (0.5, 0.5) is filled with fixed wall particles (no-slip).

Run to ``t_end`` or, with ``stop_at_steady``, until the relative change of
the kinetic energy per unit time, |dKE/dt| / KE over the last unit of time,
falls below ``steady_tol``; the time it was reached is recorded either way.

Sampling (Shepard interpolation of the fluid velocity): u along x = 0.5 and
v along y = 0.5, dense (201 points) and at Ghia et al.'s points; the
velocity magnitude on a 51 x 51 grid; u_min along x = 0.5 and its location;
a thinned snapshot of the fluid particles' positions and velocities.
The comparison with Ghia uses the interior points (the wall values y = 0, 1
are boundary conditions, not results) and skips the flagged misprints.  The
comparison with OpenFOAM (``of_*`` metrics, see
:func:`harness.openfoam.metrics.openfoam_deviation`) uses the finest
committed reference of the same geometry and Re; its id is recorded.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .. import particles
from ..isph.mirror import BoxWalls, CircleWall
from ..openfoam.metrics import extremum, finest_reference, openfoam_deviation
from ..openfoam.spec import CYLINDER_CENTRE, CYLINDER_RADIUS
from ..reference import GHIA_RE, ghia_profile
from .base import id_neutral, require
from .isph_common import (ISPHCase, config_for, initial_state, require_wall_support,
                          run_solver, solver_metrics, thin)

LAYERS = 4
#: the start-up is not a steady state: no steady time before this
STEADY_T_MIN = 2.0
#: a cavity run records its time series (kinetic energy, max |div u|, ...) every this
#: many steps; the record's divergence pass costs about a tenth of a 40k step
SERIES_EVERY = 10
CYLINDER = (*CYLINDER_CENTRE, CYLINDER_RADIUS)


def cavity_layout(n, cylinder=False):
    """Fluid lattice in the unit square, wall layers around it, lid rows on top."""
    pos, inside = particles.lattice(n, 2, pad=LAYERS)
    wall = ~inside
    if cylinder:
        cx, cy, rad = CYLINDER
        r = np.hypot(pos[:, 0] - cx, pos[:, 1] - cy)
        solid = r < rad
        # keep only the solid particles within reach of the fluid
        keep = ~solid | (r > rad - (LAYERS + 0.5) / n)
        pos, wall, solid = pos[keep], (wall | solid)[keep], solid[keep]
    vel = np.zeros_like(pos)
    vel[pos[:, 1] > 1.0, 0] = 1.0
    return pos, vel, wall


def wall_geometry(cylinder):
    """The box walls and, with ``cylinder``, the cylinder (for mirror-point ghosts)."""
    box = BoxWalls(lo=(0.0, 0.0), hi=(1.0, 1.0))
    return (box, CircleWall(centre=CYLINDER[:2], radius=CYLINDER[2])) if cylinder else (box,)


def reflect_into(cylinder):
    """Kinematic safeguard: a fluid particle that crossed a wall line is mirrored back.

    The pressure of the Adami walls stops most particles; near the lid
    corners, where the velocity is discontinuous, one occasionally crosses
    the side wall at coarse resolution.  It is mirrored across the wall line
    and its outward normal velocity set to zero.  The count is recorded
    (``wall_reflections``) so a run that leans on it shows.
    """
    def constrain(pos, vel, fluid):
        moved = 0
        for a in range(2):
            for side, sign in ((0.0, -1.0), (1.0, 1.0)):
                bad = fluid & (sign * (pos[:, a] - side) > 0)
                if bad.any():
                    pos[bad, a] = 2 * side - pos[bad, a]
                    vel[bad, a] = np.where(sign * vel[bad, a] > 0, 0.0, vel[bad, a])
                    moved += int(bad.sum())
        if cylinder:
            cx, cy, rad = CYLINDER
            d = pos - np.array([cx, cy])
            r = np.hypot(d[:, 0], d[:, 1])
            bad = fluid & (r < rad)
            if bad.any():
                nrm = d[bad] / np.maximum(r[bad], 1e-12)[:, None]
                pos[bad] = np.array([cx, cy]) + nrm * (2 * rad - r[bad])[:, None]
                vn = (vel[bad] * nrm).sum(1)
                vel[bad] -= np.minimum(vn, 0.0)[:, None] * nrm
                moved += int(bad.sum())
        return moved
    return constrain


@dataclass(frozen=True)
class CavityCase(ISPHCase):
    kind: ClassVar[str] = "cavity"

    t_end: float = 40.0
    re: float = 1000.0
    cylinder: bool = False
    stop_at_steady: bool = False
    steady_tol: float = 1e-5
    checkpoint_every: int = 1000
    # fluid particles start at r + amplitude (Rn - 1/2) dx (particles.perturb, Halton
    # with this seed): a round-off-sized amplitude measures how reproducible a result is
    amplitude: float = id_neutral(0.0)
    seed: int = id_neutral(1)

    def __post_init__(self):
        super().__post_init__()
        require_wall_support(self, LAYERS)
        require(self.re > 0, "re", self.re, "must be > 0")
        require(self.steady_tol > 0, "steady_tol", self.steady_tol, "must be > 0")
        require(self.checkpoint_every >= 0, "checkpoint_every", self.checkpoint_every,
                "must be >= 0 (0: no checkpoints)")
        # a particle moves by at most amplitude dx / 2 per axis: 0.5 keeps every fluid
        # particle of the square at least dx / 4 from the wall line (the cylinder's
        # nearest lattice points can sit closer to its surface than that)
        require(0 <= self.amplitude <= 0.5, "amplitude", self.amplitude, "must lie in [0, 0.5]")
        require(self.amplitude > 0 or self.seed == 1, "seed", self.seed,
                "has no effect without a perturbation (amplitude = 0)")

    def label(self) -> str:
        geo = "cylinder" if self.cylinder else "cavity"
        dis = f"-a{self.amplitude:g}-s{self.seed}" if self.amplitude else ""
        return f"{geo}-re{self.re:g}-{self.model}-n{self.n}{dis}"

    def run(self) -> dict:
        pos, vel, wall = cavity_layout(self.n, self.cylinder)
        fluid = ~wall
        pos[fluid] = particles.perturb(pos[fluid], 1.0 / self.n, self.amplitude, self.seed)
        cfg = config_for(self, nu=1.0 / self.re, u_ref=1.0)
        every = self.checkpoint_every - self.checkpoint_every % cfg.amg_every
        # the series entries scanned so far, and the steady time if found; a resumed
        # run scans the checkpoint's series first, so it finds the same time
        steady = {"t": None, "seen": 0}

        def watch(solver):
            s = solver.state.series
            if steady["t"] is None and len(s["t"]) > steady["seen"]:
                steady["t"] = steady_time(s["t"], s["kinetic_energy"], self.steady_tol,
                                          start=steady["seen"])
                steady["seen"] = len(s["t"])
            return steady["t"] is not None and self.stop_at_steady

        state = initial_state(pos, vel, wall)
        solver, wall_s = run_solver(self, cfg, state, domain=(np.zeros(2), np.ones(2)),
                                    series_every=SERIES_EVERY, checkpoint_every=every, callback=watch,
                                    constraint=reflect_into(self.cylinder),
                                    wall_geometry=wall_geometry(self.cylinder))
        watch(solver)   # a run resumed from a checkpoint at t_end takes no step
        return {**solver_metrics(solver, wall_s), **self._sample(solver),
                "wall_reflections": int(solver.reflections),
                "steady_time": steady["t"], "steady_criterion":
                f"|dKE/dt|/KE over the last unit of time < {self.steady_tol:g}",
                "series_t": thin(solver.state.series["t"]),
                "series_ke": thin(solver.state.series["kinetic_energy"])}

    @staticmethod
    def rescore(record: dict) -> dict:
        """The record with its reference comparisons recomputed from its stored profiles
        against the references committed now (one reference for every record read)."""
        if "line_u" not in record:
            return record
        return {**record, **compare_references(record, re=record["re"],
                                               cylinder=bool(record.get("cylinder")))}

    def _probe(self, solver, x, y):
        """Fluid velocity at (x, y); NaN inside the cylinder (not fluid there)."""
        vel = solver.probe(np.stack([x, y], 1))
        if self.cylinder:
            vel[np.hypot(x - CYLINDER[0], y - CYLINDER[1]) <= CYLINDER[2]] = np.nan
        return vel

    def _sample(self, solver) -> dict:
        ys = np.linspace(0.0, 1.0, 201)
        line_u = self._probe(solver, np.full_like(ys, 0.5), ys)[:, 0]
        line_v = self._probe(solver, ys, np.full_like(ys, 0.5))[:, 1]
        out = {"line_y": ys.tolist(), "line_u": _nan_to_none(line_u),
               "line_x": ys.tolist(), "line_v": _nan_to_none(line_v)}
        out["u_min"], out["u_min_y"] = extremum(ys, line_u, "min")
        out["v_max"], out["v_max_x"] = extremum(ys, line_v, "max")
        out["v_min"], out["v_min_x"] = extremum(ys, line_v, "min")
        g = np.linspace(0.0, 1.0, 51)
        gx, gy = np.meshgrid(g, g, indexing="xy")
        mag = np.linalg.norm(self._probe(solver, gx.ravel(), gy.ravel()), axis=1)
        out["grid"] = g.tolist()
        out["speed_grid"] = _nan_to_none(mag.reshape(gx.shape))
        out.update(compare_references(out, re=self.re, cylinder=self.cylinder))
        out["particles"] = _snapshot(solver)
        return out


def steady_time(t, ke, tol, *, start=0, t_min=STEADY_T_MIN):
    """The first time of the kinetic-energy series at which |dKE/dt| / KE over the
    last unit of time is below ``tol`` (entries from ``start`` on, at t >= t_min and
    with at least two earlier entries), or None.  A function of the series alone, so
    a run resumed from a checkpoint (which carries the series) finds the time the
    uninterrupted run found; before 2026-12-19 the case kept it in memory only, and a
    run resumed after its steady time recorded the time of its first step after the
    resume instead."""
    for k in range(max(start, 2), len(t)):
        if t[k] < t_min:
            continue
        back = bisect.bisect_left(t, t[k] - 1.0, 0, k + 1)
        rate = abs(ke[k] - ke[back]) / max(t[k] - t[back], 1e-12) / max(ke[k], 1e-300)
        if rate < tol:
            return float(t[k])
    return None


def _floats(values):
    return np.array([np.nan if v is None else v for v in values], dtype=float)


#: OpenFOAM comparisons leave out points closer than this to a wall or the body
#: (L = 1): there the fluid-only Shepard interpolation is one-sided.  One gap for
#: every resolution, so that errors at different n are over the same points; it
#: is the kernel support (2h, h = 1.3 dx) at dx = 0.019.
WALL_GAP = 0.05


def compare_references(rec: dict, *, re: float, cylinder: bool,
                       wall_gap: float = WALL_GAP) -> dict:
    """Deviations of a sampled result (``line_*``, ``grid``, ``speed_grid``) from Ghia
    et al. and from the finest committed OpenFOAM reference of this flow.

    Ghia (cavity only; interior points, flagged misprints skipped, our line
    interpolated linearly): ``ghia_u_rms``/``_max``, ``ghia_v_rms``/``_max``;
    ``err_u_min = |u_min - min(Ghia)|`` (Figure 10's Err, u_min the parabola
    vertex of our line); ``err_u_min_ghia_points``: our line's minimum over
    Ghia's points against Ghia's -- like with like for a table of point values
    (the converged continuous minimum at Re = 100 lies 0.003 below Ghia's).
    OpenFOAM: :func:`harness.openfoam.metrics.openfoam_deviation`, leaving out
    the points within ``wall_gap`` of a wall or the body (:data:`WALL_GAP`).
    """
    out = {}
    ys, line_u = _floats(rec["line_y"]), _floats(rec["line_u"])
    xs, line_v = _floats(rec["line_x"]), _floats(rec["line_v"])
    if int(re) in GHIA_RE and not cylinder:
        for comp, line, coord in (("u", line_u, ys), ("v", line_v, xs)):
            ref = ghia_profile(comp, int(re))
            ref = ref[(ref["coord"] > 0) & (ref["coord"] < 1)]
            ok = np.isfinite(line)
            ours = np.interp(ref["coord"], coord[ok], line[ok])
            dev = ours - ref["value"].to_numpy()
            out[f"ghia_{comp}_rms"] = float(np.sqrt(np.mean(dev**2)))
            out[f"ghia_{comp}_max"] = float(np.abs(dev).max())
            out[f"ghia_{comp}_points"] = int(len(ref))
            if comp == "u":
                out["err_u_min_ghia_points"] = abs(float(ours.min()) - float(ref["value"].min()))
        out["ghia_u_min"] = float(ghia_profile("u", int(re))["value"].min())
        out["err_u_min"] = abs(extremum(ys, line_u, "min")[0] - out["ghia_u_min"])
    ref = finest_reference("cylinder" if cylinder else "cavity", int(round(re)))
    if ref is not None and ref.spec.re == re:
        out.update(openfoam_deviation(ref, ys, line_u, xs, line_v, _floats(rec["grid"]),
                                      np.array([_floats(r) for r in rec["speed_grid"]]),
                                      wall_gap=wall_gap))
    return out


def _snapshot(solver, most=1600):
    """Fluid positions and velocities (at most ``most`` particles, evenly thinned)
    for the particle vector plots (the paper's Figures 7 and 11b)."""
    st = solver.state
    idx = np.flatnonzero(solver.fluid)
    if len(idx) > most:
        idx = idx[np.linspace(0, len(idx) - 1, most).round().astype(int)]
    return {k: np.round(a, 4).tolist() for k, a in
            (("x", st.pos[idx, 0]), ("y", st.pos[idx, 1]),
             ("u", st.velocity[idx, 0]), ("v", st.velocity[idx, 1]))}


def _nan_to_none(a):
    """Nested lists of floats (6 decimals) with None where the value is not finite."""
    a = np.asarray(a, dtype=float)
    if a.ndim > 1:
        return [_nan_to_none(row) for row in a]
    return [round(float(v), 6) if np.isfinite(v) else None for v in a]
