"""OpenFOAM references: committed data, loaders, suite gates, and icoFoam end to end.

The first part runs without OpenFOAM (committed references, metadata, the
one-line error, failure detection on fake commands).  The end-to-end tests at
the bottom need OpenFOAM and are skipped without it; CI installs it
(.ci/run), so there they run: a coarse cavity, the coarse cylinder 4 x 24 x 24
to t = 5, the line sampling, a failing blockMesh and the CLI build.
"""
from __future__ import annotations

import json
import math
import re
import sys

import numpy as np
import pandas as pd
import pytest

from harness.openfoam import env, metrics, sample, spec, store
from harness.openfoam.case import cavity_geometry, cylinder_geometry
from harness.openfoam.run import OpenFOAMRunError, run_tool
from harness.openfoam.spec import CaseSpec, SpecError, parse_case_id

REASON = env.missing_reason()
needs_openfoam = pytest.mark.skipif(REASON is not None, reason=REASON or "")
SUITE_IDS = [s.case_id for s in spec.SUITE_CASES]


# ---------------------------------------------------------------- committed references
def _committed(cid):
    """Load a committed reference; skip (with the command to build it) when absent."""
    if not store.has_reference(cid):
        pytest.skip(f"reference/openfoam/{cid} not built yet: "
                    f"harness reference build --case {cid}")
    return store.load_reference(cid)


@pytest.mark.parametrize("cid", SUITE_IDS)
def test_committed_reference_complete(cid):
    ref = _committed(cid)
    m = ref.metadata
    s = parse_case_id(cid)
    for key in ("openfoam", "mesh", "delta_t", "end_time", "nu", "re", "solver", "wall_time_s",
                "commands", "input_sha256", "date", "steady", "summary", "history"):
        assert key in m, key
    assert m["re"] == s.re and m["n"] == s.n and m["geometry"] == s.geometry
    assert math.isclose(m["nu"], 1.0 / s.re)
    assert m["openfoam"]["version"].startswith("v1912")
    assert re.fullmatch(r"[0-9a-f]{64}", m["input_sha256"])
    assert m["mesh"]["cells"] == s.cells and m["mesh"]["checkMesh"]["ok"]
    assert any(c["cmd"].startswith("icoFoam") or "icoFoam" in c["cmd"] for c in m["commands"])
    assert m["steady"]["met"], m["steady"]
    assert m["steady"]["last_change"] <= m["schedule"]["steady_tol"]
    assert m["courant_max"] < 1.0
    # small enough to commit
    total = sum(p.stat().st_size for p in ref.path.iterdir())
    assert total < 1_000_000, total
    assert ref.grid["umag"].shape == (101, 101) and ref.grid["umag"].dtype == np.float32


@pytest.mark.parametrize("cid", [c for c in SUITE_IDS if c.startswith("cavity")])
def test_cavity_profiles_shape(cid):
    ref = _committed(cid)
    n = ref.spec.n
    p = ref.profiles
    vert = p[p["line"] == "x=0.5"]
    horiz = p[p["line"] == "y=0.5"]
    assert len(vert) == len(horiz) == n + 2
    assert np.allclose(vert["x"], 0.5) and np.allclose(horiz["y"], 0.5)
    assert np.allclose(vert["y"].iloc[1:-1], (np.arange(n) + 0.5) / n)
    # wall values: no slip at y = 0, the lid at y = 1
    assert vert["u"].iloc[0] == 0 and vert["u"].iloc[-1] == 1.0
    # the grid has no hole in the cavity
    assert not np.isnan(ref.grid["umag"]).any()
    assert np.nanmax(ref.grid["umag"]) <= 1.0 + 1e-6


@pytest.mark.parametrize("cid", [c for c in SUITE_IDS if c.startswith("cylinder")])
def test_cylinder_reference_has_hole_and_split_lines(cid):
    ref = _committed(cid)
    g = ref.grid
    X, Y = np.meshgrid(g["x"], g["y"])
    r = np.hypot(X - 0.5, Y - 0.5)
    assert np.isnan(g["umag"][r < 0.24]).all()
    assert not np.isnan(g["umag"][r > 0.26]).any()
    vert = ref.profiles[ref.profiles["line"] == "x=0.5"]
    assert np.allclose(vert["x"], 0.5)
    assert not ((vert["y"] > 0.2501) & (vert["y"] < 0.7499)).any()


