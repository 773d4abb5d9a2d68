import numpy as np
import pandas as pd
import pytest

from harness import analysis


def test_error_norms_normalisations():
    num = np.array([2.0, 4.0])
    ex = np.array([1.0, 5.0])
    e = analysis.error_norms(num, ex)
    assert e["err_eq21"] == pytest.approx((1 / 2 + 1 / 4) / 2)     # by the numerical value
    assert e["err_mean_rel"] == pytest.approx((1 / 1 + 1 / 5) / 2)  # by the analytic value
    assert e["err_rel_l2"] == pytest.approx(np.sqrt(2) / np.sqrt(26))
    assert e["err_rel_linf"] == pytest.approx(1 / 5)


def test_fit_order_recovers_a_power_law():
    n = np.array([20, 40, 80, 160.0])
    assert analysis.fit_order(n**2, 3.0 * (n**2) ** -1.5) == pytest.approx(1.5)
    assert np.isnan(analysis.fit_order([1.0], [1.0]))


def test_orders_and_select():
    rows = [{"model": m, "layout": "uniform", "n": n, "dim": 2, "dx": 1 / n,
             "err": c * n**-2.0, "status": "ok"}
            for m, c in (("A", 1.0), ("B", 5.0)) for n in (10, 20, 40)]
    df = analysis.records_frame(rows)
    o = analysis.orders(df, "err")
    assert np.allclose(o["k_N"], 1.0) and np.allclose(o["order_dx"], 2.0)
    assert len(analysis.select(df, {"model": "A"})) == 3
    assert analysis.ranking(df, "err") == ["A", "B"]


def test_side_by_side_ratio():
    ours = pd.DataFrame({"n": [20, 40], "model": ["M", "M"], "e": [2.0, 1.0]})
    paper = pd.DataFrame({"n": [20, 40], "model": ["M", "M"], "value": [1.0, 1.0], "note": ""})
    t = analysis.side_by_side(ours, paper, "e")
    assert list(t[("M", "ours/paper")]) == [2.0, 1.0]
