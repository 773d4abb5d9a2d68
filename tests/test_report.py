"""The HTML report of a patch suite, built from a small set of real records."""
import dataclasses
import html
import re

import numpy as np
import pytest

from harness.cases import PatchCase, case_id
from harness.reference import paper_table
from harness.report import build_report

MODELS = ("VISC-01", "VISC-02", "VISC-03", "VISC-04")
FAILED_ID = "VISC-04-disordered-a1-n10-failedcase0"

SUITE = {
    "name": "patch-small", "kind": "patch", "path": "suites/patch-small.toml",
    "description": "Patch test of Section 4 at two resolutions (test suite).",
    "provenance": {"git_commit": "0123abcd", "python": "3.x", "numpy": "x", "numba": "x",
                   "scipy": "x", "host": "testhost", "date": "2025-01-01T00:00:00"},
}
GATES = [
    {"name": "gate_visc03_beats_visc01", "type": "ranking", "why": "VISC-03 is corrected",
     "passed": True, "detail": "ok"},
    {"name": "gate_uniform_order_visc03", "type": "order", "why": "second order on a lattice",
     "passed": False, "detail": "k = 0.9 < 1.5"},
]


@pytest.fixture(scope="module")
def records():
    out = []
    for n in (20, 40):
        for model in MODELS:
            for layout in ("uniform", "disordered"):
                c = PatchCase(model=model, n=n, layout=layout, repeats=1)
                out.append({"kind": "patch", **dataclasses.asdict(c), "case_id": case_id(c),
                            "suite": SUITE["name"], "status": "ok", "wall_time_s": 0.1,
                            **c.run()})
    out.append({"kind": "patch", "model": "VISC-04", "n": 10, "layout": "disordered",
                "amplitude": 1.0, "h_factor": 1.3, "kernel": "cubic", "boundary": "padded",
                "dim": 2, "seed": 1, "case_id": FAILED_ID, "suite": SUITE["name"],
                "status": "failed", "error": "LinAlgError: singular matrix <synthetic>",
                "wall_time_s": 0.0})
    return out


