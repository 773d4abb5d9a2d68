"""Reruns of a case found in other folders of a store (harness.replicates)."""
import json

from harness.cases import field_names
from harness.replicates import (ROUNDOFF_AMPLITUDE, find_replicates, replicate_groups,
                                replicate_key, replicate_runs, spread, tie_width)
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
    assert "Err of the median u_min over each case's runs: " in text
    assert "The widest range of u_min over one case's runs here" in text
    assert "within 15%" not in text


def test_seeds_within_a_suite_are_not_reruns_and_identical_reruns_tie_by_the_usual_rule():
    """Two seeds of one suite are its own ensemble, not reruns of each other; a rerun
    that reproduced its case exactly gives a width of 0, and the ranking then falls back
    to its usual relative tie instead of ranking on any difference."""
    from harness.report.ranking import TIE, rank_blocks

    a = _record("ens", "a", 0.010, 5.0, amplitude=1e-6, seed=1)
    b = _record("ens", "b", 0.014, 6.0, amplitude=1e-6, seed=2)
    assert replicate_groups([a, b], [], "poiseuille") == {}
    assert replicate_groups([a, b], [dict(a, suite="other", solver_wall_s=7.0)],
                            "poiseuille").keys() == {"a", "b"}
    recs = [_record("s", f"{m}{n}", e, 1.0 + i, model=m, n=n)
            for i, (m, n, e) in enumerate([("VISC-01", 10, 0.04), ("VISC-01", 20, 0.010),
                                           ("VISC-03", 10, 0.05),
                                           ("VISC-03", 20, 0.010 * (1 + 0.5 * TIE))])]
    for r in recs:
        r["err_rel_l2_t0p1"] = r["err"]
    same = dict(recs[1], suite="rerun", solver_wall_s=99.0, case_id="VISC-0120")
    (row,) = rank_blocks(recs, "poiseuille", [same]).to_dict("records")
    assert "widest range" in row["block"] and row["best"] == "VISC-01 ≈ VISC-03 (tied)"


def test_the_rerun_suite_page_lists_the_runs_and_draws_them(tmp_path):
    """harness report on the committed cavity_rerun records: the page has the reruns
    table with each run's commit and the figure of every run's u(0.5, y)."""
    from pathlib import Path

    import pytest

    from harness.cli import main

    root = Path(__file__).resolve().parents[1]
    if not (root / "reports" / "records" / "cavity_rerun").is_dir():
        pytest.skip("no committed rerun records")
    main(["report", str(root / "suites" / "cavity_rerun.toml"), "--store",
          str(root / "reports" / "records"), "--reports", str(tmp_path)])
    html = (tmp_path / "cavity_rerun" / "index.html").read_text()
    assert "Reruns of these cases in other suites" in html
    assert "cavity_rerun_spread: " in html and "commits" in html
    assert list((tmp_path / "cavity_rerun").glob("fig_reruns_*.png"))
