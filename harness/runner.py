"""Runner and resumable Store.

The Store keeps one JSON record per finished case at
``<root>/<suite>/<case-id>.json``, written to a temporary file and renamed,
so a record is either complete or absent.  A run skips cases whose record
says ``status = "ok"`` (unless ``force``); failed cases are retried.  Cases
run serially, on a local process pool (``jobs > 1``) or on a Dask cluster
(``dask="LOCAL:N"`` starts a ``distributed.LocalCluster`` of N worker
processes; ``dask="tcp://host:8786"`` connects to a running scheduler).  Each
record is written by this process the moment its case finishes, so a killed
run -- or a lost worker -- loses only the cases in flight; a rerun resumes.
"""
from __future__ import annotations

import json
import multiprocessing
import os
import shutil
import re
import tempfile
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from .cases import case_id
from .cases.base import case_fields, fill_id_neutral, record_status, stale_record
from .provenance import provenance


class Store:
    """Result records of suites under one root directory."""

    def __init__(self, root):
        self.root = Path(root)

    def suite_dir(self, suite: str) -> Path:
        return self.root / suite

    def path(self, suite: str, cid: str) -> Path:
        return self.suite_dir(suite) / f"{cid}.json"

    def checkpoint_dir(self, suite: str) -> Path:
        """Where the suite's long cases keep their checkpoints."""
        return self.suite_dir(suite) / ".checkpoints"

    def read(self, suite: str, cid: str) -> dict | None:
        p = self.path(suite, cid)
        try:
            return json.loads(p.read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return None

    def is_done(self, suite: str, cid: str, cls=None) -> bool:
        """A finished record of the case; with its class ``cls``, not a stale one
        (:func:`~harness.cases.base.stale_record`)."""
        rec = self.read(suite, cid)
        return rec is not None and record_status(cls, rec) == "ok"

    def write(self, record: dict) -> Path:
        d = self.suite_dir(record["suite"])
        d.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp-", suffix=".json")
        try:
            with os.fdopen(fd, "w") as fh:
                json.dump(record, fh, indent=1, allow_nan=True)
            os.replace(tmp, self.path(record["suite"], record["case_id"]))
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return self.path(record["suite"], record["case_id"])

    def records(self, suite: str, ids=None) -> list[dict]:
        """Records of ``suite`` (only those in ``ids`` when given)."""
        d = self.suite_dir(suite)
        if not d.is_dir():
            return []
        wanted = None if ids is None else set(ids)
        out = []
        for p in sorted(d.glob("*.json")):
            if p.name.startswith(".tmp-"):  # a write cut short by a kill
                continue
            if wanted is not None and p.stem not in wanted:
                continue
            try:
                out.append(json.loads(p.read_text()))
            except json.JSONDecodeError:
                continue
        return out


def execute(case, suite_name: str, workdir: str | None = None) -> dict:
    """Run one case; always return a record (status ok or failed).

    ``workdir``: where a long case keeps its checkpoint (the store's
    ``<suite>/.checkpoints``), so a killed run resumes from its own store and
    never from another's.
    """
    record = {**case_fields(case), "case_id": case_id(case), "suite": suite_name}
    t0 = time.perf_counter()
    old = os.environ.get("HARNESS_CHECKPOINT_DIR")
    if workdir is not None:
        os.environ["HARNESS_CHECKPOINT_DIR"] = str(workdir)
    try:
        record.update(case.run())
        record["status"] = "ok"
    except Exception as exc:  # a failing case is recorded; the sweep goes on
        record["status"] = "failed"
        record["error"] = f"{type(exc).__name__}: {exc}"
        record["traceback"] = traceback.format_exc(limit=8)[-4000:]
    finally:
        if workdir is not None:
            if old is None:
                os.environ.pop("HARNESS_CHECKPOINT_DIR", None)
            else:
                os.environ["HARNESS_CHECKPOINT_DIR"] = old
    record["wall_time_s"] = time.perf_counter() - t0
    record["provenance"] = provenance()
    return record


#: how often a pool worker checks that the runner that started it is alive (seconds)
PARENT_POLL_S = 2.0


def _exit_with_parent(parent: int) -> None:
    """Leave as soon as the runner is gone.  A killed ``harness run`` (SIGTERM or
    SIGKILL) cannot shut its pool down, and its workers went on computing cases whose
    results no one would write: on 2026-12-20 six such orphans of three killed runs
    shared the two cores with the resumed run for up to two hours.  Only the runner
    writes records, so nothing finished is lost; the case in flight resumes from its
    checkpoint."""
    while True:
        time.sleep(PARENT_POLL_S)
        if os.getppid() != parent:
            os._exit(1)


def _init_worker(threads: int, parent: int) -> None:
    import threading

    import numba

    numba.set_num_threads(max(1, threads))
    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True,
                     name="exit-with-parent").start()