@pytest.fixture(scope="module")
def report(records, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    path = build_report(SUITE, records, GATES, out)
    return path, path.read_text(encoding="utf-8")


def test_index_html_is_written(report):
    path, page = report
    assert path.name == "index.html" and path.exists()
    assert page.lstrip().lower().startswith("<!doctype html>")
    assert "http://" not in page and "https://" not in page  # opens offline


def test_every_image_is_a_png_next_to_the_page(report):
    path, page = report
    srcs = re.findall(r'<img[^>]*\bsrc="([^"]+)"', page)
    assert len(srcs) >= 5  # Figures 2-6 analogues
    for src in srcs:
        assert "/" not in src and src.endswith(".png")
        f = path.parent / src
        assert f.is_file() and f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_page_content(report):
    _, page = report
    text = html.unescape(page)
    for needle in ("Table 1", "Table 2", "Table 3", "Main comparison", "Formula audit",
                   "Provenance", "0123abcd", SUITE["description"]):
        assert needle in text
    note = paper_table(1).query("note != ''")["note"].iloc[0]
    assert note and note in text
    for g in GATES:
        assert g["name"] in text
    assert "Failed cases" in text and FAILED_ID in text
    assert "singular matrix <synthetic>" in text and "<synthetic>" not in page  # escaped


def test_failed_record_is_excluded_from_the_physics(report):
    _, page = report
    # the failed case (n = 10) shows up only in the failed-cases table
    assert page.count(FAILED_ID) == 1


def test_missing_records_skip_figures_with_a_sentence(report):
    _, text = report
    assert "figure skipped" in text  # no amplitude sweep / truncated / h / kernel records


def test_unknown_kind_raises(tmp_path, records):
    with pytest.raises(ValueError, match="kind"):
        build_report({**SUITE, "kind": "cavity-flow-xyz"}, records, GATES, tmp_path)
    assert not (tmp_path / "index.html").exists()


def test_all_failed_records_still_give_a_page(tmp_path):
    (tmp_path / "fig_stale.png").write_bytes(b"old")
    bad = [{"kind": "patch", "case_id": "x-1", "status": "failed", "error": "boom"}]
    path = build_report(SUITE, bad, [], tmp_path)
    text = html.unescape(path.read_text(encoding="utf-8"))
    assert "x-1" in text and "boom" in text and "Table 1" in text
    assert not (tmp_path / "fig_stale.png").exists()  # figures of an old build are removed
    assert "<img" not in text


def test_saved_figures_are_palette_pngs_that_keep_the_plot(tmp_path):
    """save_figure writes a 256-colour PNG: same pixel size as matplotlib's own, smaller,
    and no pixel further than a few levels from the full-colour rendering."""
    import io

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from PIL import Image

    from harness.report.common import DPI, save_figure

    def draw():
        fig, ax = plt.subplots(figsize=(4, 3))
        x = np.linspace(0, 1, 101)
        ax.contourf(x, x, np.add.outer(x, x ** 2), levels=20, cmap="jet")
        ax.plot(x, x, "k-")
        return fig

    name = save_figure(draw(), tmp_path, "fig test")
    ours = Image.open(tmp_path / name)
    assert ours.mode == "P"
    full = io.BytesIO()
    fig = draw()
    fig.savefig(full, dpi=DPI, format="png")
    plt.close(fig)
    full_img = Image.open(io.BytesIO(full.getvalue())).convert("RGB")
    assert ours.size == full_img.size
    assert (tmp_path / name).stat().st_size < len(full.getvalue())
    diff = np.abs(np.asarray(ours.convert("RGB"), int) - np.asarray(full_img, int))
    # 20 filled levels and a line: far fewer than 256 colours besides antialiasing, so
    # the palette keeps the plot's colours (measured: 99 % of the channels exact, the
    # 99.9th percentile 11 of 255 levels, on antialiased edges)
    assert np.percentile(diff, 99) <= 2
    assert np.percentile(diff, 99.9) <= 24


def test_richardson_extrapolation_of_the_reference_meshes():
    """Exact for u(h) = u* + C h^p on meshes halved twice; None where the meshes do not
    converge monotonically (no extrapolated line is drawn then)."""
    from harness.report.cavity import _richardson

    for p in (1.0, 1.7, 2.0):
        h = np.array([1 / 32, 1 / 64, 1 / 128])
        assert _richardson(-0.3161 + 0.4 * h**p) == pytest.approx(-0.3161, abs=1e-12)
    assert _richardson([-0.30, -0.31, -0.305]) is None     # overshoot: not monotone
    assert _richardson([-0.30, -0.31, -0.325]) is None     # differences growing
    assert _richardson([-0.30, -0.31]) is None


def test_cavity_verdict_does_not_rank_models_closer_than_the_measured_spread():
    """Err at the finest n of 0.0150, 0.0153, 0.0175, 0.0323: the first three lie within
    the 15.3 % Err spread of cavity_spread, so the verdict names them as unranked;
    VISC-02, twice as far, is not among them."""
    import pandas as pd

    from harness.report.cavity import ERR_SPREAD, GHIA_METRICS, _verdict

    errs = {"VISC-01": 0.0150, "VISC-02": 0.0323, "VISC-03": 0.0153, "VISC-04": 0.0175}
    g = pd.DataFrame([{"model": m, "n": n, "err_u_min": e * (2 if n == 50 else 1),
                       "ghia_u_rms": e} for m, e in errs.items() for n in (50, 100)])
    text = " ".join(b["text"] for b in _verdict(g, False, GHIA_METRICS, 1000.0))
    assert "smallest Err(u_min) is VISC-01's" in text
    assert "VISC-01, VISC-03 and VISC-04 lie within 15%" in text
    assert "paper's conclusion (VISC-04) is among the tied" in text
    assert (0.0175 - 0.0150) / 0.0175 < ERR_SPREAD < (0.0323 - 0.0150) / 0.0323


def test_cavity_verdict_ranks_on_the_median_u_min_of_reruns_where_they_exist():
    """Ghia's u_min -0.38289.  VISC-01's case ran three times (u_min -0.3807, -0.3748,
    -0.3705: median -0.3748, Err 0.0081), VISC-04's twice on either side of Ghia's
    (-0.3666, -0.3889: median -0.37775, Err 0.0051, a u_min range of 0.0223 where
    their Err differ by only 0.0102); VISC-02 (-0.3729) and VISC-03 (-0.3528) once.
    Ranked on the Err of the median u_min, VISC-04 first; VISC-01 and VISC-02 lie
    within 0.0223 of it, VISC-03 (0.0249 above) does not.  On the campaign's single
    runs and 15 % of the larger Err, VISC-01 (0.0022) alone would be best."""
    import pandas as pd

    from harness.report.cavity import GHIA_METRICS, _verdict

    ref = -0.38289
    u = {"VISC-01": [-0.3807, -0.3748, -0.3705], "VISC-04": [-0.3666, -0.3889],
         "VISC-02": [-0.3729], "VISC-03": [-0.3528]}
    g = pd.DataFrame([{"model": m, "n": 200, "case_id": f"c-{m}", "u_min": v[0],
                       "ghia_u_min": ref, "err_u_min": abs(v[0] - ref), "ghia_u_rms": 0.01}
                      for m, v in u.items()])
    runs = {"u_min": {f"c-{m}": [(f"s{i}", x) for i, x in enumerate(v)] for m, v in u.items()}}
    text = " ".join(b["text"] for b in _verdict(g, False, GHIA_METRICS, 1000.0,
                                                 runs=lambda metric: runs[metric]))
    assert ("Err of the median u_min over each case's runs: VISC-04 0.0051 (2 runs), "
            "VISC-01 0.0081 (3 runs), VISC-02 0.0100 (1 run), VISC-03 0.0301 (1 run)") in text
    assert "widest range of u_min over one case's runs here is 0.0223 (VISC-04: 2 runs" in text
    assert "VISC-04, VISC-01 and VISC-02 differ by less than that" in text
    assert "(VISC-04) is among the tied" in text
    # the single-run order is labelled as such, so it does not read as the verdict
    assert "u_min,Ghia|, this suite's one run of each case: VISC-01 (0.0022) <" in text
    # without the reruns, 15 % of the larger Err: VISC-01 alone
    text = " ".join(b["text"] for b in _verdict(g, False, GHIA_METRICS, 1000.0))
    assert "best model by Err(u_min) is VISC-01: this differs from" in text
    assert "one run of each case" not in text


def test_cavity_verdict_reports_a_partly_finished_finer_resolution():
    """While the campaign's finest cases are running the ranking stays at the finest
    complete resolution, and the finished finer results are named as partial."""
    import pandas as pd

    from harness.report.cavity import GHIA_METRICS, _verdict

    rows = [{"model": m, "n": n, "err_u_min": e / n, "ghia_u_rms": e / n}
            for m, e in {"VISC-01": 1.5, "VISC-02": 3.2, "VISC-03": 1.6, "VISC-04": 1.8}.items()
            for n in (50, 100)]
    rows += [{"model": "VISC-02", "n": 200, "err_u_min": 0.0100, "ghia_u_rms": 0.0146},
             {"model": "VISC-01", "n": 200, "err_u_min": 0.0022, "ghia_u_rms": 0.018}]
    text = " ".join(b["text"] for b in _verdict(pd.DataFrame(rows), False, GHIA_METRICS))
    assert "every model's result (n = 100, dx = 0.01)" in text
    assert ("At the finer n = 200 (dx = 0.005) only VISC-01 (0.0022), VISC-02 (0.0100) "
            "have finished; VISC-03, VISC-04 not yet, so the models are not ranked there."
            in text)


def test_figures_show_each_model_at_its_own_finest_resolution(tmp_path):
    """While the campaign's finest cases run, the maps, centre lines and histories
    show every model (at its finest finished n, named in the legend and the caption),
    not only the models that reached the finest n."""
    import pandas as pd

    from harness.report.cavity import _fig_history, _fig_lines, _fig_maps, _finest_rows
    from harness.report.common import where_finest

    line = np.linspace(0.0, 1.0, 11).tolist()
    grid = np.linspace(0.0, 1.0, 5).tolist()
    rows = [{"model": m, "n": n, "line_y": line, "line_u": line, "line_x": line,
             "line_v": line, "grid": grid, "speed_grid": np.full((5, 5), 0.5).tolist(),
             "series_t": line, "series_ke": line, "steady_time": None,
             "steady_criterion": "c"}
            for m in ("VISC-01", "VISC-02", "VISC-03", "VISC-04") for n in (50, 100)]
    rows += [dict(rows[1], n=200), dict(rows[7], n=200)]   # VISC-01 and VISC-04 at 200
    g = pd.DataFrame(rows)
    finest, ns, suffix = _finest_rows(g)
    assert dict(zip(finest["model"], finest["n"])) == {
        "VISC-01": 200, "VISC-02": 100, "VISC-03": 100, "VISC-04": 200}
    assert ns == [100, 200] and suffix("VISC-02") == ", n = 100"
    where = "at its finest finished resolution (n = 100, 200)"
    assert where_finest(ns) == where
    for block in (_fig_lines(g, [], True, 1000.0, tmp_path, "t")
                  + _fig_history(g, tmp_path, "t") + _fig_maps(g, [], True, tmp_path, "t")):
        assert f"every model {where}" in block["caption"].lower(), block["caption"]
    (maps,) = _fig_maps(g[g["n"] <= 100], [], True, tmp_path, "t")
    assert "every model at n = 100 (dx = 0.01)," in maps["caption"]
    _, ns, suffix = _finest_rows(g[g["n"] <= 100])
    assert ns == [100] and suffix("VISC-01") == ""


def test_cavity_wall_time_note_says_how_many_threads_the_cases_had():
    """The table's wall-time note comes from the records' threads: the campaign's
    cases ran two at a time on one thread each, a rerun alone on two (cavity_rerun);
    the note once said "two at a time" whatever the records held."""
    import pandas as pd

    from harness.report.cavity import _wall_time_note

    assert "on 2 numba thread(s)" in _wall_time_note(pd.DataFrame({"threads": [2]}))
    assert "on 1 or 2 numba thread(s)" in _wall_time_note(
        pd.DataFrame({"threads": [1, 2, 1.0]}))
    assert "do not say" in _wall_time_note(pd.DataFrame({"n": [40]}))
    assert "do not say" in _wall_time_note(pd.DataFrame({"threads": [None]}))


def test_a_setting_fixed_at_each_resolution_is_part_of_the_series_not_a_variant():
    """The cylinder campaign runs dx = 0.005 alone with a wall-pressure sweep: that
    must not split Figure 14's series into a 4-point and a 1-point line, while a
    block beside the default at the same n (cavity_re100's mirror ghosts) must."""
    import pandas as pd

    from harness.report.cavity import _series_note
    from harness.report.common import fixed_per_n as _fixed_per_n

    series = pd.DataFrame({"n": [40, 40, 100, 200, 200],
                           "wall_pressure_sweeps": [0, 0, 0, 1, 1]})
    assert _fixed_per_n(series, "wall_pressure_sweeps")
    assert _series_note(series, ["wall_pressure_sweeps"]).endswith(
        "wall_pressure_sweeps = 0 at n = 40, 100; 1 at n = 200.")
    beside = pd.DataFrame({"n": [50, 50, 100, 100],
                           "wall_ghost": ["adami", "mirror", "adami", "mirror"]})
    assert not _fixed_per_n(beside, "wall_ghost")
    # decided from the suite files' cases, finished or not
    from pathlib import Path

    from harness.report.cavity import _defined_cases

    suites = Path(__file__).resolve().parent.parent / "suites"
    cyl = _defined_cases({"path": str(suites / "cylinder.toml")}, None)
    # 20 campaign cases and 8 with the walls solved in the PPE, beside them at four n
    assert len(cyl) == 28 and _fixed_per_n(cyl, "wall_pressure_sweeps")
    assert not _fixed_per_n(cyl, "wall_pressure")
    re100 = _defined_cases({"path": str(suites / "cavity_re100.toml")}, None)
    assert not _fixed_per_n(re100, "wall_ghost")


def test_log_axis_minor_labels_only_at_two_and_five():
    """The Err figures' minor ticks: labelled at 2 and 5 per decade, so they do not collide."""
    from harness.report.cavity import _two_and_five

    assert [_two_and_five(x, None) for x in (2000.0, 3000.0, 4000.0, 5000.0, 20000.0)] == \
        ["2e3", "", "", "5e3", "2e4"]
    assert _two_and_five(0.0, None) == ""


def test_table_html_is_the_same_for_the_same_table():
    """A rebuilt page must not change when its numbers do not (pandas' random uuid)."""
    import pandas as pd

    from harness.report.common import table_html

    df = pd.DataFrame({"err": [1e-3, 2e-4], "model": ["VISC-01", "VISC-03"]})
    assert table_html(df) == table_html(df.copy())
    assert table_html(df) != table_html(df.assign(err=[1e-3, 3e-4]))


def test_flow_ranking_waits_for_every_model_at_the_finest_resolution():
    """A flow suite whose finest cases are still running ranks at the finest n where
    every model has a result, not among the few finished at the finest n."""
    import pandas as pd

    from harness.report.flows import _best

    g = pd.DataFrame([{"model": m, "n": n, "err": e / n}
                      for m, e in (("VISC-01", 2.0), ("VISC-03", 1.0), ("VISC-04", 3.0))
                      for n in (20, 40)] + [{"model": "VISC-04", "n": 80, "err": 1e-9}])
    text = _best(g, "err")
    assert text.startswith("At the finest resolution with every model's result (n = 40)")
    assert text.index("VISC-03") < text.index("VISC-01") < text.index("VISC-04")
    assert _best(g[g["n"] <= 40], "err").startswith("At the finest resolution (n = 40)")


def test_flow_curves_show_every_case_at_its_own_finest_resolution(tmp_path):
    """The decay and profile figures take each model's (and variant's) finest
    finished n, so a half-finished finest resolution does not hide the others."""
    import pandas as pd

    from harness.report.common import finest_each, varied_params
    from harness.report.flows import _curves

    t = [0.0, 1.0, 2.0]
    rows = [{"kind": "taylor_green", "model": m, "n": n, "shift_a": a, "series_t": t,
             "series_ke": [1.0, 0.5, 0.25], "series_ke_exact": [1.0, 0.5, 0.25]}
            for m in ("VISC-01", "VISC-03") for n in (50, 100) for a in (2.0, 20.0)]
    rows.append(dict(rows[-1], n=150))
    df = pd.DataFrame(rows)
    assert varied_params(df) == ["shift_a"]
    finest, ns = finest_each(df, ["model"] + varied_params(df))
    got = sorted((r.model, r.shift_a, r.n) for r in finest.itertuples())
    assert got == [("VISC-01", 2.0, 100), ("VISC-01", 20.0, 100),
                   ("VISC-03", 2.0, 100), ("VISC-03", 20.0, 150)]
    assert ns == [100, 150]
    (block,) = _curves(df, "taylor_green", tmp_path)
    assert "each model at its finest finished resolution (n = 100, 150)" in block["caption"]
    assert (tmp_path / "fig_decay.png").is_file()


def test_the_cylinder_maps_fill_only_the_grid_points_next_to_the_fluid():
    """The speed maps of the cylinder cavity: samples inside the body are NaN, and
    contourf would leave every grid cell with a NaN corner blank.  Only the NaN points
    with a valid 4-neighbour take the mean of those neighbours; valid points and the
    body's deeper points are left as they are."""
    from harness.report.cavity import _reach_the_body

    g = np.linspace(0.0, 1.0, 21)
    x, y = np.meshgrid(g, g, indexing="xy")
    s = x + 2.0 * y
    inside = np.hypot(x - 0.5, y - 0.5) <= 0.25
    s_nan = np.where(inside, np.nan, s)
    out = _reach_the_body(s_nan)
    assert np.array_equal(out[~inside], s[~inside])
    rim = inside & ~np.isnan(out)
    assert rim.any() and np.isnan(out[inside & ~rim]).any()
    for i, j in zip(*np.nonzero(rim)):
        nbrs = [s_nan[a, b] for a, b in ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1))
                if 0 <= a < 21 and 0 <= b < 21 and np.isfinite(s_nan[a, b])]
        assert nbrs and out[i, j] == pytest.approx(np.mean(nbrs), rel=1e-12)
    # a grid without NaN comes back unchanged
    assert np.array_equal(_reach_the_body(s), s)


