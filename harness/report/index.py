"""One report over every suite in a store: ``reports/index.html``.

``build_index(store_root, reports_dir, suites_dir="suites")`` finds every
suite folder of the store (``<store>/<suite>/*.json``), matches it to the
suite file in ``suites_dir`` whose ``name`` (default: the file's stem) is the
folder's name, evaluates the suite's gates on its records, builds the suite's
own page with :func:`harness.report.build_report` into
``reports_dir/<suite>/`` and writes ``reports_dir/index.html``: a summary of
the gates (pass/fail per suite), one section per suite (its gate table, its
figures as thumbnails, a link to its page) and a provenance block (git
commit, package versions, OpenFOAM version, machine, date, total wall time of
the records).

A store folder without a suite file still gets a page, built from all its
records without gates; a suite whose page cannot be built (a kind without a
report builder, a broken record) is listed with the reason.  Like every
report, this recomputes no physics: it reads records and evaluates gates.
"""
from __future__ import annotations

import datetime as _dt
import math
import os
import platform
import sys
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from jinja2 import Environment, FileSystemLoader, select_autoescape

from .common import TEMPLATES, gates_section, table_html
from .ranking import TIE, rank_blocks

PACKAGES = ("numpy", "numba", "scipy", "pandas", "matplotlib", "jinja2", "tqdm",
            "dask", "distributed", "asv", "foamlib")

_env = Environment(loader=FileSystemLoader(str(TEMPLATES)),
                   autoescape=select_autoescape(["html"]),
                   trim_blocks=True, lstrip_blocks=True)


@dataclass
class SuiteEntry:
    name: str
    kind: str = ""
    suite_file: str = ""
    description: str = ""
    n_records: int = 0
    n_ok: int = 0
    stale: int = 0
    wall_time_s: float = 0.0
    gates: list = field(default_factory=list)
    page: str = ""          # relative link to the suite's page ("" if none)
    figures: list = field(default_factory=list)
    problem: str = ""       # why the page or the gates are missing
    ranking: pd.DataFrame | None = None  # :func:`.ranking.rank_blocks` of its records

    @property
    def result(self) -> str:
        if not self.gates:
            return "no gates"
        return "PASS" if all(g.get("passed") for g in self.gates) else "FAIL"


@dataclass
class IndexResult:
    path: Path
    suites: list

    @property
    def problems(self) -> list[tuple[str, str]]:
        return [(s.name, s.problem) for s in self.suites if s.problem and not s.page]

    @property
    def failed_gates(self) -> list[str]:
        return [s.name for s in self.suites if s.result == "FAIL"]


# ---------------------------------------------------------------- discovery
def suite_files(suites_dir) -> dict[str, list[Path]]:
    """``name`` -> the suite files declaring it (``name`` key, default the stem)."""
    out: dict[str, list[Path]] = {}
    for p in sorted(Path(suites_dir).glob("*.toml")):
        try:
            with p.open("rb") as fh:
                name = tomllib.load(fh).get("name", p.stem)
        except (OSError, tomllib.TOMLDecodeError):
            continue
        if isinstance(name, str):
            out.setdefault(name, []).append(p)
    return out


def _wall(records) -> float:
    """Wall time of the records: per record the larger of its process's own time
    (``wall_time_s``, the last leg only for a case resumed from a checkpoint) and the
    solver's time carried over every leg (``solver_wall_s``)."""
    total = 0.0
    for r in records:
        legs = [v for v in (r.get("wall_time_s"), r.get("solver_wall_s"))
                if isinstance(v, (int, float)) and math.isfinite(v)]
        if legs:
            total += float(max(legs))
    return total


def _mode(values) -> str:
    values = [v for v in values if v]
    return max(set(values), key=values.count) if values else ""


