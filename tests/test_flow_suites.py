"""The quick ISPH verification suites run end to end with their gates (as in CI)."""
from markupsafe import escape as html_escape
from pathlib import Path

import pytest

from harness.analysis import records_frame
from harness.gates import evaluate_suite
from harness.report import build_report
from harness.runner import Store, run_suite, suite_meta, suite_records
from harness.suite import load_suite

ROOT = Path(__file__).resolve().parent.parent
QUICK = ["taylor_green_quick", "poiseuille_quick", "couette_quick", "hydrostatic_quick",
         "cavity_quick", "cylinder_quick"]


#: CI's two cores: a process pool of two workers, one numba thread each.  Each case
#: is a few thousand particles, too few for numba's threads to pay (serially the
#: tests' CPU time equals their wall time); two cases side by side do.
JOBS = 2


@pytest.mark.parametrize("name", QUICK)
def test_quick_flow_suite_gates_pass(name, tmp_path):
    suite = load_suite(ROOT / "suites" / f"{name}.toml")
    store = Store(tmp_path / "store")
    summary = run_suite(suite, store, jobs=JOBS, progress=False)
    assert not summary.failed, summary.failed
    records = suite_records(suite, store)
    results = evaluate_suite(suite, records)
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


def test_study_of_one_model_gets_one_row_per_case_and_a_dt_figure(tmp_path):
    """A study (one model, dt varied) is tabulated case by case, plotted against the
    step used, and each record carries the shift's diffusion number A U dt / h."""
    suite_file = tmp_path / "study.toml"
    suite_file.write_text('name = "study"\nkind = "taylor_green"\n'
                          '[defaults]\nmodel = "VISC-03"\nn = 12\nt_end = 0.1\n'
                          '[[cases]]\ndt = [0.0, 0.004, 0.002]\n'
                          '[[cases]]\ndt = [0.004, 0.002]\nalpha_scaling = "time"\n')
    suite = load_suite(suite_file)
    store = Store(tmp_path / "store")
    assert not run_suite(suite, store, progress=False).failed
    records = suite_records(suite, store)
    h = 1.3 / 12
    for r in records:
        assert r["shift_number"] == pytest.approx(20.0 * r["dt_used"] / h)
        assert 0.0 <= r["shift_clipped_mean"] <= 1.0
    html = build_report(suite_meta(suite), records, [], tmp_path / "report")
    text = html.read_text()
    assert "VISC-03: one row per case" in text
    assert ">time<" in text and ">step<" in text   # a text parameter, in table and figure
    assert (html.parent / "fig_errors_dt.png").stat().st_size > 1000


def test_failed_cases_are_listed_with_the_parameters_that_tell_them_apart():
    from harness.report.common import failed_section

    base = {"kind": "taylor_green", "model": "VISC-03", "n": 50, "shift_a": 20.0}
    records = [{**base, "case_id": "a", "dt": 0.0, "status": "ok"},
               {**base, "case_id": "b", "dt": 0.002, "status": "failed", "error": "boom"}]
    html = failed_section(records)["blocks"][1]["html"]
    assert ">dt<" in html and ">boom<" in html
    assert ">shift_a<" not in html            # the same in every record: not a column


def test_seed_ensembles_are_reported_by_their_spread(tmp_path):
    """seed is a case field the report was never told about: it is found from the case
    class, and an ensemble over seeds gets min / median / max and the spread per
    (n, model), computed from the records (values checked here by hand)."""
    import re

    import numpy as np

    from harness.report.common import spread_table, varied_params
    from harness.report.flows import METRICS

    base = {"kind": "taylor_green", "status": "ok", "re": 100.0, "t_end": 2.0, "n": 50,
            "amplitude": 1e-6}
    errs = {"VISC-03": [0.010, 0.012, 0.017], "VISC-04": [0.011, 0.013, 0.020]}
    records = [{**base, "case_id": f"{m}-{s}", "model": m, "seed": s,
                "decay_rate_error": e, "l1_velocity_error": 10 * e}
               for m, es in errs.items() for s, e in zip((1, 2, 3), es)]
    df = records_frame(records)
    assert varied_params(df) == ["seed"]
    block = spread_table(df, METRICS["taylor_green"])
    cells = re.findall(r"<td[^>]*>([^<]*)</td>", block["html"])
    spread03 = (0.017 - 0.010) / 0.012
    assert any(np.isclose(float(c), spread03, rtol=1e-2) for c in cells if c.strip()
               and re.fullmatch(r"[-+0-9.e]+", c.strip()))
    html = build_report({"name": "spread", "kind": "taylor_green", "path": "x.toml",
                         "description": "d", "provenance": {}}, records, [], tmp_path / "r")
    text = html.read_text()
    assert "Spread over seeds" in text
    assert "every case: one row per case" in text


def test_cavity_seed_ensembles_get_a_spread_section_and_one_figure_set(tmp_path):
    """A cavity ensemble over seeds (a tiny real run: 16^2, Re = 100, t = 0.3): the report
    tabulates each metric's spread over the seeds and draws the figures of one seed per
    ensemble, not a section per seed."""
    import numpy as np

    text = """name = "cavity_spread_tiny"
kind = "cavity"
description = "tiny"
[defaults]
re = 100.0
t_end = 0.3
n = 16
model = "VISC-03"
[[cases]]
amplitude = 0.0
[[cases]]
amplitude = 1e-6
seed = [1, 2]
"""
    path = tmp_path / "s.toml"
    path.write_text(text)
    suite = load_suite(path)
    store = Store(tmp_path / "store")
    summary = run_suite(suite, store, progress=False)
    assert not summary.failed, summary.failed
    records = suite_records(suite, store)
    assert len(records) == 3
    u_min = {r["seed"]: r["u_min"] for r in records if r["amplitude"] > 0}
    assert u_min[1] != u_min[2]
    html = build_report(suite_meta(suite), records, [], tmp_path / "report")
    page = html.read_text()
    assert "Reproducibility: spread over seeds" in page
    spread = abs(u_min[1] - u_min[2]) / abs(np.median(list(u_min.values())))
    from harness.report.cavity import _spread_section

    frame = _spread_section(records_frame(records))["blocks"][0]["frame"]
    assert len(frame) == 1  # the unperturbed case has no second seed: no row
    assert np.isclose(frame["u_min: spread"].iloc[0], spread, rtol=1e-12)
    assert f"{spread:.2e}" in page
    # sections: the lattice and the perturbed ensemble (one seed drawn), not three
    assert len(list(html.parent.glob("fig_maps_*.png"))) == 2


def test_a_seed_study_without_a_second_seed_per_ensemble_still_reports(tmp_path):
    """The lattice at seed 1 and one perturbed case at seed 2: seed varies, but no
    ensemble has two seeds, so there is no spread table -- and no crash."""
    from harness.report.common import spread_table
    from harness.report.flows import METRICS

    base = {"kind": "taylor_green", "status": "ok", "re": 100.0, "t_end": 2.0, "n": 50,
            "model": "VISC-03"}
    records = [{**base, "case_id": "a", "amplitude": 0.0, "seed": 1,
                "decay_rate_error": 0.01, "l1_velocity_error": 0.1},
               {**base, "case_id": "b", "amplitude": 1e-6, "seed": 2,
                "decay_rate_error": 0.012, "l1_velocity_error": 0.12}]
    assert spread_table(records_frame(records), METRICS["taylor_green"]) is None
    html = build_report({"name": "s", "kind": "taylor_green", "path": "x.toml",
                         "description": "d", "provenance": {}}, records, [], tmp_path / "r")
    assert "Spread over seeds" not in html.read_text()
