"""Suite parsing, the store, resumption, gates and the CLI's error handling."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from harness import cli
from harness.analysis import records_frame
from harness.gates import evaluate_all
from harness.runner import Store, run_suite, suite_records
from harness.suite import SuiteError, load_suite
from conftest import tiny_suite

ROOT = Path(__file__).resolve().parent.parent

TINY = tiny_suite()


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_cartesian_product_and_dedup(tmp_path):
    s = load_suite(write(tmp_path, TINY))
    assert s.name == "tiny" and len(s.cases) == 8
    # a uniform case ignores the amplitude: listing two gives one case
    s2 = load_suite(write(tmp_path, TINY.replace('layout = ["uniform", "disordered"]',
                                                 'layout = "uniform"\namplitude = [0.5, 1.0]')))
    assert len(s2.cases) == 4
    assert s.ids() == load_suite(write(tmp_path, TINY, "t.toml")).ids()  # stable ids


@pytest.mark.parametrize("change,message", [
    (('n = [10, 20]', 'n = [10, -4]'), "cases[0]: n = -4: particles per side must be >= 2"),
    (('model = ["VISC-01", "VISC-03"]', 'model = ["VISC-01", "VISC-9"]'), "model = 'VISC-9'"),
    (('layout = ["uniform", "disordered"]', 'layot = "uniform"'), "cases[0].layot: unknown parameter"),
    (('n = [10, 20]', 'n = [10, "20"]'), "cases[0].n = '20': expected int"),
    (('kind = "patch"', 'kind = "cavity3"'), "kind = 'cavity3'"),
    (('name = "tiny"', 'name = "tiny"\ncolour = 1'), "unknown top-level key 'colour'"),
    (('n = [10, 20]', 'n = [10, 20'), "invalid TOML"),
    (('type = "less_than"', 'type = "lesser"'), "gates[0].type = 'lesser'"),
    (('why = "test"', ''), "gates[0].why: required string missing"),
    (('metric = "err_eq21"', 'metric = "err_eq21"\nfactr = 2.0'), "unknown key 'factr'"),
])
def test_malformed_suites_name_file_key_and_value(tmp_path, change, message):
    p = write(tmp_path, TINY.replace(*change))
    with pytest.raises(SuiteError) as err:
        load_suite(p)
    text = str(err.value)
    assert message in text and str(p) in text and "\n" not in text


def test_cli_malformed_suite_one_line_exit_2(tmp_path):
    p = write(tmp_path, TINY.replace("n = [10, 20]", "n = [0]"))
    proc = subprocess.run([sys.executable, "-m", "harness", "run", str(p), "--store",
                           str(tmp_path / "st")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr
    assert proc.stderr.startswith("harness: error: ") and "n = 0" in proc.stderr


def test_cli_missing_suite_file(tmp_path, capsys):
    assert cli.main(["gate", str(tmp_path / "nope.toml")]) == 2
    assert "no such suite file" in capsys.readouterr().err


def test_store_resume_and_force(tmp_path):
    s = load_suite(write(tmp_path, TINY))
    store = Store(tmp_path / "st")
    first = run_suite(s, store, progress=False)
    assert (first.ok, first.skipped) == (8, 0)
    files = sorted((tmp_path / "st" / "tiny").glob("*.json"))
    assert len(files) == 8 and not list((tmp_path / "st" / "tiny").glob(".tmp-*"))
    # a killed run = some records missing: only those are recomputed
    files[0].unlink()
    files[1].unlink()
    stamp = files[2].stat().st_mtime_ns
    again = run_suite(s, store, progress=False)
    assert (again.ok, again.skipped) == (2, 6)
    assert files[2].stat().st_mtime_ns == stamp
    assert run_suite(s, store, force=True, progress=False).ok == 8


def test_failed_case_is_recorded_and_retried(tmp_path, monkeypatch):
    s = load_suite(write(tmp_path, TINY))
    store = Store(tmp_path / "st")
    from harness.cases import patch

    real = patch.run

    def flaky(case):
        if case.n == 20 and case.model == "VISC-03":
            raise FloatingPointError("diverged")
        return real(case)

    monkeypatch.setattr(patch, "run", flaky)
    summary = run_suite(s, store, progress=False)
    assert summary.ok == 6 and len(summary.failed) == 2
    bad = [r for r in store.records("tiny") if r["status"] == "failed"]
    assert len(bad) == 2 and "diverged" in bad[0]["error"]
    monkeypatch.setattr(patch, "run", real)
    assert run_suite(s, store, progress=False).ok == 2  # only the failed ones rerun


def test_process_pool_gives_the_same_errors(tmp_path):
    s = load_suite(write(tmp_path, TINY))
    serial, pooled = Store(tmp_path / "a"), Store(tmp_path / "b")
    run_suite(s, serial, progress=False)
    run_suite(s, pooled, jobs=2, progress=False)
    key = lambda r: r["case_id"]
    a = sorted(serial.records("tiny"), key=key)
    b = sorted(pooled.records("tiny"), key=key)
    assert [r["case_id"] for r in a] == [r["case_id"] for r in b]
    for ra, rb in zip(a, b):
        assert ra["err_eq21"] == rb["err_eq21"]


def test_quick_patch_gates_pass_and_an_impossible_gate_fails(tmp_path):
    """The CI version of the patch suite's gates (harness gate suites/patch_quick.toml)."""
    suite = load_suite(ROOT / "suites" / "patch_quick.toml")
    store = Store(tmp_path / "st")
    run_suite(suite, store, progress=False)
    df = records_frame(suite_records(suite, store))
    results = evaluate_all(suite.gates, df)
    assert len(results) == 4
    assert all(r["passed"] for r in results), results
    # the same gates with an impossible threshold fail
    text = (ROOT / "suites" / "patch_quick.toml").read_text().replace("min = 0.8", "min = 5.0")
    harder = load_suite(write(tmp_path, text, "hard.toml"))
    res = evaluate_all(harder.gates, df)
    assert [r["passed"] for r in res] == [True, False, True, True]