class ExecutorError(RuntimeError):
    """The executor cannot start (bad Dask address, dask missing, no scheduler); one line."""


DASK_HINT = "dask is not installed: pip install -e '.[dask]'"
DASK_CONNECT_TIMEOUT = "10s"  # how long to try reaching a remote scheduler
_LOCAL = re.compile(r"^LOCAL(?::(\d+))?$", re.IGNORECASE)
_REMOTE = re.compile(r"^(?:[a-z][a-z0-9+.-]*://\S+|[^\s/:]+:\d+)$", re.IGNORECASE)


def parse_dask_address(address: str) -> tuple[str, int | str]:
    """``"LOCAL:N"`` -> ("local", N); ``"tcp://host:port"`` / ``"host:port"`` -> ("remote", address).

    ``"LOCAL"`` alone means one worker per core.  ExecutorError otherwise.
    """
    text = str(address).strip()
    m = _LOCAL.match(text)
    if m:
        n = int(m.group(1)) if m.group(1) else (os.cpu_count() or 1)
        if n < 1:
            raise ExecutorError(f"--dask = {address!r}: LOCAL:N needs N >= 1 workers")
        return "local", n
    if text.upper().startswith("LOCAL:"):
        raise ExecutorError(f"--dask = {address!r}: expected LOCAL:N with an integer N >= 1")
    if not _REMOTE.match(text):
        raise ExecutorError(f"--dask = {address!r}: expected LOCAL:N or a scheduler "
                            "address such as tcp://host:8786")
    return "remote", text


def _execute_on_worker(case, suite_name: str, threads: int | None, workdir=None) -> dict:
    """The Dask task: :func:`execute` with numba's thread count set in the task's thread.

    ``numba.set_num_threads`` is per thread, so it is set here, in the worker
    thread that runs the case.  The case and this function travel by reference
    (importable module names), so each worker process imports the harness
    once, loads the ``cache=True`` numba loops from the on-disk cache (or
    compiles them) on its first case, and reuses them for every later case.
    """
    if threads:
        import numba

        numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
    return execute(case, suite_name, workdir)


def _lost_record(case, suite_name: str, exc: BaseException) -> dict:
    """A failed record for a case whose task was lost (worker died, cancelled)."""
    return {**case_fields(case), "case_id": case_id(case), "suite": suite_name,
            "status": "failed", "error": f"{type(exc).__name__}: {exc}"[:2000],
            "wall_time_s": float("nan"), "provenance": provenance()}


