"""Report figures: one function per figure, each returning a matplotlib Figure.

The functions only draw what they are given (values taken from case records
or the paper's tables); the only computation is the least-squares slope of
``harness.analysis.fit_order`` shown in the legends.  The caller saves the
figure (PNG) and closes it.
"""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter  # noqa: E402

from ..analysis import fit_order  # noqa: E402

MODEL_STYLE = {
    "VISC-01": dict(color="#1f77b4", marker="o", ms=5.0),
    "VISC-02": dict(color="#ff7f0e", marker="s", ms=5.0),
    # VISC-03 and VISC-04 coincide on a lattice: big/small markers keep both visible
    "VISC-03": dict(color="#2ca02c", marker="^", ms=8.0),
    "VISC-04": dict(color="#d62728", marker="v", ms=4.5),
    "VISC-02-printed": dict(color="#9467bd", marker="D", ms=5.0),
}
_EXTRA = ["#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"]
VARIANT_LINES = ["-", "--", ":", "-."]

plt.rcParams.update({
    "font.size": 9.5, "axes.titlesize": 10.5, "axes.labelsize": 9.5,
    "legend.fontsize": 8, "xtick.labelsize": 8.5, "ytick.labelsize": 8.5,
    "axes.grid": True, "grid.alpha": 0.3, "grid.linewidth": 0.6,
})


def model_style(model: str) -> dict:
    if model in MODEL_STYLE:
        return dict(MODEL_STYLE[model])
    i = sum(map(ord, model)) % len(_EXTRA)
    return dict(color=_EXTRA[i], marker="x", ms=5.0)


def _models(models) -> list[str]:
    known = [m for m in MODEL_STYLE if m in set(models)]
    return known + sorted(set(models) - set(known))


def _g(x: float) -> str:
    """Compact tick label: 400, 1600, 1e+04 ..."""
    return f"{x:g}" if 1e-3 <= abs(x) < 1e5 else f"{x:.0e}".replace("e+0", "e").replace("e-0", "e-")


def _thin_log_ticks(ax, ticks: list[float]) -> list[float]:
    """Drop x tick values whose labels would overlap on a log axis.

    The label width is estimated from its length and the axes width; the
    largest value is always kept (the one before it dropped if too close).
    """
    if len(ticks) < 2:
        return ticks
    logs = np.log10(ticks)
    span = logs[-1] - logs[0]
    width_in = ax.get_figure().get_figwidth() * ax.get_position().width * 0.75
    char_in = 0.62 * plt.rcParams["xtick.labelsize"] / 72.0 if isinstance(
        plt.rcParams["xtick.labelsize"], (int, float)) else 0.07

    def need(a, b):  # log distance two labels need
        chars = (len(_g(ticks[a])) + len(_g(ticks[b]))) / 2.0
        return (chars * char_in + 0.08) / width_in * span

    kept = [0]
    for i in range(1, len(ticks)):
        if logs[i] - logs[kept[-1]] >= need(kept[-1], i):
            kept.append(i)
    last = len(ticks) - 1
    if kept[-1] != last:
        while len(kept) > 1 and logs[last] - logs[kept[-1]] < need(kept[-1], last):
            kept.pop()
        kept.append(last)
    return [ticks[i] for i in kept]


def _log_axes(ax, xticks=None):
    """Log-log axes with readable decades (and the given x tick values labelled)."""
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.yaxis.set_major_locator(LogLocator(base=10, numticks=12))
    ax.yaxis.set_minor_locator(LogLocator(base=10, subs=np.arange(2, 10) * 0.1, numticks=12))
    ax.yaxis.set_minor_formatter(NullFormatter())
    if xticks is not None and len(xticks):
        xt = sorted(set(float(x) for x in xticks if x > 0))
        ax.set_xticks(_thin_log_ticks(ax, xt))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: _g(v)))
        ax.xaxis.set_minor_formatter(NullFormatter())
        lo, hi = min(xt), max(xt)
        pad = (hi / lo) ** 0.06 if hi > lo else 1.3
        ax.set_xlim(lo / pad, hi * pad)


def _y_decade_range(ax):
    """Label 1-2-5 ticks when the log y range spans less than about a decade."""
    lo, hi = ax.get_ylim()
    if not (lo > 0 and hi > lo) or hi / lo >= 12:
        return
    if hi / lo < 3:
        mid = np.sqrt(lo * hi)
        lo, hi = mid / 3 ** 0.5, mid * 3 ** 0.5
        ax.set_ylim(lo, hi)
    ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.0e}".replace("e-0", "e-")
                                               .replace("e+0", "e")))
    ax.yaxis.set_minor_formatter(NullFormatter())


