"""One command at a time per (session, stage): an advisory file lock in the workspace's `locks/` folder.

Two `ingest`s (or `render`s, `compare`s) of one session started together would plan the same work from the
same catalogue and both do it: the second ingest's image insert then hit the images table's UNIQUE key, and
two renders stored every render twice. The writing stage's entry holds its session's lock while it plans
and writes, so a second command of that stage waits (saying so on stderr, with the holder's pid), then plans
from a catalogue that has the first one's results and finds its work done (`unchanged`).

`fcntl.flock` locks belong to the open file, so the kernel drops one the moment its holder dies, even by
SIGKILL: a lock is never stale and no one has to clean up after a crash. Lock files are never removed
(removing one while another process waits on it would let a third take a fresh file and run beside the
waiter); they are empty but for the holder's pid.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import re
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

LOCKS_FOLDER = "locks"
_PLAIN_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]{0,99}")
_STAGE_NAME = re.compile(r"[a-z]+")


def lock_path(root: Path, session: str, stage: str) -> Path:
    """The lock file of (`session`, `stage`) in the workspace at `root`: the session's name when plain
    (letters, digits, `. _ -`), else `~` and the SHA-256 of its UTF-8, so no name leaves `locks/`."""
    if not _STAGE_NAME.fullmatch(stage):
        raise ValueError(f"stage {stage!r}: expected a lowercase word such as 'ingest' or 'render'")
    name = session if _PLAIN_NAME.fullmatch(session) else "~" + hashlib.sha256(session.encode()).hexdigest()
    return Path(root) / LOCKS_FOLDER / f"{name}.{stage}.lock"


def announce_wait(session: str, stage: str, holder_pid: int | None) -> None:
    """The default `on_wait`: one line on stderr."""
    holder = f" (pid {holder_pid})" if holder_pid else ""
    print(f"waiting for another `{stage}` of session {session}{holder} ...", file=sys.stderr, flush=True)


@contextlib.contextmanager
def stage_lock(root: Path, session: str, stage: str, *,
               on_wait: Callable[[str, str, int | None], None] | None = announce_wait) -> Iterator[None]:  # fmt: skip
    """Hold the lock of (`session`, `stage`) in the workspace at `root` for the block. When another process
    holds it, `on_wait(session, stage, holder pid or None)` is called once, then this waits for it. Not
    re-entrant: a process that takes a lock it already holds waits for itself."""
    path = lock_path(root, session, stage)
    path.parent.mkdir(exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if on_wait is not None:
                on_wait(session, stage, _holder_pid(fd))
            fcntl.flock(fd, fcntl.LOCK_EX)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock


def _holder_pid(fd: int) -> int | None:
    """The pid the holder wrote, or None (it has not written it yet, or the file says something else)."""
    text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    return int(text) if text.isdigit() else None
