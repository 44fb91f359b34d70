"""Content-addressed store of images: objects/ab/cdef....exr, written to a temp name, fsynced, renamed.

The address is the sha256 of the image *content* (channel names, dtypes,
shapes and pixel bytes), not of the EXR file's bytes: hashing the array in
memory costs one pass instead of a second read of the file, and the same image
keeps its address whatever EXR compression stored it.
"""

from __future__ import annotations

import hashlib
import json
import os
import uuid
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


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class ObjectStore:
    """Images by content hash under `root`; nothing is ever overwritten."""

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)
        self.tmp_dir = self.root / "tmp"
        self.tmp_dir.mkdir(parents=True, exist_ok=True)

    def path(self, sha256: str) -> Path:
        """Where the object `sha256` lives (whether or not it exists)."""
        if len(sha256) != 64 or any(c not in "0123456789abcdef" for c in sha256):
            raise ValueError(f"object id {sha256!r}: expected 64 lowercase hex digits")
        return self.root / sha256[:2] / f"{sha256[2:]}.exr"

    def exists(self, sha256: str) -> bool:
        return self.path(sha256).is_file()

    def put(self, channels: dict[str, np.ndarray], *, compression: str = "none") -> tuple[str, int]:
        """Store an image; returns (sha256, bytes on disk). A no-op when the content is already there."""
        sha256 = content_sha256(channels)
        final = self.path(sha256)
        if final.is_file():
            return sha256, final.stat().st_size
        tmp = self.tmp_dir / f"{os.getpid()}-{uuid.uuid4().hex}.exr"
        try:
            write_exr(tmp, channels, compression=compression)
            with open(tmp, "rb+") as handle:
                os.fsync(handle.fileno())
            final.parent.mkdir(exist_ok=True)
            os.replace(tmp, final)
        finally:
            tmp.unlink(missing_ok=True)
        _fsync_dir(final.parent)
        return sha256, final.stat().st_size

    def get(self, sha256: str) -> dict[str, np.ndarray]:
        """The channels of object `sha256`."""
        path = self.path(sha256)
        if not path.is_file():
            raise FileNotFoundError(f"object {sha256} is missing from {self.root}")
        return read_exr(path)

    def all_ids(self) -> set[str]:
        """Every object id present in the store."""
        return {p.parent.name + p.stem for p in self.root.glob("??/*.exr")}

    def sweep_temporaries(self) -> list[Path]:
        """Remove temp files left by writers that died (their pid is gone); returns what was removed."""
        removed = []
        for tmp in self.tmp_dir.glob("*.exr"):
            pid_text = tmp.name.split("-", 1)[0]
            if pid_text.isdigit() and _pid_alive(int(pid_text)) and int(pid_text) != os.getpid():
                continue
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
        return removed


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
