"""Gates on ensemble medians (``median_over``): a flow whose result moves with
round-off-sized changes of its start is judged on the median of several starts."""
import pytest

from harness.cases.base import case_fields, case_id
from harness.gates import evaluate_suite
from harness.suite import SuiteError, load_suite

SUITE = """
name = "ensemble"
kind = "taylor_green"
[defaults]
t_end = 2.0
amplitude = 1e-6
[[cases]]
model = ["VISC-01", "VISC-03"]
n = [50, 100]
seed = [1, 2, 3]
"""

GATES = """
[[gates]]
name = "median L1 decreases"
type = "decreasing"
why = "test"
metric = "l1_velocity_error"
by = ["model"]
median_over = ["seed"]

[[gates]]
name = "best median decay at 100^2"
type = "best_max"
why = "test"
metric = "decay_rate_error"
where = { n = 100 }
max = 0.003
median_over = ["seed"]

[[gates]]
name = "L1 decreases, one row per n expected"
type = "decreasing"
why = "test"
metric = "l1_velocity_error"
by = ["model"]
"""

#: per (model, n): L1 and decay-rate error of seeds 1, 2, 3.  VISC-03's seed 2 rises
#: from 50^2 to 100^2 while its median falls; VISC-01 has the smaller single decay
#: error at 100^2 (0.001, seed 3) but the larger median (0.004)
VALUES = {("VISC-01", 50): ([0.03, 0.02, 0.025], [0.006, 0.007, 0.008]),
          ("VISC-01", 100): ([0.01, 0.012, 0.011], [0.004, 0.005, 0.001]),
          ("VISC-03", 50): ([0.02, 0.010, 0.012], [0.009, 0.008, 0.01]),
          ("VISC-03", 100): ([0.006, 0.011, 0.007], [0.0025, 0.002, 0.0028])}


def _records(suite, drop=()):
    out = []
    for case in suite.cases:
        l1, decay = VALUES[(case.model, case.n)]
        if (case.model, case.n, case.seed) in drop:
            continue
        out.append({**case_fields(case), "kind": "taylor_green", "case_id": case_id(case),
                    "status": "ok", "l1_velocity_error": l1[case.seed - 1],
                    "decay_rate_error": decay[case.seed - 1]})
    return out


def test_a_gate_on_the_median_over_seeds(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SUITE + GATES)
    suite = load_suite(path)
    median, best, single = evaluate_suite(suite, _records(suite))
    assert median["passed"], median["detail"]
    assert median["detail"].startswith("median over seed (3 records each): ")
    assert "VISC-03: 0.012, 0.007" in median["detail"]
    # the median, not the single best draw, ranks: VISC-03 (0.0025), not VISC-01's 0.001
    assert best["passed"] and "2.500e-03 (VISC-03)" in best["detail"], best["detail"]
    # without median_over the seeds are several rows at one n: no series, no pass
    assert not single["passed"] and "several rows at one n" in single["detail"]
    # VISC-03's median rises once its 100^2 seeds are all above 50^2's median
    VALUES[("VISC-03", 100)][0][:] = [0.013, 0.014, 0.015]
    try:
        median = evaluate_suite(suite, _records(suite))[0]
    finally:
        VALUES[("VISC-03", 100)][0][:] = [0.006, 0.011, 0.007]
    assert not median["passed"] and "VISC-03: 0.012, 0.014" in median["detail"]


def test_a_median_gate_fails_while_a_seed_has_not_run(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SUITE + GATES)
    suite = load_suite(path)
    median = evaluate_suite(suite, _records(suite, drop={("VISC-01", 100, 2)}))[0]
    assert not median["passed"] and "incomplete" in median["detail"]
    assert "(2-3 records each)" in median["detail"]


@pytest.mark.parametrize("value,message", [
    ('["n"]', "median_over: 'n' is what a gate compares across"),
    ('"seed"', "median_over = 'seed': expected list"),
    ("[]", "median_over = \\[\\]: expected a list of case fields"),
    ('["sed"]', "median_over: 'sed' is not a case field of kind 'taylor_green'"),
])
def test_a_malformed_median_over_is_a_suite_error(tmp_path, value, message):
    path = tmp_path / "s.toml"
    path.write_text(SUITE + GATES.replace('median_over = ["seed"]', f"median_over = {value}", 1))
    with pytest.raises(SuiteError, match=message):
        load_suite(path)
