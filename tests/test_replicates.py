"""Reruns of a case found in other folders of a store (harness.replicates)."""
import json

from harness.cases import field_names
from harness.replicates import (ROUNDOFF_AMPLITUDE, find_replicates, replicate_key,
                                replicate_runs, spread, tie_width)
from harness.runner import Store


def _record(suite, cid, err, wall, **over):
    r = {f: None for f in field_names("poiseuille")}
    r.update(kind="poiseuille", model="VISC-01", n=20, t_end=1.0, amplitude=0.0,
             seed=0, status="ok", suite=suite, case_id=cid, err=err, solver_wall_s=wall)
    r.update(over)
    return r


def _write(root, rec):
    d = root / rec["suite"]
    d.mkdir(parents=True, exist_ok=True)
    (d / f"{rec['case_id']}.json").write_text(json.dumps(rec))


def test_replicates_differ_only_in_seed_and_a_round_off_start(tmp_path):
    own = _record("main", "a", 0.010, 5.0)
    _write(tmp_path, own)
    _write(tmp_path, _record("rerun", "a", 0.012, 6.0))                      # newer code
    _write(tmp_path, _record("spread", "b", 0.009, 7.0, amplitude=1e-6, seed=1))
    _write(tmp_path, _record("spread", "c", 0.050, 8.0, amplitude=0.5, seed=1))  # disorder
    _write(tmp_path, _record("other", "d", 0.020, 9.0, n=40))                   # another n
    _write(tmp_path, _record("other", "e", 0.020, 9.5, model="VISC-03"))
    _write(tmp_path, _record("failed", "f", 0.020, 9.9, status="failed"))
    _write(tmp_path, _record("copy", "a", 0.010, 5.0))     # the same run copied
    reps = find_replicates(Store(tmp_path), "main", "poiseuille", [own])
    assert sorted(r["suite"] for r in reps) == ["copy", "rerun", "spread"]
    runs = replicate_runs([own], reps, "poiseuille", "err")
    assert [v for _, v in runs["a"]] == [0.010, 0.012, 0.009]     # the copy counted once
    assert spread([0.010, 0.012, 0.009]) == (0.012 - 0.009) / 0.010
    w, cid, k = tie_width(["a"], runs)
    assert (cid, k) == ("a", 3) and abs(w - 0.003) < 1e-15
    assert tie_width(["x"], runs) is None


def test_replicate_key_treats_integer_and_float_fields_alike():
    a = _record("s", "a", 0.0, 1.0, t_end=1)
    b = _record("s", "b", 0.0, 2.0, t_end=1.0, amplitude=ROUNDOFF_AMPLITUDE, seed=3)
    assert replicate_key(a, "poiseuille") == replicate_key(b, "poiseuille") is not None
    assert replicate_key(_record("s", "c", 0.0, 1.0, amplitude=2 * ROUNDOFF_AMPLITUDE),
                         "poiseuille") is None
    assert replicate_key(a, "couette") is None


def test_the_committed_cavity_campaign_finds_its_dx_0005_reruns():
    """The campaign's VISC-01 case at dx = 0.005 was rerun in cavity_rerun and from a
    moved lattice in cavity_rerun_spread (reports/records): the store search finds
    both, and the campaign page's verdict at n = 200 ties by their range, not by the
    15 % measured at dx = 0.025."""
    from pathlib import Path

    import pytest

    from harness import analysis as A
    from harness.report.cavity import GHIA_METRICS, OF_METRICS, _verdict
    from harness.runner import suite_records
    from harness.suite import load_suite

    root = Path(__file__).resolve().parents[1]
    store = Store(root / "reports" / "records")
    if not (store.root / "cavity_rerun").is_dir():
        pytest.skip("no committed rerun records")
    suite = load_suite(root / "suites" / "cavity.toml")
    records = [r for r in suite_records(suite, store)
               if r.get("n") == 200 and r.get("wall_pressure", "adami") == "adami"]
    reps = find_replicates(store, "cavity", "cavity", records)
    runs = replicate_runs(records, reps, "cavity", "err_u_min")
    visc01 = next(r for r in records if r["model"] == "VISC-01")
    suites = [s for s, _ in runs[visc01["case_id"]]]
    assert suites[0] == "cavity" and {"cavity_rerun", "cavity_rerun_spread"} <= set(suites)
    g = A.records_frame(records)
    text = " ".join(b["text"] for b in _verdict(g, False, GHIA_METRICS + OF_METRICS, 1000.0,
                                                 runs=lambda m: replicate_runs(
                                                     records, reps, "cavity", m)))
    assert "the median Err over each case's runs: VISC-01" in text
    assert "The widest range of one case's runs here" in text
    assert "within 15%" not in text