def _dask_client(address: str):
    """(client, cluster or None) for ``address``; ExecutorError on any failure to start."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise ExecutorError(DASK_HINT) from None
    how, where = parse_dask_address(address)
    if how == "local":
        import logging
        import warnings

        # one case at a time per worker process; numba uses the cores it is given
        try:
            with warnings.catch_warnings():  # "port 8787 in use": another cluster's; harmless
                warnings.filterwarnings("ignore", message=r"Port \d+ is already in use")
                cluster = LocalCluster(n_workers=where, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=logging.ERROR)
        except Exception as exc:  # pragma: no cover - depends on the machine
            raise ExecutorError(f"--dask = {address!r}: cannot start a LocalCluster: "
                                f"{type(exc).__name__}: {exc}") from None
        return Client(cluster), cluster
    try:
        return Client(where, timeout=DASK_CONNECT_TIMEOUT), None
    except Exception as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ExecutorError(f"--dask = {address!r}: cannot connect to the scheduler: "
                            f"{msg}") from None


def _run_dask(todo, suite_name: str, address: str, done, workdir=None) -> None:
    from dask.distributed import as_completed as dask_as_completed

    how, where = parse_dask_address(address)
    # numba threads per case: the cores shared among the local workers; on a
    # remote cluster the workers' own setting (NUMBA_NUM_THREADS) is kept
    threads = max(1, (os.cpu_count() or 1) // where) if how == "local" else None
    client, cluster = _dask_client(address)
    futures = {}
    try:
        for case in todo:
            fut = client.submit(_execute_on_worker, case, suite_name, threads, workdir,
                                key=f"{suite_name}-{case_id(case)}", pure=False)
            futures[fut] = case
        for fut in dask_as_completed(list(futures)):
            try:
                record = fut.result()
            except Exception as exc:  # a lost worker, a cancelled task
                record = _lost_record(futures[fut], suite_name, exc)
            done(record)
    finally:
        try:
            client.cancel(list(futures))
        except Exception:  # pragma: no cover - best effort on shutdown
            pass
        client.close()
        if cluster is not None:
            cluster.close()


@dataclass
class RunSummary:
    total: int = 0
    skipped: int = 0
    ok: int = 0
    failed: list = field(default_factory=list)


def run_suite(suite, store: Store, *, jobs: int = 1, force: bool = False,
              progress: bool = True, dask: str | None = None) -> RunSummary:
    """Run every case of ``suite`` not yet finished in ``store``.

    ``jobs > 1``: a local process pool.  ``dask``: ``"LOCAL:N"`` (a
    ``distributed.LocalCluster`` of N single-threaded worker processes, numba
    given cpu_count // N threads each) or a scheduler address
    (``"tcp://host:8786"``); ``jobs`` is then ignored.  ExecutorError (one
    line) for a bad address, a scheduler that cannot be reached, or dask
    missing.
    """
    if dask is not None:
        parse_dask_address(dask)  # fail before anything runs
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise ExecutorError(DASK_HINT) from None
    summary = RunSummary(total=len(suite.cases))
    # long cases checkpoint here; --force starts them afresh
    workdir = str(store.checkpoint_dir(suite.name))
    if force:
        shutil.rmtree(workdir, ignore_errors=True)
    todo = []
    for case in suite.cases:
        if not force and store.is_done(suite.name, case_id(case), type(case)):
            summary.skipped += 1
        else:
            todo.append(case)
    bar = tqdm(total=len(todo), desc=suite.name, unit="case", disable=not progress,
               leave=False)

    def done(record):
        store.write(record)
        if record["status"] == "ok":
            summary.ok += 1
        else:
            summary.failed.append((record["case_id"], record["error"]))
        bar.update(1)

    try:
        if dask is not None:
            if todo:
                _run_dask(todo, suite.name, dask, done, workdir)
        elif jobs <= 1 or len(todo) <= 1:
            for case in todo:
                done(execute(case, suite.name, workdir))
        else:
            threads = max(1, (os.cpu_count() or 1) // jobs)
            # spawn, not fork: numba's OpenMP threads do not survive a fork
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx,
                                     initializer=_init_worker,
                                     initargs=(threads, os.getpid())) as pool:
                futures = [pool.submit(execute, c, suite.name, workdir) for c in todo]
                try:
                    for fut in as_completed(futures):
                        done(fut.result())
                except BaseException:
                    for f in futures:
                        f.cancel()
                    raise
    finally:
        bar.close()
    return summary


def suite_records(suite, store: Store) -> list[dict]:
    """The stored records of the suite's current cases (records of other ids, and
    records from before a scheme change of their kind, ignored).

    A case kind with a ``rescore(record)`` (the cavity) recomputes its
    comparisons with reference data here, so that every record read is
    compared with the same, current references, whatever was committed when
    the case ran."""
    return folder_records(suite.kind, store.records(suite.name, ids=suite.ids()))


def folder_records(kind: str, records: list[dict], rescore: bool = True) -> list[dict]:
    """Stored records of ``kind`` as :func:`suite_records` reads them: stale ones
    left out, id-neutral fields filled with their defaults, and (``rescore``) the
    kind's comparisons with reference data recomputed."""
    from .cases import KINDS

    cls = KINDS.get(kind)
    if cls is not None:
        records = [r for r in records if not stale_record(cls, r)]
        fill_id_neutral(cls, records)
    rescorer = getattr(cls, "rescore", None) if rescore else None
    if rescorer is None:
        return records
    return [rescorer(r) if r.get("status") == "ok" else r for r in records]


def suite_meta(suite) -> dict:
    return {"name": suite.name, "kind": suite.kind, "description": suite.description,
            "path": suite.path, "provenance": provenance()}
