"""A killed ``harness run -j 2`` takes its pool workers with it.

Before 2026-12-20 the workers of a killed runner went on computing their cases, whose
records no one would write (only the runner writes them): six such orphans of three
killed runs shared the two cores with a resumed run for up to two hours.  Now each
worker leaves within ``PARENT_POLL_S`` (2 s) of the runner's death.
"""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from harness.runner import PARENT_POLL_S

# two Taylor-Green cases of several minutes each: both workers are busy in a case
SUITE = """
name = "kill_test"
kind = "taylor_green"
[defaults]
n = 40
t_end = 50.0
[[cases]]
model = ["VISC-01", "VISC-03"]
"""


def _stat(pid):
    """The fields of /proc/<pid>/stat after the command name (state, ppid, ...)."""
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()


def _children(pid):
    """(pid, cmdline) of the processes whose parent is ``pid``."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            ppid = int(_stat(d.name)[1])
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if ppid == pid:
            out.append((int(d.name), cmd))
    return out


def _cpu_seconds(pid):
    fields = _stat(pid)
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _alive(pid):
    try:
        state = _stat(pid)[0]
    except OSError:
        return False
    return state != "Z"


def test_workers_of_a_killed_runner_exit(tmp_path):
    suite = tmp_path / "kill_test.toml"
    suite.write_text(SUITE)
    runner = subprocess.Popen(
        [sys.executable, "-m", "harness", "run", str(suite), "--store", str(tmp_path / "s"),
         "--reports", str(tmp_path / "r"), "-j", "2", "--no-progress"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers = []
    try:
        # wait until both workers have started computing (2 s of CPU each)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            workers = [p for p, cmd in _children(runner.pid) if "multiprocessing-fork" in cmd]
            if len(workers) == 2 and all(_cpu_seconds(p) > 2.0 for p in workers
                                         if _alive(p)):
                break
            time.sleep(0.5)
        assert len(workers) == 2, _children(runner.pid)
        assert runner.poll() is None             # the runner is still at work
        os.kill(runner.pid, signal.SIGKILL)
        runner.wait()
        deadline = time.monotonic() + 5 * PARENT_POLL_S + 5
        while time.monotonic() < deadline and any(map(_alive, workers)):
            time.sleep(0.25)
        assert not any(map(_alive, workers)), [p for p in workers if _alive(p)]
        assert not list((tmp_path / "s").rglob("*.json"))   # nothing finished, nothing written
    finally:
        if runner.poll() is None:
            runner.kill()
        for p in workers:                        # leave no orphan behind, pass or fail
            if _alive(p):
                os.kill(p, signal.SIGKILL)
