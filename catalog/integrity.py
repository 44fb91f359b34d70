"""The workspace's integrity check (`Workspace.verify`): the catalogue's objects against the store's files."""

from __future__ import annotations

from dataclasses import dataclass, field

from catalog.database import Database
from catalog.object_store import content_sha256

# Every column that names an object (None fills the pairs).
_OBJECT_COLUMNS = (
    "SELECT object_sha256, mask_sha256 FROM images UNION ALL SELECT object_sha256, NULL FROM renders"
    " UNION ALL SELECT photo_sha256, relative_sha256 FROM comparisons"
    " UNION ALL SELECT false_colour_sha256, flip_sha256 FROM comparisons"
)


@dataclass
class VerifyReport:
    """What `Workspace.verify` found; `ok` when nothing is wrong."""

    objects_checked: int = 0
    missing: list[str] = field(default_factory=list)
    orphaned: list[str] = field(default_factory=list)
    corrupt: list[str] = field(default_factory=list)
    temporaries: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not (self.missing or self.orphaned or self.corrupt or self.temporaries)


def verify(database: Database, *, rehash: bool = False) -> VerifyReport:
    """Check that every catalogued object exists (and, with `rehash`, still hashes to its name), that no
    stored object is unreferenced, and that no temp file is left behind."""
    store = database.objects
    report = VerifyReport()
    referenced = {row[0] for row in database.execute("SELECT sha256 FROM objects")}
    used = {sha for row in database.execute(_OBJECT_COLUMNS) for sha in row if sha is not None}
    stored = store.all_ids()
    report.objects_checked = len(stored)
    report.missing = sorted(referenced - stored)
    report.orphaned = sorted((stored - referenced) | (referenced - used))
    report.temporaries = sorted(str(p) for p in store.tmp_dir.iterdir())
    if rehash:
        for sha256 in sorted(stored & referenced):
            try:
                ok = content_sha256(store.get(sha256)) == sha256
            except Exception:  # a truncated or unreadable file is exactly what this looks for
                ok = False
            if not ok:
                report.corrupt.append(sha256)
    return report
