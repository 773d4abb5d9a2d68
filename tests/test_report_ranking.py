"""The index's "which model is best where" table (harness.report.ranking)."""
import pytest

from harness.report.ranking import TIE, primary_metric, rank_blocks


def _rec(model, n, err, **fields):
    return {"kind": "patch", "status": "ok", "model": model, "n": n, "err_eq21": err,
            "layout": "uniform", "kernel": "cubic", "time_operator_s": 1e-3, **fields}


def test_ranks_at_the_finest_resolution_where_the_most_models_have_a_result():
    # VISC-04 has no n = 40 result: ranking there would leave it out, so n = 20 is used
    recs = [_rec(m, n, e) for m, n, e in [
        ("VISC-01", 10, 4e-2), ("VISC-01", 20, 2e-2), ("VISC-01", 40, 1e-2),
        ("VISC-03", 10, 4e-3), ("VISC-03", 20, 1e-3), ("VISC-03", 40, 2.5e-4),
        ("VISC-04", 10, 8e-3), ("VISC-04", 20, 5e-3)]]
    (row,) = rank_blocks(recs).to_dict("records")
    assert row["n"] == 20
    assert row["best"] == "VISC-03"
    assert row["ranking"] == "VISC-03 1.00e-03 < VISC-04 5.00e-03 < VISC-01 2.00e-02"
    # VISC-03's error falls 4x per halving of dx: order 2 over its n = 10-40
    assert row["order in dx (best)"] == "VISC-03 2.00 (n 10-40)"


@pytest.mark.parametrize("second, tied", [(1.0 + 0.9 * TIE, True), (1.0 + 1.1 * TIE, False)])
def test_models_within_the_tie_are_both_best(second, tied):
    recs = [_rec("VISC-01", 10, 2e-2), _rec("VISC-01", 20, second * 1e-2),
            _rec("VISC-03", 10, 2e-2), _rec("VISC-03", 20, 1e-2)]
    (row,) = rank_blocks(recs).to_dict("records")
    assert row["best"] == ("VISC-03 ≈ VISC-01 (tied)" if tied else "VISC-03")
    assert row["order in dx (best)"].count("(n 10-20)") == (2 if tied else 1)


def test_one_row_per_block_and_a_block_of_one_model_is_not_ranked():
    recs = ([_rec(m, 10, e, layout="disordered") for m, e in [("VISC-01", 2.0),
                                                              ("VISC-03", 0.02)]]
            + [_rec(m, 10, e) for m, e in [("VISC-01", 1e-2), ("VISC-03", 4e-4)]]
            + [_rec("VISC-03", 10, 5e-3, layout="uniform", kernel="quintic")])
    rows = rank_blocks(recs).to_dict("records")
    # the quintic block holds one model; the other two blocks name both varied fields
    assert [(r["block"], r["best"]) for r in rows] == [
        ("layout = disordered, kernel = cubic", "VISC-03"),
        ("layout = uniform, kernel = cubic", "VISC-03")]


def test_an_ensemble_is_ranked_by_each_models_median_over_its_seeds():
    # VISC-01's seeds straddle VISC-03's value; its median (3.0) is above it
    recs = ([_rec("VISC-01", 10, e, seed=s) for s, e in [(1, 1.0), (2, 3.0), (3, 5.0)]]
            + [_rec("VISC-03", 10, e, seed=s) for s, e in [(1, 2.0), (2, 2.1), (3, 9.0)]])
    (row,) = rank_blocks(recs).to_dict("records")
    assert row["block"] == "all cases"
    assert row["ranking"] == "VISC-03 2.10e+00 < VISC-01 3.00e+00"


def test_failed_cases_are_left_out_and_nothing_to_rank_gives_an_empty_table():
    recs = [_rec("VISC-01", 10, 1e-2), {**_rec("VISC-03", 10, 1e-4), "status": "failed"}]
    assert rank_blocks(recs).empty
    assert rank_blocks([]).empty


def test_cost_is_the_patch_tests_operator_time_and_is_left_out_for_the_flows():
    recs = [_rec("VISC-01", 10, 1e-2, time_operator_s=1e-3),
            _rec("VISC-03", 10, 1e-4, time_operator_s=2.5e-3)]
    (row,) = rank_blocks(recs).to_dict("records")
    assert row["cost (best / cheapest)"] == "2.50 (time per evaluation)"
    flows = [{"kind": "taylor_green", "status": "ok", "model": m, "n": 50,
              "decay_rate_error": e, "time_per_step_s": t}
             for m, e, t in [("VISC-01", 0.007, 1.0), ("VISC-03", 0.0075, 0.3)]]
    (row,) = rank_blocks(flows).to_dict("records")
    assert row["best"] == "VISC-01 ≈ VISC-03 (tied)" and row["cost (best / cheapest)"] == "–"