def test_metrics_recomputed_match_metadata():
    ref = _committed("cavity-re100-n128")
    again = metrics.profile_metrics(ref.profiles, 100)
    for k in ("u_min", "y_umin", "u_ghia_max_dev", "v_ghia_rms_dev"):
        assert again[k] == pytest.approx(ref.metadata["summary"][k], rel=1e-6, abs=1e-9)
    # issue 3's gate value
    assert again["u_ghia_max_dev"] <= 0.01
    assert again["u_ghia_points"] == 17


def test_flagged_ghia_point_skipped():
    ref = _committed("cavity-re400-n64")
    m = metrics.profile_metrics(ref.profiles, 400)
    assert m["v_ghia_skipped"] == [0.9063]
    assert m["v_ghia_points"] == 16 and m["u_ghia_points"] == 17


def test_vertex_refines_extremum():
    c = np.linspace(0, 1, 11)
    f = (c - 0.437) ** 2 - 0.3
    val, at = metrics.extremum(c, f, "min")
    assert at == pytest.approx(0.437) and val == pytest.approx(-0.3)


def test_suite_gates_pass_on_committed_references(tmp_path, monkeypatch):
    # never build from a test: a missing reference must fail, not start icoFoam
    monkeypatch.setenv("HARNESS_OPENFOAM_DIR", str(tmp_path / "no-openfoam"))
    from harness.gates import evaluate_suite
    from harness.runner import Store, run_suite, suite_meta, suite_records
    from harness.suite import load_suite

    for name in ("suites/openfoam_quick.toml", "suites/openfoam.toml"):
        suite = load_suite(name)
        for case in suite.cases:
            _committed(case.label())
        st = Store(tmp_path / "store")
        summary = run_suite(suite, st, progress=False)
        assert not summary.failed, summary.failed
        recs = suite_records(suite, st)
        assert all(r["source"] == "committed reference" for r in recs)
        results = evaluate_suite(suite, recs)
        assert results and all(r["passed"] for r in results), \
            [(r["name"], r["detail"]) for r in results if not r["passed"]]
        from harness.report.openfoam import build

        html = build(suite_meta(suite), recs, results, tmp_path / suite.name)
        text = html.read_text()
        assert "Mesh convergence" in text
        assert list((tmp_path / suite.name).glob("fig*.png"))


def test_reference_list_command(capsys):
    from harness.cli import main

    assert main(["reference", "list"]) == 0
    out = capsys.readouterr().out
    assert "cavity-re1000-n128" in out and "v1912" in out


# ---------------------------------------------------------------- without OpenFOAM
@pytest.fixture
def no_openfoam(monkeypatch, tmp_path):
    monkeypatch.setenv("HARNESS_OPENFOAM_DIR", str(tmp_path / "no-openfoam"))
    assert not env.available()


