"""The kind-independent part of a report: page skeleton, tables, figures on disk.

A report page is a list of *sections*; each section has an ``id``, a
``title`` and a list of *blocks*, each a dict with a ``type``:

* ``{"type": "text", "text": str}``: one paragraph (escaped);
* ``{"type": "verdict", "text": str}``: one highlighted paragraph (escaped);
* ``{"type": "missing", "text": str}``: a note that something is absent;
* ``{"type": "heading", "text": str}``: a sub-heading inside the section;
* ``{"type": "table", "title": str, "html": str, "notes": [str]}``: a table
  rendered by :func:`table_html` (trusted HTML) with its notes below;
* ``{"type": "figure", "src": str, "title": str, "caption": str}``: a PNG
  file next to ``index.html``.

The generic sections (provenance, gates, failed cases, formula audit) are built
here; a kind module (e.g. :mod:`harness.report.patch`) builds the rest and
calls :func:`write_page`.
"""
from __future__ import annotations

import hashlib
import re
from pathlib import Path

import numpy as np
import pandas as pd
from jinja2 import Environment, FileSystemLoader, select_autoescape

TEMPLATES = Path(__file__).resolve().parent / "templates"
DPI = 110
NA = "–"

_env = Environment(
    loader=FileSystemLoader(str(TEMPLATES)),
    autoescape=select_autoescape(["html"]),
    trim_blocks=True,
    lstrip_blocks=True,
)


# ---------------------------------------------------------------- tables
def table_html(df: pd.DataFrame, sci=None, fixed=None, index: bool = True,
               digits: int = 2, row_styles=None) -> str:
    """HTML of ``df`` via ``DataFrame.style``: floats in scientific notation.

    ``sci`` / ``fixed``: columns formatted ``{:.2e}`` / ``{:.2f}``; by default
    every float column is scientific.  Strings are HTML-escaped; missing values
    show as a dash.  ``row_styles`` maps a row to a list of CSS strings (one
    per column), as for ``Styler.apply(axis=1)``.
    """
    if df is None or df.empty:
        return "<p class='missing'>(no rows)</p>"
    floats = [c for c in df.columns if pd.api.types.is_float_dtype(df[c])]
    if sci is None:
        sci = [c for c in floats if c not in (fixed or [])]
    fixed = list(fixed or [])
    st = df.style.format(escape="html", na_rep=NA)
    if sci:
        st = st.format(f"{{:.{digits}e}}", subset=list(sci), na_rep=NA)
    if fixed:
        st = st.format(f"{{:.{digits}f}}", subset=fixed, na_rep=NA)
    st = st.format_index(escape="html", axis=0).format_index(escape="html", axis=1)
    if row_styles is not None:
        st = st.apply(row_styles, axis=1)
    if not index:
        st = st.hide(axis="index")
    st = st.set_table_attributes('class="data"')
    # pandas names the table's CSS ids with a random uuid; one from the content keeps a
    # rebuilt page identical when its numbers are (no churn in the committed reports)
    key = df.to_csv() + repr(sci) + repr(fixed) + repr(index) + repr(row_styles is not None)
    st = st.set_uuid(hashlib.sha1(key.encode()).hexdigest()[:10])
    return st.to_html()


def _plain(value):
    """A provenance value as a short display string."""
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        return ", ".join(map(str, value))
    if isinstance(value, dict):
        return ", ".join(f"{k}={v}" for k, v in value.items())
    return str(value)


# ---------------------------------------------------------------- generic sections
def provenance_rows(suite: dict, records: list[dict]) -> list[tuple[str, str]]:
    """(key, value) pairs for the provenance block."""
    rows = [("suite", suite.get("name", "")), ("kind", suite.get("kind", "")),
            ("suite file", suite.get("path", ""))]
    for k, v in (suite.get("provenance") or {}).items():
        rows.append((str(k), _plain(v)))
    n_ok = sum(1 for r in records if r.get("status") == "ok")
    rows.append(("records", f"{len(records)} ({n_ok} ok, {len(records) - n_ok} not ok)"))
    return rows