def test_each_kind_is_ranked_by_its_reports_primary_error():
    assert primary_metric("patch", [])[0] == "err_eq21"
    assert primary_metric("taylor_green", [])[0] == "decay_rate_error"
    # the channels' start-up error, as their pages' verdicts (flows._best)
    assert primary_metric("poiseuille", [])[0] == "err_rel_l2_t0p1"
    assert primary_metric("couette", [])[0] == "err_rel_l2_t0p1"
    assert primary_metric("hydrostatic", [])[0] == "pressure_error_max"
    # Ghia has no cylinder: with it the cavity is ranked against OpenFOAM
    assert primary_metric("cavity", [{"cylinder": False}])[0] == "err_u_min"
    assert primary_metric("cavity", [{"cylinder": True}])[0] == "err_u_min_of"
    assert primary_metric("openfoam", []) is None


def test_a_setting_with_one_value_per_resolution_belongs_to_the_series():
    # as the cylinder campaign's wall-pressure sweep at dx = 0.005 only: one block
    # ranked at the finest n, which names the setting; the order is fitted only over
    # the resolutions that share the ranked n's setting
    series = [_rec(m, n, e, eta_factor=0.02 if n == 10 else 0.01)
              for m, k in [("VISC-01", 1.0), ("VISC-03", 0.1)]
              for n, e in [(10, 1.0 * k), (20, 1e-2 * k), (40, 2.5e-3 * k)]]
    (row,) = rank_blocks(series).to_dict("records")
    assert row["block"] == "all cases (along the series: eta_factor = 0.02 at n = 10, 0.01 at n = 20-40)"
    assert row["n"] == 40
    assert row["order in dx (best)"] == "VISC-03 2.00 (n 20-40)"
    # beside the default at the same n it is a variant: a block of its own
    beside = series + [_rec(m, 20, e, eta_factor=0.02) for m, e in [("VISC-01", 1e-2),
                                                                     ("VISC-03", 5e-4)]]
    assert [r["block"] for r in rank_blocks(beside).to_dict("records")] == [
        "eta_factor = 0.01", "eta_factor = 0.02"]


def test_a_setting_scaled_with_n_is_the_series_and_its_order_is_fitted_along_it():
    # a value of its own at every n (a step or a shifting coefficient scaled with n)
    # is the refinement itself: unlike the switch above, the fit runs along it
    scaled = [_rec(m, n, e, eta_factor=0.04 / n) for m, k in [("VISC-01", 1.0), ("VISC-03", 0.1)]
              for n, e in [(10, 1.6e-2 * k), (20, 4e-3 * k), (40, 1e-3 * k)]]
    (row,) = rank_blocks(scaled).to_dict("records")
    assert row["n"] == 40
    assert row["order in dx (best)"] == "VISC-03 2.00 (n 10-40)"
    # the same series beside a default run at every n (taylor_green_h2's fixed steps
    # beside its CFL step): not a setting of the suite, but one block per variant,
    # the scaled one named with its value at each n, as on the suite page
    default = [_rec(r["model"], r["n"], 4 * r["err_eq21"], eta_factor=0.0) for r in scaled]
    rows = rank_blocks(scaled + default).to_dict("records")
    assert [r["block"] for r in rows] == [
        "eta_factor = 0",
        "eta_factor per n: 0.004 at n = 10, 0.002 at n = 20, 0.001 at n = 40"]
    assert [r["order in dx (best)"] for r in rows] == ["VISC-03 2.00 (n 10-40)"] * 2


def test_records_without_a_varied_field_keep_their_block():
    # a field older records lack is NaN in the frame: their rows are a block of their
    # own, not dropped by the grouping (as the index did before 2026-12-22's fix)
    recs = [_rec(m, n, e * k, **extra) for extra in ({}, {"eta_factor": 0.02})
            for m, k in [("VISC-01", 1.0), ("VISC-03", 0.1)]
            for n, e in [(10, 4e-2), (20, 1e-2)]]
    rows = rank_blocks(recs).to_dict("records")
    assert [r["block"] for r in rows] == ["eta_factor = 0.02", "eta_factor = nan"]
    assert [r["order in dx (best)"] for r in rows] == ["VISC-03 2.00 (n 10-20)"] * 2