def profiles(panels: list[dict], title: str) -> plt.Figure:
    """Numerical vs exact Laplacian along the x = 0.5 line, one column per model.

    ``panels``: dicts with ``model``, ``y``, ``numeric``, ``exact`` (lists).  Top
    row: the values; bottom row: numeric - exact.
    """
    k = max(len(panels), 1)
    fig, axes = plt.subplots(2, k, figsize=(3.3 * k, 5.4), sharex=True, squeeze=False,
                             gridspec_kw=dict(height_ratios=[2.2, 1]), layout="constrained")
    for j, p in enumerate(panels):
        y = np.asarray(p["y"], float)
        num = np.asarray(p["numeric"], float)
        ex = np.asarray(p["exact"], float)
        st = model_style(p["model"])
        top, bot = axes[0, j], axes[1, j]
        top.plot(y, ex, "-", color="k", lw=1.2, label="exact $12(x^2+y^2)$")
        top.plot(y, num, linestyle="none", marker=st["marker"], color=st["color"], ms=4.5,
                 mfc="none", mew=1.1, label="SPH")
        top.set_title(f"({chr(97 + j)}) {p['model']}")
        top.set_ylabel(r"$\nabla^2 f$" if j == 0 else "")
        top.legend(loc="best", frameon=False)
        bot.axhline(0.0, color="k", lw=0.8)
        bot.plot(y, num - ex, marker=st["marker"], color=st["color"], ms=3.5, lw=0.8)
        bot.set_xlabel("y")
        bot.set_ylabel("numeric − exact" if j == 0 else "")
        bot.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3))
        bot.set_xlim(0, 1)
    fig.suptitle(title)
    return fig


def convergence(ours: pd.DataFrame, paper: pd.DataFrame | None, ylabel: str, title: str,
                quantity: str = "error", panel_titles=None) -> plt.Figure:
    """log-log value vs N per model: ours (filled, solid) and the paper's (open, dashed).

    ``ours`` / ``paper``: columns model, N, value (and optionally ``panel``; one
    axis per distinct panel).  The legend gives the fitted slope: the paper's
    k = -d log(err)/d log N for errors, s = d log(t)/d log N for times.
    """
    paper = paper if paper is not None else pd.DataFrame(columns=["model", "N", "value"])
    panels = list(dict.fromkeys(ours["panel"])) if "panel" in ours else [None]
    fig, axes = plt.subplots(1, len(panels), figsize=(6.2 * len(panels), 4.6), squeeze=False,
                             layout="constrained")
    sign = 1.0 if quantity == "error" else -1.0
    sym = "k" if quantity == "error" else "s"
    for ax, panel in zip(axes[0], panels):
        mine = ours if panel is None else ours[ours["panel"] == panel]
        theirs = paper if panel is None or "panel" not in paper else paper[paper["panel"] == panel]
        ticks = set(mine["N"]) | set(theirs["N"])
        for model in _models(set(mine["model"]) | set(theirs["model"])):
            st = model_style(model)
            a = mine[mine["model"] == model].sort_values("N")
            b = theirs[theirs["model"] == model].sort_values("N")
            if len(a):
                s = sign * fit_order(a["N"], a["value"])
                ax.plot(a["N"], a["value"], "-", marker=st["marker"], color=st["color"], ms=st["ms"],
                        lw=1.4, label=f"{model} ours, {sym} = {s:.2f}")
            if len(b):
                s = sign * fit_order(b["N"], b["value"])
                ax.plot(b["N"], b["value"], "--", marker=st["marker"], color=st["color"], ms=st["ms"] + 1,
                        mfc="white", lw=1.0, alpha=0.85, label=f"{model} paper, {sym} = {s:.2f}")
        _log_axes(ax, sorted(ticks))
        _y_decade_range(ax)
        ax.set_xlabel("N (total particles)")
        ax.set_ylabel(ylabel)
        if panel is not None:
            ax.set_title(panel_titles.get(panel, panel) if panel_titles else str(panel))
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False)
    fig.suptitle(title)
    return fig


