"""Provenance of a record: the code's commit from when the process imported it, the
date of each record."""
from harness import provenance as prov


def test_each_record_gets_its_own_date_and_dict(monkeypatch):
    """A worker writes many records: each must carry the date it was written (they
    used to share the first one's: one cached dict per process), and a record that
    edits its provenance must not change the next one's."""
    dates = iter(["2026-12-15T05:00:00+00:00", "2026-12-15T06:00:00+00:00"])
    monkeypatch.setattr(prov, "_now", lambda: next(dates))
    a, b = prov.provenance(), prov.provenance()
    assert (a["date"], b["date"]) == ("2026-12-15T05:00:00+00:00",
                                      "2026-12-15T06:00:00+00:00")
    a["git_commit"] = "edited"
    assert b["git_commit"] == prov.CODE_COMMIT != "edited"
    for key in ("harness", "git_commit", "python", "numpy", "numba", "scipy", "pyamg",
                "host", "machine", "cpu_target", "blas", "cpu_count", "date"):
        assert key in b
    # what numba compiles for, e.g. "skylake-avx512": a real name, not the fallback
    assert b["cpu_target"] not in ("", "unknown", "generic")
    # the BLAS kernels NumPy and SciPy use, which set the CG's round-off
    assert b["blas"] not in ("", "unknown", "none found")


def test_the_commit_is_the_one_imported(monkeypatch):
    """HEAD moving during a sweep does not change the code that runs, so the records
    keep naming the commit taken at import."""
    monkeypatch.setattr(prov, "_git_commit", lambda: "a-later-commit")
    assert prov.provenance()["git_commit"] == prov.CODE_COMMIT != "a-later-commit"
