"""Worker processes that die with the process that started them, however it dies (SIGKILL included).

A pool worker outliving its command would go on writing objects into the store, rendering, and holding the
caller's stdout and stderr open forever. Every pool that `swatchlab` starts (ingest's decoders, the render and
compare pool of `--jobs N`) calls `die_with_parent` first thing in each worker, with the pid it expects as its
parent:

- on Linux, the kernel's parent-death signal (`prctl(PR_SET_PDEATHSIG, SIGKILL)`): the worker is killed the
  moment its parent is. The kernel sends it when the *thread* that forked the worker ends, not the process,
  so pools must be started from a thread that lives as long as they do (the main thread, as ours are);
- elsewhere (no prctl), a watchdog thread that polls the parent's pid and ends the worker when it changes.

Either way the worker then checks `os.getppid()` against the expected parent: a parent that died before the
signal was armed would otherwise never send it. It lives here, below ingest and the executors, because both
start pools and only `catalog` and `configuration` sit below both.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
WATCHDOG_INTERVAL_S = 0.5


def die_with_parent(parent_pid: int) -> None:
    """End this process when `parent_pid`, its parent, dies: at once if it is already gone. Call it first
    thing in a worker (a pool's initializer), with the parent's `os.getpid()` taken when the pool started."""
    if not isinstance(parent_pid, int) or parent_pid < 1:  # 1: a command that is a container's init
        raise ValueError(f"parent_pid {parent_pid!r}: expected the pid of the process that started this worker")
    if not _arm_parent_death_signal():
        watch_parent(parent_pid)
    if os.getppid() != parent_pid:  # it died (and we were re-parented) before the signal was armed
        os._exit(1)


def _arm_parent_death_signal() -> bool:
    """Ask the kernel to SIGKILL this process when its parent's forking thread ends; False where it cannot."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def watch_parent(parent_pid: int, *, interval_s: float = WATCHDOG_INTERVAL_S) -> None:
    """A daemon thread that ends this process (exit status 1, nothing flushed) once its parent is no longer
    `parent_pid`: the fallback where the kernel has no parent-death signal."""

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(interval_s)
        os._exit(1)

    threading.Thread(target=watch, name=f"watch-parent-{parent_pid}", daemon=True).start()