def amplitude_sweep(ours: pd.DataFrame, paper: pd.DataFrame | None, ylabel: str,
                    title: str) -> plt.Figure:
    """Error vs disorder amplitude, one panel per n, one line per model.

    ``ours``: model, n, amplitude, value.  ``paper``: model, n, value (the
    paper's amplitude-1 value at that n, drawn as a dashed horizontal line).
    """
    ns = sorted(set(ours["n"]))
    fig, axes = plt.subplots(1, len(ns), figsize=(max(4.4 * len(ns), 6.6), 4.3), squeeze=False,
                             layout="constrained")
    for ax, n in zip(axes[0], ns):
        d = ours[ours["n"] == n]
        for model in _models(set(d["model"])):
            st = model_style(model)
            a = d[d["model"] == model].sort_values("amplitude")
            ax.plot(a["amplitude"], a["value"], "-", marker=st["marker"], color=st["color"],
                    ms=st["ms"], label=f"{model} ours")
            if paper is not None and len(paper):
                pv = paper[(paper["model"] == model) & (paper["n"] == n)]["value"]
                if len(pv):
                    ax.axhline(float(pv.iloc[0]), color=st["color"], ls="--", lw=1.0, alpha=0.8)
        _log_axes(ax, sorted(set(d["amplitude"])))
        _y_decade_range(ax)
        ax.set_xlabel("disorder amplitude (units of dx)")
        ax.set_ylabel(ylabel)
        ax.set_title(f"n = {n} ({n}×{n} particles)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    if paper is not None and len(paper):
        handles.append(Line2D([], [], color="gray", ls="--"))
        labels.append("paper, Table 2 (amplitude 1)")
    fig.legend(handles, labels, loc="outside right center", frameon=False)
    fig.suptitle(title)
    return fig


def variants_vs_n(df: pd.DataFrame, variant: str, ylabel: str, title: str,
                  panel_titles=None) -> plt.Figure:
    """log-log value vs N: colour = model, line style = ``variant`` value, panel = ``panel``.

    ``df``: columns model, N, value, ``variant`` and ``panel``.
    """
    panels = list(dict.fromkeys(df["panel"]))
    variants = list(dict.fromkeys(df[variant]))
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels) + 1.6, 4.3),
                             squeeze=False, layout="constrained")
    for ax, panel in zip(axes[0], panels):
        d = df[df["panel"] == panel]
        for model in _models(set(d["model"])):
            st = model_style(model)
            for i, v in enumerate(variants):
                a = d[(d["model"] == model) & (d[variant] == v)].sort_values("N")
                if len(a):
                    ax.plot(a["N"], a["value"], VARIANT_LINES[i % len(VARIANT_LINES)],
                            marker=st["marker"], color=st["color"], ms=st["ms"],
                            mfc=st["color"] if i == 0 else "white")
        _log_axes(ax, sorted(set(d["N"])))
        _y_decade_range(ax)
        ax.set_xlabel("N (total particles)")
        ax.set_ylabel(ylabel)
        ax.set_title(panel_titles.get(panel, panel) if panel_titles else str(panel))
    handles = [Line2D([], [], color=model_style(m)["color"], marker=model_style(m)["marker"],
                      ls="-") for m in _models(set(df["model"]))]
    labels = list(_models(set(df["model"])))
    for i, v in enumerate(variants):
        handles.append(Line2D([], [], color="k", ls=VARIANT_LINES[i % len(VARIANT_LINES)],
                              marker="o", mfc="k" if i == 0 else "white"))
        labels.append(f"{variant} = {v}")
    fig.legend(handles, labels, loc="outside right center", frameon=False)
    fig.suptitle(title)
    return fig


def h_factor_sweep(df: pd.DataFrame, ylabel: str, title: str, panel_titles=None) -> plt.Figure:
    """Value vs h/dx: colour = model, line style = n, panel = ``panel`` (layout).

    ``df``: columns model, n, h_factor, value, panel.
    """
    panels = list(dict.fromkeys(df["panel"]))
    ns = sorted(set(df["n"]))
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels) + 1.6, 4.3),
                             squeeze=False, layout="constrained")
    for ax, panel in zip(axes[0], panels):
        d = df[df["panel"] == panel]
        for model in _models(set(d["model"])):
            st = model_style(model)
            for i, n in enumerate(ns):
                a = d[(d["model"] == model) & (d["n"] == n)].sort_values("h_factor")
                if len(a):
                    ax.plot(a["h_factor"], a["value"], VARIANT_LINES[i % len(VARIANT_LINES)],
                            marker=st["marker"], color=st["color"], ms=st["ms"],
                            mfc=st["color"] if i == 0 else "white")
        ax.set_yscale("log")
        ax.yaxis.set_minor_formatter(NullFormatter())
        hs = sorted(set(d["h_factor"]))
        ax.set_xticks(hs)
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        if len(hs) > 1:
            span = hs[-1] - hs[0]
            ax.set_xlim(hs[0] - 0.08 * span, hs[-1] + 0.08 * span)
        _y_decade_range(ax)
        ax.set_xlabel("h / dx")
        ax.set_ylabel(ylabel)
        ax.set_title(panel_titles.get(panel, panel) if panel_titles else str(panel))
    handles = [Line2D([], [], color=model_style(m)["color"], marker=model_style(m)["marker"],
                      ls="-") for m in _models(set(df["model"]))]
    labels = list(_models(set(df["model"])))
    for i, n in enumerate(ns):
        handles.append(Line2D([], [], color="k", ls=VARIANT_LINES[i % len(VARIANT_LINES)],
                              marker="o", mfc="k" if i == 0 else "white"))
        labels.append(f"n = {n}")
    fig.legend(handles, labels, loc="outside right center", frameon=False)
    fig.suptitle(title)
    return fig
