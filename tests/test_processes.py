"""Worker processes die with their parent: SIGKILL a real `swatchlab ingest --jobs 2` or `render --jobs 2`
(only the parent, as an out-of-memory killer or a user's `kill -9 PID` would) and within seconds no process
of its group is left and nothing holds its pipes open."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import (
    SessionFolder,
    base_manifest,
    capture,
    gradient_scene,
    ingested_cotton_session,
)

from catalog.worker_lifetime import die_with_parent

GONE_WITHIN_S = 5.0


def _stat(pid: int) -> tuple[str, int, int] | None:
    """(state, parent pid, process group) of a live process from /proc, or None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = text[text.rindex(")") + 2 :].split()
    return fields[0], int(fields[1]), int(fields[2])


def living_in_group(group: int) -> list[int]:
    """The processes of process group `group` that still run (zombies are dead: they only wait to be reaped)."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit() and (stat := _stat(int(entry))) is not None and stat[2] == group and stat[0] != "Z":
            found.append(int(entry))
    return found


def children_of(pid: int) -> list[int]:
    return [int(e) for e in os.listdir("/proc") if e.isdigit() and (s := _stat(int(e))) is not None and s[1] == pid]


def _start(*args: str) -> subprocess.Popen:
    """`python -m swatchlab ARGS`, in a process group of its own (so the test can find all it started)."""
    return subprocess.Popen([sys.executable, "-m", "swatchlab", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True)  # fmt: skip


def _wait_for_workers(process: subprocess.Popen, count: int, timeout_s: float) -> list[int]:
    """The pool workers (`multiprocessing.spawn` children) of `process`, once `count` of them run."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise AssertionError(f"the command ended before its workers started: {process.communicate()[1].decode()}")
        workers = []
        for child in children_of(process.pid):
            try:
                if b"multiprocessing.spawn" in Path(f"/proc/{child}/cmdline").read_bytes():
                    workers.append(child)
            except FileNotFoundError:
                pass
        if len(workers) >= count:
            return workers
        time.sleep(0.05)
    raise AssertionError(f"fewer than {count} workers after {timeout_s} s")


def kill_parent_and_watch(process: subprocess.Popen, workers: list[int]) -> tuple[list[int], float]:
    """SIGKILL the parent alone; (what of its group still runs after GONE_WITHIN_S, the seconds until its
    pipes closed). Whatever is left is killed afterwards, so a failing test leaves no orphan behind."""
    assert all(_stat(pid) is not None for pid in workers)
    killed_at = time.monotonic()
    os.kill(process.pid, signal.SIGKILL)
    try:
        process.communicate(timeout=GONE_WITHIN_S)  # returns once every holder of the pipes closed them
        pipes_closed_s = time.monotonic() - killed_at
    except subprocess.TimeoutExpired:
        pipes_closed_s = float("inf")
    while living_in_group(process.pid) and time.monotonic() - killed_at < GONE_WITHIN_S:
        time.sleep(0.05)
    left = living_in_group(process.pid)
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    if pipes_closed_s == float("inf"):
        process.communicate(timeout=30)
    return left, pipes_closed_s


@pytest.fixture(scope="module")
def big_session(tmp_path_factory) -> Path:
    """Eight 1500 x 1000 shots: a few seconds of decoding on two workers, time to kill the parent mid-work."""
    root = tmp_path_factory.mktemp("processes") / "session"
    root.mkdir()
    folder = SessionFolder(root=root, manifest=base_manifest())
    for i in range(8):
        scene = gradient_scene(1000, 1500, peak=0.2 + 0.05 * i)
        folder.add_dng(f"shot{i}.dng", mosaic=capture(scene, read_noise_dn=3.0, rng=np.random.default_rng(i)))
    return folder.write()


@pytest.mark.slow
def test_ingest_workers_die_with_a_sigkilled_parent(big_session, tmp_path):
    process = _start("ingest", str(big_session), "--workspace", str(tmp_path / "ws"), "--jobs", "2")
    workers = _wait_for_workers(process, 2, timeout_s=60)
    time.sleep(0.3)  # into the decoding
    left, pipes_closed_s = kill_parent_and_watch(process, workers)
    assert left == [], f"processes of the killed ingest still running: {left}"
    assert pipes_closed_s < GONE_WITHIN_S


@pytest.fixture(scope="module")
def small_ingested(tmp_path_factory) -> Path:
    """Four tiny cotton shots (48 x 32 after --demosaic half), ingested, not rendered."""
    return ingested_cotton_session(tmp_path_factory.mktemp("processes-render"), [[0.2, 0.0, 0.4], [0.0, 0.25, 0.3], [-0.2, 0.1, 0.35], [0.1, -0.2, 0.45]])


@pytest.mark.slow
def test_render_workers_die_with_a_sigkilled_parent(small_ingested):
    process = _start("render", "test-session", "--quality", "preview", "--spp", "8", "--jobs", "2",
                     "--workspace", str(small_ingested))  # fmt: skip
    workers = _wait_for_workers(process, 2, timeout_s=120)
    time.sleep(1.0)  # loading Mitsuba, or rendering
    left, pipes_closed_s = kill_parent_and_watch(process, workers)
    assert left == [], f"processes of the killed render still running: {left}"
    assert pipes_closed_s < GONE_WITHIN_S


_GRANDCHILD = """
import os, sys, time
from catalog.worker_lifetime import {function}
{function}({parent})
print("armed", flush=True)
time.sleep(60)
"""

_CHILD = """
import subprocess, sys, time
grandchild = subprocess.Popen([sys.executable, "-c", sys.argv[1].replace("PARENT", str(__import__("os").getpid()))])
print(grandchild.pid, flush=True)
time.sleep(60)
"""


@pytest.mark.parametrize("function", ["die_with_parent", "watch_parent"])
def test_a_worker_dies_with_its_parent_by_signal_or_by_watchdog(function):
    """`die_with_parent` (the parent-death signal on Linux) and `watch_parent` (the watchdog used where there
    is no prctl): a grandchild armed against its parent is gone within seconds of the parent's SIGKILL."""
    code = _GRANDCHILD.format(function=function, parent="PARENT")
    child = subprocess.Popen([sys.executable, "-c", _CHILD, code], stdout=subprocess.PIPE, start_new_session=True,
                             cwd=Path(__file__).resolve().parent.parent)  # fmt: skip
    grandchild = int(child.stdout.readline())
    assert child.stdout.readline() == b"armed\n"
    left, pipes_closed_s = kill_parent_and_watch(child, [grandchild])
    assert left == []
    assert pipes_closed_s < GONE_WITHIN_S


def test_a_worker_whose_parent_died_before_it_was_armed_exits_at_once():
    """The parent may die between the fork and the prctl: the signal would then never come, so the worker
    compares its parent with the one it expected and leaves."""
    code = (
        f"from catalog.worker_lifetime import die_with_parent\ndie_with_parent({os.getpid() + 10**6})\nprint('alive')"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                            cwd=Path(__file__).resolve().parent.parent)  # fmt: skip
    assert result.returncode != 0 and "alive" not in result.stdout


def test_die_with_parent_refuses_a_pid_that_is_no_pid():
    with pytest.raises(ValueError, match="parent_pid"):
        die_with_parent(0)