def test_gate_without_matching_records_fails(tmp_path):
    s = load_suite(write(tmp_path, TINY.replace('where = { layout = "disordered" }',
                                                'where = { layout = "hexagonal" }')))
    res = evaluate_all(s.gates, records_frame([{"model": "VISC-01", "n": 10, "dim": 2,
                                                "layout": "uniform", "err_eq21": 1.0,
                                                "status": "ok"}]))
    assert res[0]["passed"] is False and "no records" in res[0]["detail"]


def test_cli_gate_exit_codes(tmp_path, capsys):
    p = write(tmp_path, TINY)
    st = str(tmp_path / "st")
    assert cli.main(["gate", str(p), "--store", st]) == 0
    assert "PASS" in capsys.readouterr().out
    hard = write(tmp_path, TINY.replace('b = { model = "VISC-01" }',
                                        'b = { model = "VISC-01" }\nfactor = 1e-9'), "h.toml")
    assert cli.main(["gate", str(hard), "--store", st]) == 1
    assert "FAIL" in capsys.readouterr().out


def test_every_subcommand_has_help():
    for sub in ("run", "report", "gate", "list"):
        proc = subprocess.run([sys.executable, "-m", "harness", sub, "--help"],
                              capture_output=True, text=True)
        assert proc.returncode == 0 and "usage: harness " + sub in proc.stdout


def test_records_are_plain_json(tmp_path):
    s = load_suite(write(tmp_path, TINY))
    store = Store(tmp_path / "st")
    run_suite(s, store, progress=False)
    rec = json.loads(next((tmp_path / "st" / "tiny").glob("*.json")).read_text())
    for key in ("case_id", "model", "n", "err_eq21", "time_operator_s", "provenance",
                "profile_y", "status", "wall_time_s"):
        assert key in rec


def test_best_max_gate_takes_the_best_row(tmp_path):
    text = TINY.replace('type = "less_than"', 'type = "best_max"').replace(
        'a = { model = "VISC-03" }\nb = { model = "VISC-01" }', "max = 0.5")
    s = load_suite(write(tmp_path, text))
    rows = [{"model": m, "n": 10, "dim": 2, "layout": "disordered", "err_eq21": e,
             "status": "ok"} for m, e in (("VISC-01", 2.0), ("VISC-03", 0.1))]
    res = evaluate_all(s.gates, records_frame(rows))
    assert res[0]["passed"] and "VISC-03" in res[0]["detail"]
    rows[1]["err_eq21"] = 0.9
    assert not evaluate_all(s.gates, records_frame(rows))[0]["passed"]


BEST_DECREASING = """
[[gates]]
name = "best decreasing"
type = "best_decreasing"
why = "test"
metric = "err_eq21"
rank_where = { n = 20 }
"""


