"""The quick ISPH verification suites run end to end with their gates (as in CI)."""
from markupsafe import escape as html_escape
from pathlib import Path

import pytest

from harness.analysis import records_frame
from harness.gates import evaluate_all
from harness.report import build_report
from harness.runner import Store, run_suite, suite_meta, suite_records
from harness.suite import load_suite

ROOT = Path(__file__).resolve().parent.parent
QUICK = ["taylor_green_quick", "poiseuille_quick", "couette_quick", "hydrostatic_quick",
         "cavity_quick", "cylinder_quick"]


@pytest.mark.parametrize("name", QUICK)
def test_quick_flow_suite_gates_pass(name, tmp_path):
    suite = load_suite(ROOT / "suites" / f"{name}.toml")
    store = Store(tmp_path / "store")
    summary = run_suite(suite, store, progress=False)
    assert not summary.failed, summary.failed
    records = suite_records(suite, store)
    results = evaluate_all(suite.gates, records_frame(records))
    assert results and all(r["passed"] for r in results), results
    html = build_report(suite_meta(suite), records, results, tmp_path / "report")
    text = html.read_text()
    for r in results:
        assert str(html_escape(r["name"])) in text  # escaped as Jinja does
    for png in html.parent.glob("*.png"):
        assert png.stat().st_size > 1000
    if suite.kind == "cavity":
        # the verdict names the model the records rank first, and every figure of Section 5
        df = records_frame(records)
        key = "err_u_min_of" if df["cylinder"].any() else "err_u_min"
        finest = df[df["n"] == df["n"].max()]
        best = finest.loc[finest[key].idxmin(), "model"]
        assert f"best model by Err(u_min) is {best}" in text
        for fig in ("vectors", "maps", "lines", "err", "history"):
            assert list(html.parent.glob(f"fig_{fig}_*.png")), fig
