"""A workspace folder: catalog.sqlite (WAL, foreign keys, migrations) beside the object store, as one `Workspace`
that composes the catalogue's table groups over one `Database`."""

from __future__ import annotations

import os
from pathlib import Path

from catalog.calibrations import Calibrations
from catalog.comparisons import Comparisons
from catalog.database import Database
from catalog.fits import Fits
from catalog.images import Images
from catalog.integrity import VerifyReport, verify
from catalog.object_store import ObjectStore
from catalog.renders import Renders
from catalog.stage_locks import announce_wait, stage_lock

WORKSPACE_ENV = "SWATCHLAB_WORKSPACE"
DEFAULT_WORKSPACE = "swatchlab-workspace"


def default_workspace_path() -> Path:
    """$SWATCHLAB_WORKSPACE, else ./swatchlab-workspace."""
    return Path(os.environ.get(WORKSPACE_ENV) or DEFAULT_WORKSPACE)


class Workspace:
    """The catalogue and object store under `root`, created on first use.

    Only the coordinating process writes the catalogue (workers read the store and return results to it). A
    row that names an object is committed only once that object is on disk (`Database.register_objects`
    refuses one that is not), so a crash at any moment leaves either nothing or a whole, consistent record.

    The tables, by group, each over the one `database`: `images` (sessions, manifests, shots, images),
    `renders`, `calibrations`, `fits` (with their evaluations) and `comparisons`; reads return frozen records
    with their JSON decoded (`catalog.records`). `objects` is the image store.

    `read_only=True` (the gallery) opens an existing workspace without the right to write: no folder is
    created, no migration runs, and a catalogue of another schema version is refused with what to do."""

    def __init__(self, root: str | os.PathLike, *, read_only: bool = False) -> None:
        self.root = Path(root)
        self.read_only = read_only
        if not read_only:
            self.root.mkdir(parents=True, exist_ok=True)
        self.objects = ObjectStore(self.root / "objects", create=not read_only)
        self.database = Database(self.root, self.objects, read_only=read_only)
        self.images = Images(self.database)
        self.renders = Renders(self.database)
        self.calibrations = Calibrations(self.database)
        self.fits = Fits(self.database, self.renders)
        self.comparisons = Comparisons(self.database)

    def close(self) -> None:
        self.database.close()

    def __enter__(self) -> Workspace:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def schema_version(self) -> int:
        return self.database.schema_version

    def stage_lock(self, session: str, stage: str, *, on_wait=announce_wait):
        """A context manager that holds the workspace's lock of (`session`, `stage`) (`catalog.stage_locks`):
        a writing stage's entry takes it for its planning and writing, so a second command of that stage and
        session waits (`on_wait(session, stage, holder pid)` says so; one line on stderr by default) and then
        finds the first one's work done."""
        if self.read_only:
            raise RuntimeError(f"workspace {self.root} is open read-only: it takes no stage lock")
        return stage_lock(self.root, session, stage, on_wait=on_wait)

    def verify(self, *, rehash: bool = False) -> VerifyReport:
        """Check that every catalogued object exists (and, with `rehash`, still hashes to its name), that no
        stored object is unreferenced, and that no temp file is left behind."""
        return verify(self.database, rehash=rehash)