def _series_rows(series, n=(10, 20, 40), **extra):
    """Patch-like records: {model: [metric values at n...]}, optional rank values."""
    return [{"model": m, "n": k, "dim": 2, "layout": "uniform", "err_eq21": e,
             "status": "ok", **{key: vals[m][i] for key, vals in extra.items()}}
            for m, values in series.items() for i, (k, e) in enumerate(zip(n, values))]


def test_best_decreasing_gate_ranks_first_then_checks_only_that_model(tmp_path):
    """The issue's "for the best model, errors decreasing with resolution": the best
    model is fixed by rank_where (here the smallest error at n = 20); another
    model's clean convergence cannot make the gate pass."""
    s = load_suite(write(tmp_path, tiny_suite(gate=False) + BEST_DECREASING))
    ok = {"VISC-03": [0.3, 0.1, 0.05], "VISC-01": [1.0, 0.5, 0.2]}
    res = evaluate_all(s.gates, records_frame(_series_rows(ok)))[0]
    assert res["passed"] and "VISC-03" in res["detail"] and "0.3, 0.1, 0.05" in res["detail"]
    # VISC-03 is still the best at n = 20 but rises at n = 40: fails, although
    # VISC-01 decreases
    rises = {"VISC-03": [0.3, 0.1, 0.15], "VISC-01": [1.0, 0.5, 0.2]}
    res = evaluate_all(s.gates, records_frame(_series_rows(rises)))[0]
    assert not res["passed"] and "VISC-03" in res["detail"]
    # no rows at the ranking resolution: fails, never passes by default
    res = evaluate_all(s.gates, records_frame([r for r in _series_rows(ok) if r["n"] != 20]))[0]
    assert not res["passed"] and "no records to rank" in res["detail"]
    bad = tiny_suite(gate=False) + BEST_DECREASING.replace("rank_where = { n = 20 }\n", "")
    with pytest.raises(SuiteError, match="missing key 'rank_where'"):
        load_suite(write(tmp_path, bad, "bad.toml"))
    # the gate chooses the model itself: a model in where is a spec error
    bad = tiny_suite(gate=False) + BEST_DECREASING + 'where = { model = "VISC-01" }\n'
    with pytest.raises(SuiteError, match="where.model"):
        load_suite(write(tmp_path, bad, "bad2.toml"))


def test_best_decreasing_ranks_by_rank_metric_and_respects_where_and_ties(tmp_path):
    gate = BEST_DECREASING + 'rank_metric = "rank"\nwhere = { layout = "uniform" }\n'
    s = load_suite(write(tmp_path, tiny_suite(gate=False) + gate))
    series = {"VISC-03": [0.3, 0.1, 0.15], "VISC-01": [1.0, 0.5, 0.2]}
    # by err_eq21 VISC-03 would be best (and fail); by rank VISC-01 is, and passes
    rank = {"VISC-03": [9, 9, 9], "VISC-01": [1, 1, 1]}
    res = evaluate_all(s.gates, records_frame(_series_rows(series, rank=rank)))[0]
    assert res["passed"] and "VISC-01" in res["detail"] and "VISC-03" not in res["detail"]
    # where drops rows: a disordered row of VISC-01 that rises is not in its series
    rows = _series_rows(series, rank=rank) + [
        {"model": "VISC-01", "n": 40, "dim": 2, "layout": "disordered", "err_eq21": 9.0,
         "rank": 1, "status": "ok"}]
    assert evaluate_all(s.gates, records_frame(rows))[0]["passed"]
    # a NaN rank value fails rather than dropping that model from the candidates
    nan_rank = {"VISC-03": [9, float("nan"), 9], "VISC-01": [1, 1, 1]}
    res = evaluate_all(s.gates, records_frame(_series_rows(series, rank=nan_rank)))[0]
    assert not res["passed"] and "have no rank" in res["detail"]
    # within the tie both count as best, and VISC-03's rise fails the gate
    s_tie = load_suite(write(tmp_path, tiny_suite(gate=False) + gate + "tie = 0.15\n", "t.toml"))
    close = {"VISC-03": [1.1, 1.1, 1.1], "VISC-01": [1, 1, 1]}
    res = evaluate_all(s_tie.gates, records_frame(_series_rows(series, rank=close)))[0]
    assert not res["passed"] and "not ranked" in res["detail"] and "VISC-03" in res["detail"]
    apart = {"VISC-03": [1.2, 1.2, 1.2], "VISC-01": [1, 1, 1]}
    assert evaluate_all(s_tie.gates, records_frame(_series_rows(series, rank=apart)))[0]["passed"]


