"""harness report (no suite): reports/index.html over every suite in the store."""
import html as _html
import json

import pytest

from harness import cli
from harness.report.index import build_index, openfoam_version, suite_files
from harness.runner import Store, run_suite
from harness.suite import load_suite
from conftest import tiny_suite

TINY = tiny_suite(description="Tiny patch suite.") + """[[gates]]
name = "an impossible gate"
type = "max_value"
why = "to see a FAIL"
metric = "err_eq21"
max = 1e-30
"""


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("index")
    suites = tmp / "suites"
    suites.mkdir()
    (suites / "tiny.toml").write_text(TINY)
    (suites / "passing.toml").write_text(
        TINY.replace('name = "tiny"', 'name = "passing"').split("[[gates]]\nname = \"an")[0])
    (suites / "broken.toml").write_text("this is not toml [")
    store = Store(tmp / "results")
    for name in ("tiny", "passing"):
        run_suite(load_suite(suites / f"{name}.toml"), store, progress=False)
    # a store folder without a suite file, and one of a kind without a report builder
    orphan = [r for r in store.records("tiny") if r["n"] == 10][:2]
    for r in orphan:
        store.write({**r, "suite": "orphan"})
    store.write({"case_id": "cav-1", "suite": "cavity_x", "kind": "cavity-unknown",
                 "status": "ok", "wall_time_s": 2.5})
    # resumed from a checkpoint: the process ran 1.5 s, the solver 40 s over every leg
    store.write({"case_id": "cav-2", "suite": "cavity_x", "kind": "cavity-unknown",
                 "status": "ok", "wall_time_s": 1.5, "solver_wall_s": 40.0})
    result = build_index(store.root, tmp / "reports", suites)
    return tmp, result, result.path.read_text(encoding="utf-8")


def test_suite_files_by_name(tmp_path):
    (tmp_path / "a.toml").write_text('name = "alpha"\nkind = "patch"')
    (tmp_path / "b.toml").write_text('kind = "patch"')
    (tmp_path / "c.toml").write_text("[[[")
    assert {k: [p.name for p in v] for k, v in suite_files(tmp_path).items()} == {
        "alpha": ["a.toml"], "b": ["b.toml"]}


def test_index_lists_every_suite_with_its_gates(built):
    tmp, result, page = built
    assert result.path == tmp / "reports" / "index.html"
    by = {e.name: e for e in result.suites}
    assert sorted(by) == ["cavity_x", "orphan", "passing", "tiny"]
    assert by["tiny"].result == "FAIL" and len(by["tiny"].gates) == 2
    assert by["passing"].result == "PASS"
    assert by["orphan"].result == "no gates" and "no suite file" in by["orphan"].problem
    assert by["orphan"].page == "orphan/index.html" and by["orphan"].n_records == 2
    assert by["cavity_x"].page == "" and "no page" in by["cavity_x"].problem
    assert by["cavity_x"].wall_time_s == pytest.approx(2.5 + 40.0)
    assert result.problems == [("cavity_x", by["cavity_x"].problem)]
    assert result.failed_gates == ["tiny"]
    for name in ("tiny", "passing", "orphan"):
        assert (tmp / "reports" / name / "index.html").is_file()
        assert f'href="{name}/index.html"' in page
        assert by[name].figures and all((tmp / "reports" / f).is_file() for f in by[name].figures)
    text = _html.unescape(page)
    assert "1 suite(s) pass every gate, 1 fail at least one, 2 have no gates." in text
    assert "an impossible gate" in text and "FAIL" in text and "PASS" in text
    assert "http://" not in page and "https://" not in page  # offline


def test_provenance_block(built):
    tmp, result, page = built
    text = _html.unescape(page)
    for key in ("git commit (this build)", "packages", "numpy", "numba", "OpenFOAM",
                "machine", "date (this build)", "total wall time of the records"):
        assert key in text, key
    total = sum(e.wall_time_s for e in result.suites)
    assert f"{total:.1f} s" in text
    assert openfoam_version() in text


def test_cli_report_all(built, capsys, monkeypatch):
    import harness.report.index as index_module

    tmp, result, _ = built
    seen = {}

    def fake(store, reports, suites):  # the pages are built in the fixture already
        seen.update(store=store, reports=reports, suites=suites)
        return result

    monkeypatch.setattr(index_module, "build_index", fake)
    args = ["report", "--store", str(tmp / "results"), "--reports", str(tmp / "r2"),
            "--suites", str(tmp / "suites")]
    # cavity_x has no page: exit 1, the others are listed with their pages
    for extra in ([], ["--all"]):
        assert cli.main(args + extra) == 1
        out = capsys.readouterr().out
        assert "FAIL     tiny" in out and "PASS     passing" in out and "no page" in out
        assert f"index: {result.path}" in out
        assert seen == {"store": str(tmp / "results"), "reports": str(tmp / "r2"),
                        "suites": str(tmp / "suites")}
    assert cli.main(["report", str(tmp / "suites" / "tiny.toml"), "--all"]) == 2
    assert "not both" in capsys.readouterr().err
    assert cli.main(["report", "--store", str(tmp / "nothing")]) == 2
    assert "no such result store" in capsys.readouterr().err


def test_cli_report_all_exit_0_when_every_page_builds(built, capsys):
    tmp, _, _ = built
    store = Store(tmp / "results")
    clean = tmp / "clean"
    for r in store.records("passing"):
        Store(clean).write(r)
    assert cli.main(["report", "--store", str(clean), "--reports", str(tmp / "r3"),
                     "--suites", str(tmp / "suites")]) == 0
    assert "PASS     passing" in capsys.readouterr().out
    page = (tmp / "r3" / "index.html").read_text()
    assert json.dumps("passing")[1:-1] in page


def test_index_ranks_the_models_of_each_block_from_the_records(built):
    tmp, result, page = built
    by = {e.name: e for e in result.suites}
    # the disordered layout's amplitude varies with it, so the blocks name both
    rows = {r["block"].split(",")[0]: r for r in by["tiny"].ranking.to_dict("records")}
    assert sorted(rows) == ["layout = disordered", "layout = uniform"]
    records = Store(tmp / "results").records("tiny")
    for layout in ("uniform", "disordered"):
        at = sorted((r["err_eq21"], r["model"]) for r in records
                    if r["layout"] == layout and r["n"] == 20)
        row = rows[f"layout = {layout}"]
        assert row["n"] == 20
        assert row["ranking"] == " < ".join(f"{m} {e:.2e}" for e, m in at)
        assert row["best"].startswith(at[0][1])
    text = _html.unescape(page)
    assert "Which model is best where" in text and 'href="#ranking"' in page
    assert rows["layout = disordered"]["ranking"] in text
