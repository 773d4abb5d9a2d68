"""Published reference data, with provenance, as tidy pandas tables.

Data files live in ``reference/`` at the repository root, or in the folder named
by the ``HARNESS_REFERENCE`` environment variable.  Each CSV file starts with
``#`` lines giving its source, units and notes:

* ``zheng2018/``: Tables 1-3 of Zheng, Ma & Shao (2018), *Study on SPH
  viscosity term formulations*, Appl. Sci. 8:249.  These are the Eq. (21) mean
  error for uniform (Table 1) and non-uniform (Table 2) particles, and the CPU
  time in s (Table 3), transcribed by hand.  The Table 1 VISC-02 value at
  100 x 100 (6.45e-06) is kept as printed and annotated as an evident
  misprint.
* ``ghia1982/``: Tables I (u on x = 0.5) and II (v on y = 0.5) of Ghia, Ghia
  & Shin (1982), J. Comput. Phys. 48:387-411, copied verbatim from the
  project's shared data.  Two printed values are suspicious and are flagged
  (see ``GHIA_FLAGGED``).  They are kept as published, and ``ghia_profile``
  leaves them out unless asked.

See ``reference/*/README.md`` for details.
"""
from __future__ import annotations

import io
import os
import re
from pathlib import Path

import numpy as np
import pandas as pd

REFERENCE_DIR = (
    Path(os.environ["HARNESS_REFERENCE"])
    if os.environ.get("HARNESS_REFERENCE")
    else Path(__file__).resolve().parent.parent / "reference"
)

PAPER_TABLES = {
    1: "zheng2018/table1_uniform_error.csv",
    2: "zheng2018/table2_disordered_error.csv",
    3: "zheng2018/table3_cpu_time.csv",
}

# component -> (file, coordinate column)
GHIA_FILES = {
    "u": ("ghia1982/ghia1982_u_x0.5.csv", "y"),
    "v": ("ghia1982/ghia1982_v_y0.5.csv", "x"),
}
GHIA_RE = (100, 400, 1000, 3200, 5000, 7500, 10000)
# Suspicious printed values, as (Re, coord).  They are kept as published.
GHIA_FLAGGED = {
    "u": [(10000, 0.5000)],  # Table I: +0.03111, neighbouring Re are negative
    "v": [(400, 0.9063)],  # Table II: -0.23827, off the smooth profile
}

_CELL_NOTE = re.compile(r"^Note \[(?P<model>[^,\]]+),\s*n=(?P<n>\d+)\]:\s*(?P<text>.*)$")


def read_annotated_csv(path) -> tuple[pd.DataFrame, list[str]]:
    """Read a CSV file with ``#`` header notes; return (data, note lines without '# ')."""
    if not Path(path).is_file():
        raise FileNotFoundError(
            f"{path}: reference data not found (reference directory {REFERENCE_DIR}; "
            "install with 'pip install -e .' from a clone, or set HARNESS_REFERENCE)")
    notes, rows = [], []
    for line in Path(path).read_text().splitlines():
        if line.startswith("#"):
            notes.append(line[1:].strip())
        elif line.strip():
            rows.append(line)
    return pd.read_csv(io.StringIO("\n".join(rows))), notes


def paper_table(number: int) -> pd.DataFrame:
    """Zheng et al. (2018) Table 1, 2 or 3 in long form: n, model, value, note."""
    if number not in PAPER_TABLES:
        raise ValueError(f"paper table must be one of {sorted(PAPER_TABLES)}, got {number!r}")
    wide, notes = read_annotated_csv(REFERENCE_DIR / PAPER_TABLES[number])
    df = wide.melt(id_vars="n", var_name="model", value_name="value")
    df = df.astype({"n": int, "model": str, "value": float})
    df["note"] = ""
    for m in filter(None, map(_CELL_NOTE.match, notes)):
        cell = (df["model"] == m["model"]) & (df["n"] == int(m["n"]))
        df.loc[cell, "note"] = m["text"]
    return df


def ghia(component: str) -> pd.DataFrame:
    """Ghia et al. (1982) Table I ('u') or II ('v') in long form: coord, Re, value, flagged."""
    if component not in GHIA_FILES:
        raise ValueError(f"component must be one of {sorted(GHIA_FILES)}, got {component!r}")
    fname, coord = GHIA_FILES[component]
    wide, _ = read_annotated_csv(REFERENCE_DIR / fname)
    df = wide.rename(columns={coord: "coord"}).melt(
        id_vars="coord", var_name="Re", value_name="value"
    )
    df["Re"] = df["Re"].str.removeprefix("Re").astype(int)
    df = df.astype({"coord": float, "value": float})
    df["flagged"] = False
    for re_, c in GHIA_FLAGGED[component]:
        df.loc[(df["Re"] == re_) & np.isclose(df["coord"], c), "flagged"] = True
    return df


def ghia_profile(component: str, Re: int, include_flagged: bool = False) -> pd.DataFrame:
    """One Ghia et al. profile (coord, value) sorted by coord; flagged points dropped by default."""
    if Re not in GHIA_RE:
        raise ValueError(f"Re={Re!r} not in the Ghia tables; available Re: {list(GHIA_RE)}")
    df = ghia(component)
    df = df[df["Re"] == Re]
    if not include_flagged:
        df = df[~df["flagged"]]
    return df[["coord", "value"]].sort_values("coord").reset_index(drop=True)