def test_gates_fail_on_a_series_with_a_hole_given_the_suites_cases(tmp_path):
    """A case the gate covers that has not run yet, or failed, must not leave a
    shorter series that passes on the points left (harness gate --no-run on an
    unfinished store, a diverged run)."""
    from harness.gates import evaluate_suite

    gate = """
[[gates]]
name = "decreasing"
type = "decreasing"
why = "test"
metric = "err_eq21"
where = { layout = "uniform" }
by = ["model"]
"""
    text = tiny_suite(gate=False).replace("n = [10, 20]", "n = [10, 20, 40]") + gate
    s = load_suite(write(tmp_path, text))
    ids = {(c.model, c.n, c.layout): cid for c, cid in zip(s.cases, s.ids())}

    def records(values, status=None):
        out = []
        for (model, n, layout), cid in ids.items():
            v = values[model][[10, 20, 40].index(n)]
            if layout != "uniform" or v is None:
                continue
            out.append({"case_id": cid, "model": model, "n": n, "dim": 2, "layout": layout,
                        "err_eq21": v, "status": (status or {}).get((model, n), "ok")})
        return out

    full = {"VISC-01": [0.4, 0.2, 0.1], "VISC-03": [0.3, 0.1, 0.05]}
    assert evaluate_suite(s, records(full))[0]["passed"]
    # without the suite's cases the old behaviour: two points pass
    short = {"VISC-01": [0.4, 0.2, None], "VISC-03": [0.3, 0.1, 0.05]}
    assert evaluate_all(s.gates, records_frame(records(short)))[0]["passed"]
    res = evaluate_suite(s, records(short))[0]
    assert not res["passed"] and "incomplete: no record yet for 1 of the 6 cases" in res["detail"]
    res = evaluate_suite(s, records(full, status={("VISC-01", 40): "failed"}))[0]
    assert not res["passed"] and "failed: 1 of the 6 cases it covers" in res["detail"]
    # a rising series and a duplicated n fail on their own
    rises = {"VISC-01": [0.4, 0.2, 0.3], "VISC-03": [0.3, 0.1, 0.05]}
    assert not evaluate_suite(s, records(rises))[0]["passed"]
    dup = records(full) + [{**records(full)[0], "case_id": "x"}]
    res = evaluate_all(s.gates, records_frame(dup))[0]
    assert not res["passed"] and "several rows at one n" in res["detail"]


def test_order_min_gate_fails_below_its_order():
    from harness.gates import evaluate
    from harness.suite import Gate

    g = Gate(name="o", type="order_min", why="t", params={"metric": "e", "min": 1.9,
                                                           "by": ["model"], "vs": "dx"})
    rows = [{"model": "A", "n": n, "dx": 1.0 / n, "e": e, "status": "ok"}
            for n, e in ((10, 1e-2), (20, 2.5e-3), (40, 6.25e-4))]
    assert evaluate(g, records_frame(rows))["passed"]            # order 2
    rows[2]["e"] = 1.25e-3                                        # order 1 at the end
    res = evaluate(g, records_frame(rows))
    assert not res["passed"] and "(min 1.9)" in res["detail"]


def test_gate_fails_when_a_matching_record_lacks_the_metric(tmp_path):
    """A missing value (e.g. no reference to compare with) must not be skipped silently."""
    text = TINY.replace('type = "less_than"', 'type = "best_max"').replace(
        'a = { model = "VISC-03" }\nb = { model = "VISC-01" }', "max = 0.5")
    s = load_suite(write(tmp_path, text))
    rows = [{"model": m, "n": 10, "dim": 2, "layout": "disordered", "err_eq21": e,
             "status": "ok"} for m, e in (("VISC-01", 0.1), ("VISC-03", None))]
    res = evaluate_all(s.gates, records_frame(rows))
    assert not res[0]["passed"] and "1 of 2 matching records have no err_eq21" in res[0]["detail"]


