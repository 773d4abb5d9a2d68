import re
from pathlib import Path

import numpy as np
import pytest

from harness import reference as ref

SHARED_DATA = Path("/work/shared/data")
SEED = Path("/work/shared/seed/000_59a9aab498c20a9c.txt")
MODELS = ["VISC-01", "VISC-02", "VISC-03", "VISC-04"]


@pytest.mark.parametrize("number", [1, 2, 3])
def test_paper_table_shape(number):
    df = ref.paper_table(number)
    assert list(df.columns) == ["n", "model", "value", "note"]
    assert len(df) == 20
    assert sorted(df["n"].unique()) == [20, 40, 60, 80, 100]
    assert sorted(df["model"].unique()) == MODELS
    assert df["n"].dtype.kind == "i" and df["value"].dtype.kind == "f"


@pytest.mark.parametrize(
    "number, model, n, value",
    [
        (1, "VISC-01", 20, 5.00e-05),
        (1, "VISC-03", 40, 2.37e-07),
        (1, "VISC-04", 100, 5.39e-09),
        (1, "VISC-02", 100, 6.45e-06),  # kept as printed
        (2, "VISC-03", 60, 5.25e-06),
        (2, "VISC-04", 20, 2.84e-03),
        (2, "VISC-02", 80, 2.94e-04),
        (3, "VISC-04", 100, 4.722),
        (3, "VISC-01", 20, 0.089),
        (3, "VISC-03", 80, 3.500),
    ],
)
def test_paper_table_values(number, model, n, value):
    df = ref.paper_table(number)
    (got,) = df.loc[(df["model"] == model) & (df["n"] == n), "value"]
    assert got == pytest.approx(value, rel=1e-12)


def test_paper_table_misprint_note():
    df = ref.paper_table(1)
    noted = df[df["note"] != ""]
    assert len(noted) == 1
    row = noted.iloc[0]
    assert (row["model"], row["n"]) == ("VISC-02", 100)
    assert "misprint" in row["note"]
    assert (ref.paper_table(2)["note"] == "").all()
    assert (ref.paper_table(3)["note"] == "").all()


@pytest.mark.parametrize("number", [0, 4, "1"])
def test_paper_table_bad_number(number):
    with pytest.raises(ValueError):
        ref.paper_table(number)


def test_read_annotated_csv_notes():
    df, notes = ref.read_annotated_csv(ref.REFERENCE_DIR / ref.PAPER_TABLES[2])
    assert list(df.columns) == ["n"] + MODELS
    assert notes[0].startswith("Source: Zheng, Ma & Shao (2018)")
    assert not any(line.startswith("#") for line in notes)


@pytest.mark.parametrize("component", ["u", "v"])
def test_ghia_shape(component):
    df = ref.ghia(component)
    assert list(df.columns) == ["coord", "Re", "value", "flagged"]
    assert len(df) == 17 * 7
    assert sorted(df["Re"].unique()) == list(ref.GHIA_RE)
    assert (df.groupby("Re").size() == 17).all()
    assert df["flagged"].dtype == bool


@pytest.mark.parametrize(
    "component, Re, coord, value",
    [
        ("u", 1000, 0.4531, -0.10648),
        ("u", 100, 0.9766, 0.84123),
        ("u", 3200, 0.1016, -0.41933),
        ("u", 10000, 0.5000, 0.03111),  # flagged, kept as published
        ("v", 400, 0.9063, -0.23827),  # flagged, kept as published
        ("v", 1000, 0.1563, 0.37095),
        ("v", 7500, 0.9609, -0.55216),
        ("v", 100, 0.5000, 0.05454),
    ],
)
def test_ghia_values(component, Re, coord, value):
    df = ref.ghia(component)
    (got,) = df.loc[(df["Re"] == Re) & np.isclose(df["coord"], coord), "value"]
    assert got == pytest.approx(value, rel=1e-12)


def test_ghia_flagged_points():
    flagged = [
        (c, row.Re, row.coord)
        for c in "uv"
        for row in ref.ghia(c).query("flagged").itertuples()
    ]
    assert flagged == [("u", 10000, 0.5), ("v", 400, 0.9063)]


def test_ghia_profile_excludes_flagged_by_default():
    p = ref.ghia_profile("u", 10000)
    assert len(p) == 16 and not np.isclose(p["coord"], 0.5).any()
    full = ref.ghia_profile("u", 10000, include_flagged=True)
    assert len(full) == 17
    assert full.loc[np.isclose(full["coord"], 0.5), "value"].item() == 0.03111
    assert len(ref.ghia_profile("v", 400)) == 16
    assert len(ref.ghia_profile("v", 1000)) == 17


def test_ghia_profile_sorted():
    p = ref.ghia_profile("v", 100)
    assert list(p.columns) == ["coord", "value"]
    assert p["coord"].is_monotonic_increasing
    assert p["coord"].iloc[0] == 0.0 and p["coord"].iloc[-1] == 1.0


def test_ghia_bad_arguments():
    with pytest.raises(ValueError):
        ref.ghia("w")
    with pytest.raises(ValueError, match="10000"):
        ref.ghia_profile("u", 2000)
    with pytest.raises(ValueError):
        ref.ghia_profile("w", 100)


def test_reference_dir_env(monkeypatch, tmp_path):
    import importlib

    monkeypatch.setenv("HARNESS_REFERENCE", str(tmp_path))
    try:
        assert importlib.reload(ref).REFERENCE_DIR == tmp_path
    finally:
        monkeypatch.delenv("HARNESS_REFERENCE")
        importlib.reload(ref)
    assert ref.REFERENCE_DIR == Path(ref.__file__).resolve().parent.parent / "reference"


@pytest.mark.skipif(not SHARED_DATA.is_dir(), reason=f"{SHARED_DATA} not available")
@pytest.mark.parametrize("name", ["ghia1982_u_x0.5.csv", "ghia1982_v_y0.5.csv"])
def test_ghia_copies_byte_identical(name):
    copy = ref.REFERENCE_DIR / "ghia1982" / name
    assert copy.read_bytes() == (SHARED_DATA / name).read_bytes()


_SCI = re.compile(r"([\d.]+)\s*\\?t?imes\s*10\^\{(-?\d+)\}")  # "$5.00 \times 10^{-5}$"


def _seed_number(cell):
    m = _SCI.search(cell)
    return float(m[1]) * 10.0 ** int(m[2]) if m else float(cell)


def _seed_tables():
    """Parse the three Section 4 tables of the seed text: {number: 5 rows of 4 values}."""
    text = SEED.read_text()
    tables = {}
    for number in (1, 2, 3):
        block = text[text.index("Particle No.", text.index(f"Table {number}.")):]
        lines = block.splitlines()[1:6]
        tables[number] = [[_seed_number(c) for c in line.split("\t")[1:]] for line in lines]
    return tables


@pytest.mark.skipif(not SEED.is_file(), reason=f"{SEED} not available")
def test_paper_tables_match_seed_text():
    for number, rows in _seed_tables().items():
        wide, _ = ref.read_annotated_csv(ref.REFERENCE_DIR / ref.PAPER_TABLES[number])
        np.testing.assert_allclose(wide[MODELS].to_numpy(), rows, rtol=1e-12)