def gates_section(gates: list[dict]) -> dict:
    """Gate summary: one row per gate, coloured by pass/fail."""
    blocks = []
    if not gates:
        blocks.append({"type": "missing", "text": "This suite defines no gates."})
    else:
        df = pd.DataFrame([{
            "gate": g.get("name", ""), "type": g.get("type", ""),
            "result": "PASS" if g.get("passed") else "FAIL",
            "why": g.get("why", ""), "detail": g.get("detail", ""),
        } for g in gates])
        n_pass = int((df["result"] == "PASS").sum())

        def colour(row):
            css = "background-color:#d9f2d9" if row["result"] == "PASS" else "background-color:#f8d0d0"
            return [css if c == "result" else "text-align:left; font-family:inherit"
                    for c in row.index]

        blocks.append({"type": "text",
                       "text": f"{n_pass} of {len(df)} gates passed."})
        blocks.append({"type": "table", "title": "",
                       "html": table_html(df, index=False, row_styles=colour), "notes": []})
    return {"id": "gates", "title": "Gates", "blocks": blocks}


def case_params(record: dict) -> list:
    """The case fields of a record's kind, in order (metrics never count)."""
    from ..cases import field_names

    return field_names(record.get("kind"))


def rank_n(g, metric) -> tuple[int, bool]:
    """The finest n among those where the most models have a value of ``metric``
    (a ranking over a half-finished resolution would compare fewer models), and
    whether every model with a value anywhere has one there."""
    g = g.dropna(subset=[metric])
    count = g.groupby("n")["model"].nunique()
    n = max(count.index, key=lambda k: (count[k], k))   # most models, then finest
    return int(n), bool(count[n] == g["model"].nunique())


def finest_each(df, keys):
    """One row per distinct value of the columns ``keys`` (e.g. the model, or the
    model and each varied parameter): the one at its own finest n.  While a
    campaign's finest cases run, the unfinished ones so still show at the n below.
    Returns the rows and the resolutions among them, for a caption."""
    order = df.sort_values("n", kind="stable")
    tags = order[list(keys)].apply(lambda col: col.map(repr))
    finest = order[~tags.duplicated(keep="last")]
    return finest, sorted({int(n) for n in finest["n"]})


def where_finest(ns) -> str:
    """Where "every model ..." of a figure was taken (see :func:`finest_each`)."""
    if len(ns) == 1:
        return f"at n = {ns[0]} (dx = {1 / ns[0]:.3g})"
    return "at its finest finished resolution (n = " + ", ".join(map(str, ns)) + ")"


def varied_params(df):
    """Case parameters other than model and n that vary within the records: the
    fields of the records' case class (:data:`harness.cases.KINDS`), so a new case
    field is seen without being listed here.  A case's dt = 0 means "from the
    limits"; the step used is the metric dt_used."""
    kind = df["kind"].iloc[0] if "kind" in df and len(df) else None
    params = case_params({"kind": kind})
    return [c for c in params if c not in ("model", "n") and c in df
            and df[c].map(repr).nunique() > 1]


def fixed_per_n(df, column) -> bool:
    """True when every resolution's records share one value of ``column``: a setting
    of the resolution series (the cylinder campaign's wall-pressure sweep at
    dx = 0.005 only), not a variant to compare at one n."""
    return bool((df.groupby("n")[column].agg(lambda v: v.map(repr).nunique()) == 1).all())


