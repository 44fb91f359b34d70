"""Content-addressed store of images: objects/ab/cdef....exr, written to a temp name, fsynced, renamed.

The address is the sha256 of the image *content* (channel names, dtypes,
shapes and pixel bytes), not of the EXR file's bytes: hashing the array in
memory costs one pass instead of a second read of the file, and the same image
keeps its address whatever EXR compression stored it.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from catalog.exr_io import read_exr, write_exr

_HASH_PREFIX = b"swatchlab-image-v1\n"


def content_sha256(channels: dict[str, np.ndarray]) -> str:
    """sha256 of an image's content: a canonical description, then each channel's bytes."""
    description = [[name, channels[name].dtype.str, list(channels[name].shape)] for name in sorted(channels)]
    digest = hashlib.sha256(_HASH_PREFIX + json.dumps(description).encode() + b"\n")
    for name in sorted(channels):
        array = channels[name]
        if not array.flags.c_contiguous:
            array = np.ascontiguousarray(array)
        digest.update(memoryview(array).cast("B"))
    return digest.hexdigest()


class ObjectStore:
    """Images by content hash under `root`; nothing is ever overwritten."""

    def __init__(self, root: str | os.PathLike, *, create: bool = True) -> None:
        self.root = Path(root)
        self.tmp_dir = self.root / "tmp"
        if create:
            self.tmp_dir.mkdir(parents=True, exist_ok=True)

    def path(self, sha256: str) -> Path:
        """Where the object `sha256` lives (whether or not it exists)."""
        if len(sha256) != 64 or any(c not in "0123456789abcdef" for c in sha256):
            raise ValueError(f"object id {sha256!r}: expected 64 lowercase hex digits")
        return self.root / sha256[:2] / f"{sha256[2:]}.exr"

    def exists(self, sha256: str) -> bool:
        return self.path(sha256).is_file()

    def put(self, channels: dict[str, np.ndarray], *, compression: str = "none") -> tuple[str, int]:
        """Store an image; returns (sha256, bytes on disk). Nothing is rewritten when the content is there.

        The content hash runs in a thread beside the EXR write and fsync (both
        release the GIL), so storing costs about one pass over the data, not two.
        """
        tmp, lock = self._locked_temporary()
        try:
            with ThreadPoolExecutor(max_workers=1) as hasher:
                digest = hasher.submit(content_sha256, channels)
                write_exr(tmp, channels, compression=compression)
                os.fsync(lock)
                sha256 = digest.result()
            final = self.path(sha256)
            if not final.is_file():
                final.parent.mkdir(exist_ok=True)
                os.replace(tmp, final)
                _fsync_dir(final.parent)
        finally:
            tmp.unlink(missing_ok=True)
            os.close(lock)
        return sha256, final.stat().st_size

    def _locked_temporary(self) -> tuple[Path, int]:
        """A new temp file and its descriptor, holding its lock. The lock marks it as in flight (the kernel
        drops it when the writer dies). A sweeper may take the lock in the instant between the file's
        creation and its writer's lock, and remove it: the writer then finds its name gone, or naming
        another file, and makes another."""
        while True:
            tmp = self.tmp_dir / f"{os.getpid()}-{uuid.uuid4().hex}.exr"
            lock = os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                mine = os.stat(tmp).st_ino == os.fstat(lock).st_ino
            except FileNotFoundError:
                mine = False
            if mine:
                return tmp, lock
            os.close(lock)

    def get(self, sha256: str) -> dict[str, np.ndarray]:
        """The channels of object `sha256`."""
        path = self.path(sha256)
        if not path.is_file():
            raise FileNotFoundError(f"object {sha256} is missing from {self.root}")
        return read_exr(path)

    def all_ids(self) -> set[str]:
        """Every object id present in the store."""
        return {p.parent.name + p.stem for p in self.root.glob("??/*.exr")}

    def temporaries(self) -> tuple[list[Path], list[Path]]:
        """(stale, in flight): the temp files whose writer died (no one holds their lock), and those a live
        writer is writing. A lock, not a pid check: a killed writer can linger as a zombie whose pid still
        answers, but its locks are gone the moment it dies."""
        stale, in_flight = [], []
        for tmp in sorted(self.tmp_dir.iterdir()):
            with _lock_if_free(tmp) as free:
                if free is not None:
                    (stale if free else in_flight).append(tmp)
        return stale, in_flight

    def sweep_temporaries(self) -> list[Path]:
        """Remove temp files whose writer died (no one holds their lock); returns what was removed. Every
        command that writes the workspace sweeps when it opens it (`swatchlab check` only names them)."""
        removed = []
        for tmp in sorted(self.tmp_dir.iterdir()):
            with _lock_if_free(tmp) as free:
                if free:  # removed while its lock is held, so that a writer that locks it next sees it gone
                    tmp.unlink(missing_ok=True)
                    removed.append(tmp)
        return removed


@contextlib.contextmanager
def _lock_if_free(tmp: Path):
    """True while this process holds the lock of temp file `tmp` (no writer holds it), False when a live
    writer does, None when the file went meanwhile (renamed into place)."""
    try:
        fd = os.open(tmp, os.O_RDONLY)
    except FileNotFoundError:
        yield None
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            yield False
        else:
            yield True
    finally:
        os.close(fd)


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