def test_id_neutral_field_keeps_committed_ids_and_counts_when_set():
    """A field added later (alpha_scaling) leaves the ids of the committed campaign
    records alone at its default, so they are not recomputed, and changes the id
    when set; records that predate it read back with the default."""
    from harness.cases import case_id
    from harness.cases.cavity import CavityCase

    root = Path(__file__).resolve().parents[1]
    store = root / "reports" / "records"
    case = CavityCase(model="VISC-01", n=40, re=1000.0, t_end=40.0)
    assert (store / "cavity" / f"{case_id(case)}.json").exists()
    for later in (dict(alpha_scaling="time"), dict(shift_carry=2), dict(amplitude=1e-6),
                  dict(amplitude=1e-6, seed=2)):
        assert case_id(CavityCase(model="VISC-01", n=40, re=1000.0, t_end=40.0,
                                  **later)) != case_id(case), later
    suite = load_suite(root / "suites" / "cavity.toml")
    old = [r for r in suite_records(suite, Store(store)) if r["n"] == 40]
    assert old and all(r["alpha_scaling"] == "step" and r["amplitude"] == 0.0
                       and r["seed"] == 1 for r in old)


def test_cli_output_cut_short_by_a_pipe_gives_no_traceback():
    """harness list ... | head -1: the reader closes the pipe early; no traceback."""
    suite = Path(__file__).resolve().parent.parent / "suites" / "patch.toml"  # 384 cases
    proc = subprocess.run(f'"{sys.executable}" -m harness list "{suite}" | head -1',
                          shell=True, capture_output=True, text=True, timeout=120)
    assert proc.stdout.count("\n") == 1
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr, proc.stderr


def test_every_committed_record_keeps_its_id():
    """Each committed record's own fields give back the id it is stored under, and
    that id is one of its suite's current cases: a change to a case class or a
    default (a field renamed, a default moved, a base class) that would make the
    runner recompute finished campaign cases, or drop them from the committed
    reports, fails here first.  No committed record may be stale either (run before
    a scheme change of its kind that kept the ids, see ``id_neutral``'s
    ``recorded_in``): the reports would silently leave it out."""
    import dataclasses

    from harness.cases import KINDS, case_id
    from harness.cases.base import stale_record

    suites = {s.name: s for s in map(load_suite, sorted((ROOT / "suites").glob("*.toml")))}
    checked = 0
    for folder in sorted(p for p in (ROOT / "reports" / "records").iterdir() if p.is_dir()):
        ids = set(suites[folder.name].ids())
        for f in sorted(folder.glob("*.json")):
            rec = json.loads(f.read_text())
            cls = KINDS[rec["kind"]]
            names = {x.name for x in dataclasses.fields(cls)}
            case = cls(**{k: v for k, v in rec.items() if k in names})
            assert case_id(case) == rec["case_id"] == f.stem, f
            assert f.stem in ids, f"{f}: not a case of suites/{folder.name}"
            assert not stale_record(cls, rec), f"{f}: from before a scheme change; rerun it"
            checked += 1
    assert checked > 200  # the campaign and study records are all there


def test_list_shows_how_far_an_unfinished_case_got(tmp_path, capsys):
    """A long case killed mid-run has no record yet but a checkpoint: ``harness list``
    says where it will resume, and a damaged checkpoint is named, not a traceback."""
    import numpy as np

    from harness.cases import case_id
    from harness.cases.cavity import CavityCase

    path = write(tmp_path, 'name = "cav"\nkind = "cavity"\n[[cases]]\n'
                           'model = ["VISC-01", "VISC-03"]\nn = 20\nre = 100.0\nt_end = 10.0\n')
    ck = tmp_path / "st" / "cav" / ".checkpoints"
    ck.mkdir(parents=True)
    cid = case_id(CavityCase(model="VISC-01", n=20, re=100.0, t_end=10.0))
    np.savez(ck / f"{cid}.npz", step=1234, t=2.5)
    bad = case_id(CavityCase(model="VISC-03", n=20, re=100.0, t_end=10.0))
    (ck / f"{bad}.npz").write_bytes(b"not an npz")
    assert cli.main(["list", str(path), "--store", str(tmp_path / "st")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"missing  {cid}  (checkpoint at step 1234, t = 2.5 of 10)"
    assert out[1].startswith(f"missing  {bad}  (checkpoint ") and "unreadable" in out[1]
    # a checkpoint with CPU time: its pace and what is left (0.5 s per step over the
    # 1000 steps timed; 3702 steps of dt = 2.5 / 1234 to t = 10: 1851 s)
    np.savez(ck / f"{cid}.npz", step=1234, t=2.5, cpu_s=500.0, timers_from_step=234)
    assert cli.main(["list", str(path), "--store", str(tmp_path / "st")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == (f"missing  {cid}  (checkpoint at step 1234, t = 2.5 of 10; "
                      "0.5 s of CPU per step, about 0.5 h of CPU left)")
