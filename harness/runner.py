"""Runner and resumable Store.

The Store keeps one JSON record per finished case at
``<root>/<suite>/<case-id>.json``, written to a temporary file and renamed,
so a record is either complete or absent.  A run skips cases whose record
says ``status = "ok"`` (unless ``force``); failed cases are retried.  Cases
run serially or on a local process pool (``jobs > 1``); each record is
written the moment its case finishes, so a killed run loses only the cases
in flight.
"""
from __future__ import annotations

import json
import multiprocessing
import os
import tempfile
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from .cases import case_id
from .cases.base import case_fields
from .provenance import provenance


class Store:
    """Result records of suites under one root directory."""

    def __init__(self, root):
        self.root = Path(root)

    def suite_dir(self, suite: str) -> Path:
        return self.root / suite

    def path(self, suite: str, cid: str) -> Path:
        return self.suite_dir(suite) / f"{cid}.json"

    def read(self, suite: str, cid: str) -> dict | None:
        p = self.path(suite, cid)
        try:
            return json.loads(p.read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return None

    def is_done(self, suite: str, cid: str) -> bool:
        rec = self.read(suite, cid)
        return rec is not None and rec.get("status") == "ok"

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
            if wanted is not None and p.stem not in wanted:
                continue
            try:
                out.append(json.loads(p.read_text()))
            except json.JSONDecodeError:
                continue
        return out


def execute(case, suite_name: str) -> dict:
    """Run one case; always return a record (status ok or failed)."""
    record = {**case_fields(case), "case_id": case_id(case), "suite": suite_name}
    t0 = time.perf_counter()
    try:
        record.update(case.run())
        record["status"] = "ok"
    except Exception as exc:  # a failing case is recorded; the sweep goes on
        record["status"] = "failed"
        record["error"] = f"{type(exc).__name__}: {exc}"
        record["traceback"] = traceback.format_exc(limit=8)[-4000:]
    record["wall_time_s"] = time.perf_counter() - t0
    record["provenance"] = provenance()
    return record


def _init_worker(threads: int) -> None:
    import numba

    numba.set_num_threads(max(1, threads))


@dataclass
class RunSummary:
    total: int = 0
    skipped: int = 0
    ok: int = 0
    failed: list = field(default_factory=list)


def run_suite(suite, store: Store, *, jobs: int = 1, force: bool = False,
              progress: bool = True) -> RunSummary:
    """Run every case of ``suite`` not yet finished in ``store``."""
    summary = RunSummary(total=len(suite.cases))
    todo = []
    for case in suite.cases:
        if not force and store.is_done(suite.name, case_id(case)):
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
        if jobs <= 1 or len(todo) <= 1:
            for case in todo:
                done(execute(case, suite.name))
        else:
            threads = max(1, (os.cpu_count() or 1) // jobs)
            # spawn, not fork: numba's OpenMP threads do not survive a fork
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx,
                                     initializer=_init_worker, initargs=(threads,)) as pool:
                futures = [pool.submit(execute, c, suite.name) for c in todo]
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
    """The stored records of the suite's current cases (stale ones ignored)."""
    return store.records(suite.name, ids=suite.ids())


def suite_meta(suite) -> dict:
    return {"name": suite.name, "kind": suite.kind, "description": suite.description,
            "path": suite.path, "provenance": provenance()}
