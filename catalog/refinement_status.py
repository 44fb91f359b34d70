"""The state of a session's background refinement (`swatchlab.refinement`: the demo's renders rendered again, quieter,
while the gallery is served), as one small JSON file in the workspace that the refinement writes and the gallery
reads: which models are done, which one is rendering, to what noise, and whether it finished or stopped.

Written whole or not at all (a temporary file renamed over the old one), so a reader never sees half of it.
"""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path

STATUS_FOLDER = "refinement"


def status_path(root: Path, session: str) -> Path:
    return Path(root) / STATUS_FOLDER / f"{session}.json"


def write_status(root: Path, session: str, status: dict) -> None:
    """Replace the session's refinement status with `status` (JSON-ready)."""
    path = status_path(root, session)
    path.parent.mkdir(exist_ok=True)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    temporary.write_text(json.dumps(status, indent=1))
    os.replace(temporary, path)


def read_status(root: Path, session: str) -> dict | None:
    """The session's refinement status, or None when none was written (or it cannot be read: the gallery then
    shows none rather than failing). One that says it is at work but whose process (`pid`) is gone (killed
    before it could say otherwise) reads as stopped."""
    try:
        status = json.loads(status_path(root, session).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(status, dict):
        return None
    pid = status.get("pid")
    if status.get("state") == "running" and isinstance(pid, int) and not _alive(pid):
        status = {**status, "state": "stopped", "current": None}
    return status


def _alive(pid: int) -> bool:
    """Whether a process `pid` runs on this machine (signal 0 checks without sending one)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's: it exists
        return True
    return True