def test_missing_openfoam_is_one_line(no_openfoam, capsys):
    from harness.cli import main

    for argv in (["reference", "build", "--case", "cavity-re100-n32"],
                 ["reference", "check"]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1
        assert err.startswith("harness: error: OpenFOAM is not installed")
        assert "apt-get install -y openfoam" in err


def test_missing_openfoam_require(no_openfoam):
    with pytest.raises(env.OpenFOAMMissing, match="apt-get install -y openfoam"):
        env.require()


def test_case_without_reference_or_openfoam(no_openfoam):
    from harness.cases import KINDS

    case = KINDS["openfoam"](re=100, n=48)
    with pytest.raises(FileNotFoundError, match="apt-get install -y openfoam"):
        case.run()


def test_case_reads_committed_reference_without_openfoam(no_openfoam):
    from harness.cases import KINDS

    _committed("cavity-re1000-n128")
    rec = KINDS["openfoam"](re=1000, n=128).run()
    assert rec["source"] == "committed reference"
    assert abs(rec["u_min"] - (-0.38289)) <= 0.01
    assert rec["steady_met"] and rec["u_ghia_points"] == 17
    json.dumps(rec)  # plain JSON values


def test_bad_case_ids():
    for bad in ("cavity-100-32", "box-re100-n32", "cavity-re100-n33"):
        with pytest.raises(SpecError):
            parse_case_id(bad)
    assert parse_case_id("cavity-re100-32") == CaseSpec("cavity", 100, 32)


def test_spec_time_step():
    s = CaseSpec("cavity", 1000, 256)
    assert s.delta_t <= spec.COURANT / 256 + 1e-15
    steps = s.check_interval / s.delta_t
    assert abs(steps - round(steps)) < 1e-9
    assert s.nu == pytest.approx(1e-3)


def test_cylinder_geometry():
    g = cylinder_geometry(24)
    inner = np.array(g["vertices"][4:8])[:, :2]
    assert np.allclose(np.hypot(inner[:, 0] - 0.5, inner[:, 1] - 0.5), 0.25)
    # inner vertices at 45 degrees
    assert np.allclose(np.abs(inner - 0.5), 0.25 / math.sqrt(2))
    arcs = [g["edges"][k:k + 4] for k in range(0, len(g["edges"]), 4)]
    assert all(a[0] == "arc" for a in arcs) and len(arcs) == 8
    for a in arcs:
        x, y, _ = a[3]
        assert math.hypot(x - 0.5, y - 0.5) == pytest.approx(0.25)
    assert g["blocks"].count("hex") == 4
    assert cavity_geometry(32)["blocks"][2] == [32, 32, 1]


def test_bin_cells_rounded_and_shuffled():
    n = 8
    j, i = np.divmod(np.arange(n * n), n)
    C = np.column_stack([(i + 0.5) / n, (j + 0.5) / n, np.full(n * n, 0.05)])
    C = np.round(C, 6)  # C is written with few digits
    perm = np.random.default_rng(3).permutation(n * n)
    U = np.column_stack([C[:, 0] + 10 * C[:, 1], -C[:, 0], np.zeros(n * n)])
    prof = sample.cavity_centre_lines(C[perm], U[perm], n)
    vert = prof[prof["line"] == "x=0.5"]
    # mean of columns 3 and 4 at x = 0.4375, 0.5625 -> 0.5 + 10 y
    assert np.allclose(vert["u"].iloc[1:-1], 0.5 + 10 * vert["y"].iloc[1:-1], atol=1e-5)
    with pytest.raises(ValueError):
        sample.bin_cells(C[:-1], n)


def test_run_tool_failure_keeps_log_tail(tmp_path):
    cmd = [sys.executable, "-c", "print('line 1'); print('FOAM FATAL ERROR: broken'); "
                                 "raise SystemExit(3)"]
    with pytest.raises(OpenFOAMRunError) as ei:
        run_tool(cmd, tmp_path, "log.fake")
    assert "exit status 3" in str(ei.value)
    assert "FOAM FATAL ERROR: broken" in ei.value.tail
    assert (tmp_path / "log.fake").is_file()


def test_run_tool_stops_a_diverging_run(tmp_path):
    code = ("import time, sys\n"
            "for k in range(3):\n"
            "    print('Courant Number mean: 0.1 max: %g' % (0.5 * 10 ** k), flush=True)\n"
            "time.sleep(60)\n")
    with pytest.raises(OpenFOAMRunError, match="diverged: Courant number 50"):
        run_tool([sys.executable, "-c", code], tmp_path, "log.div", monitor=True, timeout=30)


def test_run_tool_nan_and_timeout(tmp_path):
    code = "import time; print('Solving for Ux, Initial residual = nan', flush=True); time.sleep(60)"
    with pytest.raises(OpenFOAMRunError, match="NaN"):
        run_tool([sys.executable, "-c", code], tmp_path, "log.nan", monitor=True, timeout=30)
    with pytest.raises(OpenFOAMRunError, match="time-out"):
        run_tool([sys.executable, "-c", "import time; time.sleep(60)"], tmp_path, "log.slow",
                 timeout=1.5)


def test_build_lock(tmp_path):
    d = tmp_path / "cavity-re100-n16"
    with store._lock(d):
        with pytest.raises(store.BuildLocked, match="being built"):
            with store._lock(d):
                pass
    # a stale lock (dead process) is taken over
    (tmp_path / "cavity-re100-n16.lock").write_text("999999999")
    with store._lock(d):
        pass
    assert not (tmp_path / "cavity-re100-n16.lock").exists()


def test_record_failure(tmp_path):
    err = OpenFOAMRunError("icoFoam: exit status 1", tmp_path / "log.icoFoam.000", "tail text")
    p = store.record_failure(CaseSpec("cavity", 100, 16), err, tmp_path)
    info = json.loads(p.read_text())
    assert info["status"] == "failed" and info["log_tail"] == "tail text"


# ---------------------------------------------------------------- with OpenFOAM
@pytest.fixture(scope="module")
def coarse_cavity(tmp_path_factory):
    if REASON:
        pytest.skip(REASON)
    root = tmp_path_factory.mktemp("of")
    ref = store.build_reference(CaseSpec("cavity", 100, 16, end_time=2.0),
                                out_root=root / "refs", work=root / "work")
    return ref, root


@needs_openfoam
def test_coarse_cavity_end_to_end(coarse_cavity):
    ref, root = coarse_cavity
    m = ref.metadata
    assert ref.path.name == "cavity-re100-n16-t2"
    assert m["steady"]["stopped_by"] == "fixed end time" and m["end_time"] == 2.0
    assert m["mesh"]["checkMesh"]["ok"] and m["openfoam"]["version"].startswith("v")
    assert [c["cmd"].split()[0] for c in m["commands"]][:3] == ["blockMesh", "checkMesh",
                                                                "icoFoam"]
    assert np.isfinite(ref.profiles[["u", "v"]].to_numpy()).all()
    # the primary vortex is there: u < 0 below the centre
    assert -0.25 < m["summary"]["u_min"] < -0.1
    assert (root / "work" / "cavity-re100-n16-t2" / "log.icoFoam.000").is_file()


@needs_openfoam
def test_line_sampling_is_the_line_asked_for(coarse_cavity):
    """The sets function object samples exactly the segment requested (singleGraph did not)."""
    ref, root = coarse_cavity
    case_dir = root / "work" / ref.case_id
    t = ref.metadata["steady"]["end_time"]
    tname = f"{t:g}"
    got = sample.sample_line(case_dir, tname, (0.3, 0.1), (0.3, 0.9), n_points=9)
    assert len(got) == 9
    assert np.allclose(got["x"], 0.3) and np.allclose(got["y"], np.linspace(0.1, 0.9, 9))
    got2 = sample.sample_line(case_dir, tname, (0.15, 0.7), (0.85, 0.7), n_points=8)
    assert np.allclose(got2["y"], 0.7) and np.allclose(got2["x"], np.linspace(0.15, 0.85, 8))
    # values agree with the cell-centre field interpolated to the same points
    from scipy.interpolate import RegularGridInterpolator

    C = sample.read_vector(case_dir, tname, "C")
    U = sample.read_vector(case_dir, tname, "U")
    ux, _ = sample.cavity_grid(C, U, 16)
    c = (np.arange(16) + 0.5) / 16
    interp = RegularGridInterpolator((c, c), ux)
    expect = interp(np.column_stack([got["y"], got["x"]]))
    # cellPoint and bilinear interpolation differ by O(h^2 u''): small away from the lid
    below = got["y"].to_numpy() <= 0.8
    assert np.abs(got["u"].to_numpy() - expect)[below].max() < 0.005
    # the centre line of the reference is on x = 0.5 too, and agrees with cellPoint sampling
    mid = sample.sample_line(case_dir, tname, (0.5, 0.05), (0.5, 0.95), n_points=19)
    y, u, _ = metrics.line(ref.profiles, "x=0.5")
    lo = mid["y"].to_numpy() <= 0.8
    assert np.abs(np.interp(mid["y"], y, u) - mid["u"])[lo].max() < 0.01


@needs_openfoam
def test_coarse_cylinder_end_to_end(tmp_path):
    ref = store.build_reference(CaseSpec("cylinder", 1000, 24, end_time=5.0),
                                out_root=tmp_path / "refs", work=tmp_path / "work")
    m = ref.metadata
    assert m["mesh"]["cells"] == 4 * 24 * 24 and m["mesh"]["checkMesh"]["ok"]
    assert m["courant_max"] < 1.0
    g = ref.grid
    X, Y = np.meshgrid(g["x"], g["y"])
    r = np.hypot(X - 0.5, Y - 0.5)
    assert np.isnan(g["umag"][r < 0.24]).all() and not np.isnan(g["umag"][r > 0.26]).any()
    vert = ref.profiles[ref.profiles["line"] == "x=0.5"]
    assert np.allclose(vert["x"], 0.5)
    assert vert["y"].min() < 0.01 and vert["y"].max() > 0.99
    assert not ((vert["y"] > 0.251) & (vert["y"] < 0.749)).any()
    assert np.isfinite(vert["u"]).all() and vert["u"].max() > 0.9   # the lid


@needs_openfoam
def test_failing_blockmesh_is_recorded(tmp_path):
    from harness.openfoam import run as R
    from harness.openfoam.case import write_case

    s = CaseSpec("cavity", 100, 16, end_time=0.1)
    case_dir = tmp_path / "broken"
    write_case(s, case_dir)
    (case_dir / "system" / "blockMeshDict").write_text("FoamFile { version 2.0; format ascii; "
                                                       "class dictionary; object blockMeshDict; }\n"
                                                       "vertices ( (0 0 0) );\n")
    with pytest.raises(OpenFOAMRunError) as ei:
        R.run_tool(["blockMesh"], case_dir, "log.blockMesh")
    assert "exit status" in str(ei.value) and "FATAL" in ei.value.tail


@needs_openfoam
def test_cli_build_writes_reference(tmp_path, capsys):
    from harness.cli import main

    rc = main(["reference", "build", "--case", "cavity-re100-n16", "--end-time", "1",
               "--root", str(tmp_path / "refs"), "--work", str(tmp_path / "work"), "-q"])
    assert rc == 0, capsys.readouterr()
    assert store.has_reference("cavity-re100-n16-t1", tmp_path / "refs")
    assert main(["reference", "list", "--root", str(tmp_path / "refs")]) == 0
    assert "cavity-re100-n16-t1" in capsys.readouterr().out


@needs_openfoam
def test_reference_check_reproduces_committed(tmp_path, capsys):
    """`harness reference check` rebuilds a committed reference and finds it within 1e-5 U0."""
    from harness.cli import main

    rc = main(["reference", "check", "--case", "cavity-re100-n32", "--work", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "PASS  cavity-re100-n32" in out
    assert (tmp_path / "check" / "refs" / "cavity-re100-n32" / "metadata.json").is_file()
    assert (tmp_path / "check" / "runs" / "cavity-re100-n32" / "log.icoFoam.000").is_file()


# ---------------------------------------------------------------- SPH against OpenFOAM
@pytest.mark.parametrize("cid", ["cavity-re100-n64", "cylinder-re100-n64"])
def test_openfoam_deviation_sees_a_known_offset(cid):
    """The reference sampled at the SPH probe points gives ~0; the same plus 0.01 gives 0.01."""
    from harness.openfoam.metrics import line, openfoam_deviation

    ref = _committed(cid)
    ys = np.linspace(0.0, 1.0, 201)
    cy, cu, _ = line(ref.profiles, "x=0.5")
    cx, _, cv = line(ref.profiles, "y=0.5")
    ok_u, ok_v = np.isfinite(cu), np.isfinite(cv)
    u = np.interp(ys, cy[ok_u], cu[ok_u])
    v = np.interp(ys, cx[ok_v], cv[ok_v])
    g = np.linspace(0.0, 1.0, 51)
    speed = ref.grid["umag"][::2, ::2].astype(float)   # the 101-point grid at every other point
    assert np.allclose(ref.grid["x"][::2], g)
    same = openfoam_deviation(ref, ys, u, ys, v, g, speed)
    assert same["openfoam_ref"] == cid
    for key in ("of_u_rms", "of_v_rms", "of_speed_rms", "err_u_min_of"):
        assert same[key] < 1e-3, (key, same[key])
    off = openfoam_deviation(ref, ys, u + 0.01, ys, v - 0.01, g, speed + 0.01)
    for key in ("of_u_rms", "of_v_rms", "of_speed_rms", "err_u_min_of"):
        assert abs(off[key] - 0.01) < 1e-3, (key, off[key])
    if cid.startswith("cylinder"):
        # the points inside the body are left out: about half the line crosses it
        assert same["of_u_points"] < 120