# ---------------------------------------------------------------- one suite
def _build_suite(name: str, store, reports_dir: Path, files: list[Path]) -> SuiteEntry:
    from ..gates import evaluate_suite
    from ..provenance import provenance
    from ..replicates import find_replicates
    from ..runner import suite_meta, suite_records
    from ..suite import SuiteError, load_suite
    from . import USES_REPLICATES, build_report

    entry = SuiteEntry(name)
    all_records = store.records(name)
    suite = None
    notes = []
    if len(files) > 1:
        notes.append(f"several suite files declare name = {name!r} "
                     f"({', '.join(map(str, files))}); the first is used")
    if files:
        try:
            suite = load_suite(files[0])
        except SuiteError as exc:
            notes.append(f"suite file not usable ({exc}); page built from every stored "
                         "record, without gates")
    else:
        notes.append("no suite file with this name in the suites folder; page built from "
                     "every stored record, without gates")
    if suite is not None:
        records = suite_records(suite, store)
        entry.stale = len(all_records) - len(records)
        meta = suite_meta(suite)
        if suite.kind in USES_REPLICATES:
            try:
                meta["replicates"] = find_replicates(store, suite.name, suite.kind, records)
            except Exception as exc:  # a finding on the page, not a crash of the index
                notes.append(f"reruns in other suites not read: {type(exc).__name__}: {exc}")
        entry.suite_file = str(files[0])
        try:
            entry.gates = evaluate_suite(suite, records) if records else []
        except Exception as exc:  # a gate that cannot be evaluated is a finding, not a crash
            notes.append(f"gates not evaluated: {type(exc).__name__}: {exc}")
    else:
        records = all_records
        meta = {"name": name, "kind": _mode([r.get("kind") for r in records]),
                "description": "", "path": "", "provenance": provenance()}
    entry.kind = meta.get("kind", "")
    entry.description = meta.get("description", "")
    entry.n_records = len(records)
    entry.n_ok = sum(1 for r in records if r.get("status") == "ok")
    entry.wall_time_s = _wall(records)
    if not records:
        notes.append("no records of the suite's current cases in the store")
    else:
        try:
            entry.ranking = rank_blocks(records, entry.kind, meta.get("replicates"))
        except Exception as exc:  # as for the gates: a finding on the page, not a crash
            notes.append(f"models not ranked: {type(exc).__name__}: {exc}")
        out = reports_dir / name
        try:
            html = build_report(meta, records, entry.gates, out)
            entry.page = Path(html).relative_to(reports_dir).as_posix()
            entry.figures = [p.relative_to(reports_dir).as_posix()
                             for p in sorted(out.glob("*.png"))]
        except Exception as exc:
            notes.append(f"no page: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
    entry.problem = "; ".join(notes)
    return entry


# ---------------------------------------------------------------- provenance
def _version(pkg: str) -> str | None:
    try:
        return metadata.version(pkg)
    except metadata.PackageNotFoundError:
        return None


def openfoam_version() -> str:
    """OpenFOAM's version if ``harness.openfoam`` can tell, else why not."""
    try:
        from ..openfoam import env as foam_env
    except Exception:  # the OpenFOAM layer is optional
        return "unknown (harness.openfoam not importable)"
    try:
        if hasattr(foam_env, "available") and not foam_env.available():
            return "not installed"
        version = str(foam_env.version())
        deb = getattr(foam_env, "debian_package_version", None)
        deb = str(deb()) if deb else "unknown"
        if deb != "unknown":
            version = (f"Debian package openfoam {deb}" if version == "unknown"
                       else f"{version} (Debian package {deb})")
        return version
    except Exception as exc:  # pragma: no cover - depends on the machine
        return f"unknown ({type(exc).__name__})"


def _record_values(records, key) -> list[str]:
    vals = set()
    for r in records:
        v = r.get(key)
        if v is None:
            v = (r.get("provenance") or {}).get(key)
        if v not in (None, ""):
            vals.add(str(v))
    return sorted(vals)


def provenance_rows(entries: list[SuiteEntry], records: list[dict]) -> list[tuple[str, str]]:
    from .. import __version__
    from ..provenance import provenance

    here = provenance()
    rows = [("git commit (this build)", here.get("git_commit", "unknown"))]
    commits = _record_values(records, "git_commit")
    if commits:
        rows.append(("git commits of the records", ", ".join(commits)))
    rows.append(("harness", __version__))
    rows.append(("python", platform.python_version()))
    pkgs = [f"{p} {v}" for p in PACKAGES if (v := _version(p))]
    rows.append(("packages", ", ".join(pkgs)))
    rows.append(("OpenFOAM", openfoam_version()))
    foam_rec = [v for k in ("openfoam_version", "foam_version") for v in _record_values(records, k)]
    if foam_rec:
        rows.append(("OpenFOAM of the records", ", ".join(sorted(set(foam_rec)))))
    rows.append(("machine", f"{platform.node()} ({platform.machine()}, "
                            f"{os.cpu_count()} CPUs, {platform.platform()})"))
    hosts = _record_values(records, "host")
    if hosts:
        rows.append(("hosts of the records", ", ".join(hosts)))
    dates = _record_values(records, "date")
    if dates:
        rows.append(("records dated", f"{dates[0]} .. {dates[-1]}"))
    rows.append(("date (this build)",
                 _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")))
    total = sum(e.wall_time_s for e in entries)
    rows.append(("total wall time of the records",
                 f"{total:.1f} s ({total / 3600:.2f} h) over {len(records)} records "
                 f"in {len(entries)} suite(s)"))
    return rows


# ---------------------------------------------------------------- page
def _summary_table(entries: list[SuiteEntry]) -> str:
    import pandas as pd

    df = pd.DataFrame([{
        "suite": e.name, "kind": e.kind or "?",
        "records": f"{e.n_records} ({e.n_ok} ok)",
        "gates passed": (f"{sum(bool(g.get('passed')) for g in e.gates)}/{len(e.gates)}"
                         if e.gates else "–"),
        "result": e.result,
        "wall time, s": round(e.wall_time_s, 1),
        "suite file": e.suite_file or "–",
    } for e in entries])
    colours = {"PASS": "background-color:#d9f2d9", "FAIL": "background-color:#f8d0d0"}

    def style(row):
        return [colours.get(row["result"], "") if c == "result" else
                "text-align:left; font-family:inherit" if c in ("suite", "suite file") else ""
                for c in row.index]

    return table_html(df, fixed=["wall time, s"], digits=1, index=False, row_styles=style)


def _ranking_table(entries: list[SuiteEntry]) -> str:
    """Every suite's blocks ranked (:func:`.ranking.rank_blocks`), one table."""
    import pandas as pd

    parts = [e.ranking.assign(suite=e.name) for e in entries
             if e.ranking is not None and not e.ranking.empty]
    if not parts:
        return ""
    df = pd.concat(parts, ignore_index=True)
    df = df[["suite"] + [c for c in df.columns if c != "suite"]]

    def style(row):
        return ["text-align:left; font-family:inherit" if c in ("suite", "block", "metric",
                                                                  "best", "ranking") else ""
                for c in row.index]

    return table_html(df, index=False, row_styles=style)


def build_index(store_root, reports_dir, suites_dir="suites") -> IndexResult:
    """Build every suite's page and ``reports_dir/index.html``; return what was built."""
    from ..compare import store_suites
    from ..runner import Store

    store = Store(store_root)
    reports_dir = Path(reports_dir)
    reports_dir.mkdir(parents=True, exist_ok=True)
    files = suite_files(suites_dir)
    entries = [_build_suite(name, store, reports_dir, files.get(name, []))
               for name in store_suites(store_root)]
    records = [r for e in entries for r in store.records(e.name)]
    sections = []
    for e in entries:
        gs = gates_section(e.gates) if e.gates else None
        sections.append({
            "entry": e,
            "gates_html": (gs["blocks"][-1]["html"] if gs and gs["blocks"]
                           and gs["blocks"][-1]["type"] == "table" else ""),
        })
    n_pass = sum(e.result == "PASS" for e in entries)
    n_fail = sum(e.result == "FAIL" for e in entries)
    page = _env.get_template("index.html").render(
        title="SPH viscosity harness: all suites",
        store=str(store_root),
        entries=entries,
        sections=sections,
        summary_html=_summary_table(entries) if entries else "",
        ranking_html=_ranking_table(entries),
        tie=f"{TIE:.0%}",
        verdict=(f"{n_pass} suite(s) pass every gate, {n_fail} fail at least one, "
                 f"{len(entries) - n_pass - n_fail} have no gates."),
        provenance=provenance_rows(entries, records),
    )
    path = reports_dir / "index.html"
    path.write_text(page, encoding="utf-8")
    return IndexResult(path, entries)


__all__ = ["build_index", "IndexResult", "SuiteEntry", "suite_files", "openfoam_version"]