def test_cylinder_verdict_pools_reruns_against_openfoams_u_min():
    """The cylinder ranks by Err against OpenFOAM (err_u_min_of): with reruns, the
    median is taken of u_min and compared with of_u_min, not with Ghia's.  Reference
    -0.31356 (OpenFOAM 4 x 128^2).  VISC-02's case ran twice (-0.3085, -0.3300: median
    -0.31925, Err 0.0057, range 0.0215); VISC-04 once (-0.3074, Err 0.0062);
    VISC-01 once (-0.3306, Err 0.0170).  VISC-04 and VISC-01 lie within 0.0215 of
    VISC-02, so nothing is ranked; on the single runs VISC-02 (0.0051) leads VISC-04
    (0.0062) by more than 15 % of the larger, so VISC-02 alone is best."""
    import pandas as pd

    from harness.report.cavity import OF_METRICS, _verdict

    ref = -0.31356
    u = {"VISC-02": [-0.3085, -0.3300], "VISC-04": [-0.3074], "VISC-01": [-0.3306]}
    g = pd.DataFrame([{"model": m, "n": 200, "case_id": f"c-{m}", "u_min": v[0],
                       "of_u_min": ref, "err_u_min_of": abs(v[0] - ref), "of_u_rms": 0.01}
                      for m, v in u.items()])
    runs = {"u_min": {f"c-{m}": [(f"s{i}", x) for i, x in enumerate(v)] for m, v in u.items()}}
    text = " ".join(b["text"] for b in _verdict(g, True, OF_METRICS, 1000.0,
                                                 runs=lambda metric: runs[metric]))
    assert "median u_min over each case's runs: VISC-02 0.0057 (2 runs), VISC-04 0.0062" in text
    assert "widest range of u_min over one case's runs here is 0.0215 (VISC-02" in text
    assert "VISC-02, VISC-04 and VISC-01 differ by less than that" in text
    text = " ".join(b["text"] for b in _verdict(g, True, OF_METRICS, 1000.0))
    assert "Here the best model by Err(u_min) is VISC-02: this differs from" in text


def test_a_suite_of_one_model_ranks_nothing_even_with_reruns():
    """A rerun suite part-way (one model done) has nothing to rank against: the
    verdict must not call its model best or set it against the paper's VISC-04."""
    import pandas as pd

    from harness.report.cavity import OF_METRICS, _verdict

    ref = -0.31356
    g = pd.DataFrame([{"model": "VISC-02", "n": 200, "case_id": "c", "u_min": -0.3121,
                       "of_u_min": ref, "err_u_min_of": abs(-0.3121 - ref), "of_u_rms": 0.004}])
    runs = {"u_min": {"c": [("cylinder_rerun", -0.3121), ("cylinder", -0.3085)]}}
    for r in (None, lambda metric: runs[metric]):
        text = " ".join(b["text"] for b in _verdict(g, True, OF_METRICS, 1000.0, runs=r))
        assert "Only VISC-02 has a result at this resolution in this suite" in text
        assert "best model" not in text and "differs from" not in text
        assert ("listed below" in text) == (r is not None)
