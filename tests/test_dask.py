"""The Dask executor: same records as a serial run, records as they arrive, resume after a kill.

Uses a ``distributed.LocalCluster`` of 2 worker processes (module fixture,
reached by its ``tcp://`` address, i.e. the path of a remote scheduler) and,
through the CLI, ``--dask LOCAL:2`` (a cluster the run starts itself).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from harness import cli
from harness.runner import ExecutorError, Store, parse_dask_address, run_suite
from harness.suite import load_suite
from conftest import TINY_GATE, tiny_suite

distributed = pytest.importorskip(
    "distributed", reason="dask[distributed] is not installed: pip install -e '.[dask]' "
                          "(the test extra includes it)")
pytestmark = pytest.mark.dask

TINY = tiny_suite(gate=False)


# the first case is tiny, the others take a good fraction of a second each,
# so the client can be killed after the first record and before the last
SLOW = """
name = "slow"
kind = "patch"
[defaults]
repeats = 3
layout = "disordered"
[[cases]]
model = "VISC-03"
n = [8, 200, 220, 240, 260]
"""

# physics of a record: everything but timings, provenance and the host's thread count
NOT_PHYSICS = {"provenance", "wall_time_s", "threads", "pairs_per_second"}


def physics(record):
    return {k: v for k, v in record.items() if k not in NOT_PHYSICS and not k.startswith("time_")}


def write(tmp_path, text, name):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.fixture(scope="module")
def cluster():
    import logging

    from dask.distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=logging.ERROR) as c:
        with Client(c) as client:
            yield c, client


def _numba_load_counts():
    """On a worker: for every numba dispatcher of the harness, how often each signature
    was compiled or loaded from the on-disk cache in this process."""
    import sys as _sys

    from numba.core.registry import CPUDispatcher

    out = {}
    for name, mod in list(_sys.modules.items()):
        if not name.startswith("harness") or mod is None:
            continue
        for attr, f in vars(mod).items():
            if isinstance(f, CPUDispatcher):
                for sig, n in {**f.stats.cache_hits}.items():
                    out[f"{name}.{attr}{sig}"] = out.get(f"{name}.{attr}{sig}", 0) + n
                for sig, n in {**f.stats.cache_misses}.items():
                    out[f"{name}.{attr}{sig}"] = out.get(f"{name}.{attr}{sig}", 0) + n
    return out


def test_dask_records_equal_the_serial_ones_and_numba_compiles_once_per_worker(
        tmp_path, cluster):
    c, client = cluster
    suite = load_suite(write(tmp_path, TINY, "tiny.toml"))
    serial, dasked = Store(tmp_path / "serial"), Store(tmp_path / "dask")
    run_suite(suite, serial, progress=False)
    summary = run_suite(suite, dasked, dask=c.scheduler_address, progress=False)
    assert (summary.ok, summary.skipped, summary.failed) == (8, 0, [])
    a = {r["case_id"]: r for r in serial.records("tiny")}
    b = {r["case_id"]: r for r in dasked.records("tiny")}
    assert sorted(a) == sorted(b) == sorted(suite.ids())
    for cid in a:
        assert physics(a[cid]) == physics(b[cid]), cid
    # every worker ran cases, and loaded or compiled each numba signature only once
    # however many cases it ran (no recompiling per task)
    counts = client.run(_numba_load_counts)
    assert len(counts) == 2
    for worker, per_sig in counts.items():
        assert per_sig, f"{worker}: ran no case"
        assert set(per_sig.values()) == {1}, (worker, per_sig)
    # a second suite on the same workers: still once per signature
    run_suite(suite, Store(tmp_path / "again"), dask=c.scheduler_address, progress=False)
    for worker, per_sig in client.run(_numba_load_counts).items():
        assert set(per_sig.values()) == {1}, (worker, per_sig)


def test_cli_run_and_gate_on_a_local_cluster_match_the_serial_run(tmp_path, capsys, cluster):
    c, _ = cluster
    text = TINY + TINY_GATE
    p = write(tmp_path, text.replace('n = [10, 20]', 'n = [10, 16]'), "tiny.toml")
    st, ser = tmp_path / "st", tmp_path / "serial"
    assert cli.main(["run", str(p), "--store", str(st), "--no-report", "--no-progress",
                     "--dask", "LOCAL:2"]) == 0
    assert "8 cases, 0 already done, 8 run, 0 failed" in capsys.readouterr().out
    assert cli.main(["run", str(p), "--store", str(ser), "--no-report", "--no-progress"]) == 0
    a = {r["case_id"]: physics(r) for r in Store(st).records("tiny")}
    b = {r["case_id"]: physics(r) for r in Store(ser).records("tiny")}
    assert len(a) == 8 and a == b
    capsys.readouterr()
    # gate: nothing left to run, so no cluster is started; then a fresh store on the
    # module's cluster by its address
    assert cli.main(["gate", str(p), "--store", str(st), "--dask", "LOCAL:2"]) == 0
    assert cli.main(["gate", str(p), "--store", str(tmp_path / "g"),
                     "--dask", c.scheduler_address]) == 0
    assert "1/1 gates passed" in capsys.readouterr().out
    assert len(Store(tmp_path / "g").records("tiny")) == 8


def _records(d: Path):
    return {p: p.stat().st_mtime_ns for p in d.glob("*.json") if not p.name.startswith(".")}


def test_killed_client_loses_only_cases_in_flight_and_a_rerun_resumes(tmp_path, cluster):
    c, _ = cluster
    suite_file = write(tmp_path, SLOW, "slow.toml")
    suite = load_suite(suite_file)
    store_dir = tmp_path / "st"
    cmd = [sys.executable, "-m", "harness", "run", str(suite_file), "--store", str(store_dir),
           "--no-report", "--no-progress", "--dask", "LOCAL:2"]
    # own session: the client and its LocalCluster's worker processes form one
    # process group, killed together (as a lost login or a kill -9 would)
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, cwd=tmp_path)
    recs = {}
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            recs = _records(store_dir / "slow") if (store_dir / "slow").is_dir() else {}
            if recs:
                break
            time.sleep(0.02)
        assert recs, "no record appeared: " + (proc.stdout.read().decode()
                                               if proc.poll() is not None else "timeout")
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(timeout=30)
        proc.stdout.close()
    before = _records(store_dir / "slow")
    n_total = len(suite.cases)
    assert 1 <= len(before) < n_total, f"{len(before)} of {n_total} records before the kill"
    # the records written before the kill are complete and ok
    store = Store(store_dir)
    assert all(r["status"] == "ok" for r in store.records("slow"))
    # rerun (here on the module's cluster, by its tcp:// address): only the missing cases run
    summary = run_suite(suite, store, dask=c.scheduler_address, progress=False)
    assert summary.skipped == len(before) and summary.ok == n_total - len(before)
    after = _records(store_dir / "slow")
    assert len(after) == n_total
    for p, stamp in before.items():
        assert after[p] == stamp, f"{p.name} was recomputed"


@pytest.mark.parametrize("address,message", [
    ("LOCAL:0", "LOCAL:N needs N >= 1"),
    ("LOCAL:two", "expected LOCAL:N with an integer"),
    ("my-cluster", "expected LOCAL:N or a scheduler address such as tcp://host:8786"),
    ("tcp://", "expected LOCAL:N or a scheduler address"),
])
def test_bad_addresses_are_one_line_errors(tmp_path, capsys, address, message):
    with pytest.raises(ExecutorError, match=message):
        parse_dask_address(address)
    p = write(tmp_path, TINY, "tiny.toml")
    assert cli.main(["run", str(p), "--store", str(tmp_path / "st"), "--dask", address]) == 2
    err = capsys.readouterr().err
    assert err.startswith("harness: error: --dask = ") and message in err
    assert err.strip().count("\n") == 0
    assert not (tmp_path / "st").exists()  # failed before anything ran


def test_good_addresses_parse():
    assert parse_dask_address("LOCAL:3") == ("local", 3)
    assert parse_dask_address("local:1") == ("local", 1)
    assert parse_dask_address("tcp://10.0.0.5:8786") == ("remote", "tcp://10.0.0.5:8786")
    assert parse_dask_address("localhost:8786") == ("remote", "localhost:8786")


def test_unreachable_scheduler_is_a_one_line_error(tmp_path, capsys, monkeypatch):
    import socket

    from harness import runner

    monkeypatch.setattr(runner, "DASK_CONNECT_TIMEOUT", "1s")

    with socket.socket() as sock:  # a free port nobody listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    p = write(tmp_path, TINY.replace('n = [10, 20]', 'n = [10]'), "tiny.toml")
    code = cli.main(["run", str(p), "--store", str(tmp_path / "st"), "--no-report",
                     "--no-progress", "--dask", f"tcp://127.0.0.1:{port}"])
    err = capsys.readouterr().err
    assert code == 2 and "cannot connect to the scheduler" in err
    assert err.startswith("harness: error: ") and err.strip().count("\n") == 0


def test_dask_missing_says_how_to_install(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    p = write(tmp_path, TINY, "tiny.toml")
    assert cli.main(["run", str(p), "--store", str(tmp_path / "st"), "--dask", "LOCAL:2"]) == 2
    err = capsys.readouterr().err
    assert "dask is not installed: pip install -e '.[dask]'" in err


def test_dask_and_jobs_together_is_a_user_error(tmp_path, capsys):
    p = write(tmp_path, TINY, "tiny.toml")
    assert cli.main(["run", str(p), "--dask", "LOCAL:2", "-j", "2"]) == 2
    assert "use one or the other" in capsys.readouterr().err
