"""harness compare: two result stores side by side."""
import math

import pytest

from harness import cli
from harness.compare import (CompareError, compare_stores, format_comparison,
                             relative_change)
from harness.runner import Store


def rec(cid, suite="s", status="ok", **metrics):
    base = {"case_id": cid, "suite": suite, "status": status, "model": "VISC-01", "n": 10,
            "err_eq21": 1.0, "err_rel_l2": 0.5, "time_operator_s": 1e-3, "wall_time_s": 0.2,
            "n_pairs": 100, "profile_y": [0.1, 0.2], "provenance": {"git_commit": "x"}}
    base.update(metrics)
    return base


@pytest.fixture
def stores(tmp_path):
    a, b = Store(tmp_path / "a"), Store(tmp_path / "b")
    for r in (rec("same"), rec("err-up"), rec("time-down"), rec("gone"), rec("flip"),
              rec("nan"), rec("zero", err_rel_l2=0.0), rec("other", suite="t")):
        a.write(r)
    for r in (rec("same", err_eq21=1.05, n_pairs=999),          # 5 %: below 10 %; n_pairs not compared
              rec("err-up", err_eq21=3.0),                       # +200 %
              rec("time-down", time_operator_s=5e-4, wall_time_s=0.05),
              rec("new"), rec("flip", status="failed", error="boom"),
              rec("nan", err_eq21=float("nan")), rec("zero", err_rel_l2=1e-9),
              rec("other", suite="t", err_eq21=0.1)):
        b.write(r)
    return tmp_path / "a", tmp_path / "b"


def test_relative_change():
    assert relative_change(2.0, 3.0) == pytest.approx(0.5)
    assert relative_change(-2.0, -3.0) == pytest.approx(-0.5)
    assert relative_change(0.0, 0.0) == 0.0 and relative_change(0.0, 1.0) == math.inf
    assert relative_change(math.nan, math.nan) == 0.0
    assert math.isnan(relative_change(1.0, math.nan))


def test_changes_beyond_the_threshold(stores):
    cmp = compare_stores(*stores, threshold=0.1)
    assert [s.suite for s in cmp.suites] == ["s", "t"]
    s = cmp.suites[0]
    assert s.matched == 6 and s.only_a == ["gone"] and s.only_b == ["new"]
    assert s.status_changed == [("flip", "ok", "failed")]
    got = {(c.case_id, c.metric): c for c in s.changes}
    assert set(got) == {("err-up", "err_eq21"), ("time-down", "time_operator_s"),
                        ("time-down", "wall_time_s"), ("nan", "err_eq21"),
                        ("zero", "err_rel_l2")}
    assert got[("err-up", "err_eq21")].rel == pytest.approx(2.0)
    assert got[("time-down", "wall_time_s")].rel == pytest.approx(-0.75)
    assert got[("err-up", "err_eq21")].kind == "error"
    assert got[("time-down", "time_operator_s")].kind == "time"
    # errors come before times
    kinds = [c.kind for c in s.changes]
    assert kinds == sorted(kinds, key=lambda k: k != "error")
    # a larger threshold keeps only the big ones
    big = compare_stores(*stores, threshold=1.0).suites[0]
    assert {(c.case_id, c.metric) for c in big.changes} == {
        ("err-up", "err_eq21"), ("nan", "err_eq21"), ("zero", "err_rel_l2")}


def test_suite_filter_and_errors(stores, tmp_path):
    only = compare_stores(*stores, suite="t")
    assert [s.suite for s in only.suites] == ["t"] and len(only.changes) == 1
    with pytest.raises(CompareError, match="no records in"):
        compare_stores(*stores, suite="nope")
    with pytest.raises(CompareError, match="no such result store"):
        compare_stores(stores[0], tmp_path / "missing")
    with pytest.raises(CompareError, match="must be >= 0"):
        compare_stores(*stores, threshold=-1)
    (tmp_path / "empty").mkdir()
    with pytest.raises(CompareError, match="no suite in common"):
        compare_stores(stores[0], tmp_path / "empty")


def test_text_table(stores):
    text = format_comparison(compare_stores(*stores))
    assert "suite s: 6 cases in both, 1 only in A, 1 only in B; 3 error and 2 time" in text
    assert "errors changed:" in text and "times changed:" in text
    line = next(x for x in text.splitlines() if "err-up" in x)
    assert "err_eq21" in line and "+200.0%" in line
    assert "status changed:" in text and "only in A: gone" in text
    assert "suite t:" in text


def test_cli_compare(stores, capsys):
    a, b = map(str, stores)
    assert cli.main(["compare", a, b, "--threshold", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "err-up" in out and "time-down" in out and "wall_time_s" in out
    assert "time_operator_s" not in out  # -50 % is not beyond 50 %
    assert cli.main(["compare", a, b, "--suite", "t"]) == 0
    out = capsys.readouterr().out
    assert "suite t:" in out and "suite s:" not in out
    assert cli.main(["compare", a, a]) == 0
    assert "no error or time changed by more than 10%" in capsys.readouterr().out
    assert cli.main(["compare", a, a + "-missing"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("harness: error: ") and err.strip().count("\n") == 0


def test_a_stale_record_is_listed_not_compared(tmp_path):
    """A hydrostatic record from before ``wall_prediction`` (no such field: it ran the
    walls at u_w) has the id of the default's case; against a new record of that id it
    is a different scheme, so compare lists it as "stale" instead of reporting its
    changed errors.  A Couette record without the field is the same scheme (no body
    force) and is compared."""
    a, b = Store(tmp_path / "a"), Store(tmp_path / "b")
    for kind in ("hydrostatic", "couette"):
        a.write(rec(kind, kind=kind))
        b.write(rec(kind, kind=kind, wall_prediction="body_force", err_eq21=3.0))
    (s,) = compare_stores(tmp_path / "a", tmp_path / "b").suites
    assert s.status_changed == [("hydrostatic", "stale", "ok")]
    assert [(c.case_id, c.metric) for c in s.changes] == [("couette", "err_eq21")]