def series_blocks(df, keys, fmt=str):
    """(label, rows) per combination of ``keys``, except that combinations holding
    one resolution each, equal in every key but one, and at different n, are one
    block: a resolution series whose setting changes with n (taylor_green_h2's fixed
    steps, 0.0065 at 50^2, 0.0021125 at 100^2, ...), as :func:`fixed_per_n` finds
    such settings for a whole suite.  The label then gives that key's value at each
    n.  Without this every point of such a series is a block of its own, with no
    order and no comparison along n.  ``fmt`` formats the values of the labels.  A
    record without a value of a key (a field older records lack) keeps its rows in
    a block of its own rather than being dropped."""
    if not keys:
        return [("", df)]
    groups = [(dict(zip(keys, k if isinstance(k, tuple) else (k,))), g)
              for k, g in df.groupby(keys, sort=True, dropna=False)]
    merged, used = [], set()
    for column in keys:
        others = [c for c in keys if c != column]
        buckets = {}
        for i, (vals, g) in enumerate(groups):
            if i not in used and g["n"].nunique() == 1:
                buckets.setdefault(repr(tuple(vals[c] for c in others)), []).append(i)
        for members in buckets.values():
            ns = [int(groups[i][1]["n"].iloc[0]) for i in members]
            if len(members) < 2 or len(set(ns)) < len(ns):
                continue
            used.update(members)
            rows = pd.concat([groups[i][1] for i in members])
            head = ", ".join(f"{c} = {fmt(groups[members[0]][0][c])}" for c in others)
            along = ", ".join(f"{fmt(groups[i][0][column])} at n = {n}"
                              for n, i in sorted(zip(ns, members)))
            merged.append((min(members), (head + ", " if head else "")
                           + f"{column} per n: {along}", rows))
    plain = [(i, ", ".join(f"{c} = {fmt(v)}" for c, v in vals.items()), g)
             for i, (vals, g) in enumerate(groups) if i not in used]
    return [(label, g) for _, label, g in sorted(plain + merged, key=lambda t: t[0])]


def values_along_n(g, column) -> list[tuple]:
    """[(value, [n, ...]), ...]: each value of ``column`` with the resolutions that
    have it, in order of n (one value per n: see :func:`fixed_per_n`)."""
    by_value = {}
    for n, v in g.groupby("n")[column].first().items():
        by_value.setdefault(repr(v), (v, []))[1].append(int(n))
    return list(by_value.values())


def ensemble_keys(df):
    """With ``seed`` varied: the columns that define one ensemble (all but the seed)."""
    variant = varied_params(df)
    if "seed" not in variant:
        return None
    return ["n", "model"] + [c for c in variant if c != "seed"]


def spread_table(df, metrics):
    """Each metric's minimum, median and maximum over the seeds of one ensemble, and
    the spread (max - min) / |median|: how far a round-off-sized change of the start
    moves the result.  None when no ensemble has two seeds."""
    keys = ensemble_keys(df)
    rows = []
    for key, g in df.groupby(keys, dropna=False):
        if g["seed"].nunique() < 2:
            continue  # one case (the unperturbed lattice, say) has no spread
        row = {c: fmt_param(v) for c, v in zip(keys, key)}
        row["seeds"] = int(g["seed"].nunique())
        for metric, name in metrics:
            if metric not in g or not g[metric].notna().any():
                continue
            v = g[metric].dropna()
            med = float(v.median())
            row[f"{name}: min"] = float(v.min())
            row[f"{name}: median"] = med
            row[f"{name}: max"] = float(v.max())
            row[f"{name}: spread"] = (float(v.max() - v.min()) / abs(med)) if med else np.nan
        rows.append(row)
    if not rows:
        return None  # no ensemble with two seeds yet
    table = pd.DataFrame(rows).set_index(keys)
    return {"type": "table", "title": "Spread over seeds (one row per ensemble)",
            "html": table_html(table), "frame": table,
            "notes": ["spread = (max - min) / |median| over the ensemble's cases. Two models "
                      "whose medians differ by less than their spreads are not ranked by "
                      "this flow. Cases without a second seed (the unperturbed start) are "
                      "in the per-case results, not here."]}


def fmt_param(v) -> str:
    """A parameter value for a label: numbers compactly, anything else as text."""
    if isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool):
        return f"{v:g}"
    return str(v)


def failed_section(records: list[dict]) -> dict | None:
    """The records whose status is not "ok" (excluded from every other section)."""
    bad = [r for r in records if r.get("status") != "ok"]
    if not bad:
        return None
    # the case parameters that differ between the records say which case each one is
    varying = [k for k in case_params(bad[0])
               if k in ("model", "n") or len({repr(r.get(k)) for r in records}) > 1]
    df = pd.DataFrame([{"case_id": r.get("case_id", ""),
                        **{k: r.get(k) for k in varying},
                        "status": r.get("status", ""),
                        "error": r.get("error", "")} for r in bad])
    return {"id": "failed", "title": "Failed cases", "blocks": [
        {"type": "text", "text": f"{len(df)} case(s) did not finish; they are excluded "
                                 "from every table and figure above."},
        {"type": "table", "title": "", "html": table_html(df, index=False),
         "notes": []},
    ]}