def test_a_model_without_a_result_at_the_ranked_resolution_is_named():
    recs = [_rec("VISC-01", 10, 2e-2), _rec("VISC-01", 20, 1e-2),
            _rec("VISC-03", 10, 1e-3), _rec("VISC-03", 20, 5e-4),
            _rec("VISC-04", 40, 1e-4)]
    (row,) = rank_blocks(recs).to_dict("records")
    assert row["n"] == 20
    assert row["ranking"] == ("VISC-03 5.00e-04 < VISC-01 1.00e-02; "
                              "no result at this n: VISC-04")


def test_a_missing_value_is_left_out_and_equal_zero_errors_are_tied():
    recs = [_rec("VISC-01", 10, 0.0), _rec("VISC-03", 10, 0.0),
            _rec("VISC-04", 10, float("nan"))]
    (row,) = rank_blocks(recs).to_dict("records")
    assert row["best"] == "VISC-01 ≈ VISC-03 (tied)"
    assert "nan" not in row["ranking"] and "VISC-04" not in row["ranking"]


def test_the_flow_pages_verdict_ranks_as_the_index_does():
    import pandas as pd

    from harness.report.flows import _best

    g = pd.DataFrame({"model": ["VISC-01", "VISC-03", "VISC-04"], "n": [50] * 3,
                      "decay_rate_error": [0.0070, 0.0075, 0.0200]})
    text = _best(g, "decay_rate_error")
    assert "VISC-01 7.00e-03 < VISC-03 7.50e-03 < VISC-04 2.00e-02" in text
    assert "VISC-01, VISC-03 are within 15% of the best" in text


def test_one_resolution_blocks_along_n_form_a_series():
    """taylor_green_h2's fixed steps (one dt per n) are one series on the flow page,
    with the step named at each n; a block with several n stays as it is, and two
    one-resolution blocks at the same n are variants, not a series."""
    import pandas as pd

    from harness.report.common import series_blocks

    df = pd.DataFrame({
        "n": [50, 100, 50, 100, 150, 150],
        "model": ["A"] * 6,
        "kernel": ["w"] * 5 + ["c"],
        "dt": [0.0, 0.0, 0.0065, 0.0021125, 0.0009, 0.0009],
    })
    blocks = dict((label, g) for label, g in series_blocks(df, ["kernel", "dt"]))
    series = "kernel = w, dt per n: 0.0065 at n = 50, 0.0021125 at n = 100, 0.0009 at n = 150"
    assert set(blocks) == {"kernel = c, dt = 0.0009", "kernel = w, dt = 0.0", series}
    assert sorted(blocks[series]["n"]) == [50, 100, 150]
    assert sorted(blocks["kernel = w, dt = 0.0"]["n"]) == [50, 100]
    # the same n twice: two variants, each its own block
    twin = pd.DataFrame({"n": [50, 50], "model": ["A", "A"], "dt": [0.1, 0.2]})
    assert [label for label, _ in series_blocks(twin, ["dt"])] == ["dt = 0.1", "dt = 0.2"]


def test_a_case_s_reruns_set_the_tie_where_they_exist():
    """At n = 20 VISC-03 (1.0e-2) leads VISC-01 (1.6e-2) by 60 %, four times TIE; VISC-03's
    case was rerun in another suite at 2.0e-2: its median is 1.5e-2 and its runs span
    1.0e-2, so the two models tie (as on the cavity page), and without the rerun they
    do not."""
    recs = [_rec("VISC-01", 10, 3e-2, case_id="a10"), _rec("VISC-01", 20, 1.6e-2, case_id="a20"),
            _rec("VISC-03", 10, 2e-2, case_id="b10"), _rec("VISC-03", 20, 1.0e-2, case_id="b20")]
    rerun = dict(recs[3], suite="rerun", err_eq21=2.0e-2, solver_wall_s=9.0)
    (alone,) = rank_blocks(recs).to_dict("records")
    assert alone["best"] == "VISC-03"
    (row,) = rank_blocks(recs, "patch", [rerun]).to_dict("records")
    assert row["best"] == "VISC-03 ≈ VISC-01 (tied)"
    assert row["ranking"] == "VISC-03 1.50e-02 < VISC-01 1.60e-02"
    assert "from all its case's runs" in row["block"]