def formula_audit() -> list[dict]:
    """The rows of ``harness.audit.FORMULA_AUDIT``."""
    from ..audit import FORMULA_AUDIT

    return list(FORMULA_AUDIT)


def audit_section() -> dict:
    rows = formula_audit()
    cols = ["equation", "printed", "verdict", "implemented", "test"]
    df = pd.DataFrame(rows)
    df = df[[c for c in cols if c in df] + [c for c in df if c not in cols]]
    return {"id": "audit", "title": "Formula audit", "blocks": [
        {"type": "text", "text": "Every printed equation of the paper that the harness "
                                 "implements, the verdict on it as printed, where it is "
                                 "implemented and the test that checks the verdict."},
        {"type": "table", "title": "",
         "html": table_html(df, index=False, row_styles=_left_aligned), "notes": []},
    ]}


def _left_aligned(row):
    return ["text-align:left; font-family:inherit"] * len(row)


# ---------------------------------------------------------------- figures
def slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_")


def orders_block(g: pd.DataFrame, metrics, title: str) -> dict | None:
    """Table block of each model's convergence order in dx for each (metric, label),
    over the resolutions where the metric has a value; None when no model has two."""
    from ..analysis import fit_order

    rows = []
    for metric, label in metrics:
        if metric not in g:
            continue
        for model, m in g.groupby("model"):
            m = m.sort_values("n").dropna(subset=[metric])
            if m["n"].nunique() >= 2:
                rows.append({"quantity": label, "model": model,
                             "order in dx": fit_order(m["n"], m[metric]),
                             "n range": f"{m['n'].min()}-{m['n'].max()}"})
    if not rows:
        return None
    return {"type": "table", "title": title,
            "html": table_html(pd.DataFrame(rows), index=False, fixed=["order in dx"]),
            "notes": ["Least-squares slope of log(error) against log(n)."]}


def clear_figures(out_dir: Path) -> None:
    """Remove the ``fig*.png`` files of a previous build, so none is left stale."""
    for f in Path(out_dir).glob("fig*.png"):
        f.unlink()


def save_figure(fig, out_dir: Path, name: str) -> str:
    """Save ``fig`` as ``out_dir/name.png`` (dpi 110), close it, return the file name.

    The PNG is stored with a 256-colour palette (Pillow, which matplotlib already
    needs): the committed campaign reports hold ~100 figures, and the palette
    halves their size (a |u| map: 87 kB -> 45 kB) with no visible change, since a
    plot has far fewer distinct colours than that.
    """
    import io

    import matplotlib.pyplot as plt
    from PIL import Image

    fname = f"{slug(name)}.png"
    buf = io.BytesIO()
    fig.savefig(buf, dpi=DPI, format="png")
    plt.close(fig)
    buf.seek(0)
    with Image.open(buf) as im:
        im.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT,
                                   dither=Image.Dither.NONE).save(
            Path(out_dir) / fname, optimize=True)
    return fname


def figure_block(fig, out_dir: Path, name: str, title: str, caption: str) -> dict:
    return {"type": "figure", "src": save_figure(fig, out_dir, name),
            "title": title, "caption": caption}


# ---------------------------------------------------------------- page
def write_page(out_dir: Path, suite: dict, records: list[dict], gates: list[dict],
               sections: list[dict], template: str = "page.html") -> Path:
    """Render the page: header, provenance, gates, ``sections``, failed cases, audit."""
    out_dir = Path(out_dir)
    all_sections = [gates_section(gates), *sections]
    failed = failed_section(records)
    if failed:
        all_sections.append(failed)
    all_sections.append(audit_section())
    page = _env.get_template(template).render(
        title=suite.get("name", "report"),
        description=suite.get("description", ""),
        provenance=provenance_rows(suite, records),
        sections=all_sections,
    )
    path = out_dir / "index.html"
    path.write_text(page, encoding="utf-8")
    return path


def geo_mean(values) -> float:
    v = np.asarray(list(values), dtype=float)
    v = v[np.isfinite(v) & (v > 0)]
    return float(np.exp(np.log(v).mean())) if len(v) else float("nan")
