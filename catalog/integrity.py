"""The workspace's integrity check (`Workspace.verify`): SQLite's own checks of the catalogue, then the
catalogue's objects against the store's files, and the store's temp files."""

from __future__ import annotations

import sqlite3
from dataclasses import dataclass, field

from catalog.database import Database
from catalog.object_store import content_sha256

# Every column that names an object (None fills the pairs).
_OBJECT_COLUMNS = (
    "SELECT object_sha256, mask_sha256 FROM images UNION ALL SELECT object_sha256, NULL FROM renders"
    " UNION ALL SELECT photo_sha256, relative_sha256 FROM comparisons"
    " UNION ALL SELECT false_colour_sha256, flip_sha256 FROM comparisons"
)
_INTEGRITY_LINES = 100  # what PRAGMA integrity_check may report at most


@dataclass
class VerifyReport:
    """What `Workspace.verify` found; `ok` when nothing is wrong. `integrity`: what SQLite's integrity check
    says is damaged in the catalogue file; `foreign_keys`: rows that name a row that is not there;
    `temporaries`: stale temp files (their writer died; the next writing command sweeps them);
    `in_flight`: temp files a live writer holds (no fault)."""

    objects_checked: int = 0
    missing: list[str] = field(default_factory=list)
    orphaned: list[str] = field(default_factory=list)
    corrupt: list[str] = field(default_factory=list)
    temporaries: list[str] = field(default_factory=list)
    integrity: list[str] = field(default_factory=list)
    foreign_keys: list[str] = field(default_factory=list)
    in_flight: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not (self.missing or self.orphaned or self.corrupt or self.temporaries or self.integrity
                    or self.foreign_keys)  # fmt: skip


def sqlite_checks(database: Database) -> tuple[list[str], list[str]]:
    """(integrity problems, dangling foreign keys): `PRAGMA integrity_check` (its lines, or the error that
    stopped it) and `PRAGMA foreign_key_check`, as "table row N: column -> parent (missing)"."""
    try:
        lines = [row[0] for row in database.execute(f"PRAGMA integrity_check({_INTEGRITY_LINES})")]
    except sqlite3.DatabaseError as error:
        return [f"{error}"], []
    integrity = [] if lines == ["ok"] else lines
    dangling = []
    try:
        for table, rowid, parent, key in database.execute("PRAGMA foreign_key_check"):
            columns = {row[0]: row[3] for row in database.execute(f"PRAGMA foreign_key_list({table})")}
            dangling.append(f"{table} row {rowid}: {columns.get(key, '?')} -> {parent} (missing)")
    except sqlite3.DatabaseError as error:
        integrity.append(f"foreign key check: {error}")
    return integrity, dangling


def verify(database: Database, *, rehash: bool = False) -> VerifyReport:
    """Check the catalogue file itself (SQLite's integrity and foreign key checks), that every catalogued
    object exists (and, with `rehash`, still hashes to its name), that no stored object is unreferenced, and
    that no temp file of a dead writer is left behind. A catalogue too damaged to list its objects is
    reported so, not raised."""
    store = database.objects
    report = VerifyReport()
    report.integrity, report.foreign_keys = sqlite_checks(database)
    stale, in_flight = store.temporaries()
    report.temporaries, report.in_flight = [str(p) for p in stale], [str(p) for p in in_flight]
    stored = store.all_ids()
    report.objects_checked = len(stored)
    try:
        referenced = {row[0] for row in database.execute("SELECT sha256 FROM objects")}
        used = {sha for row in database.execute(_OBJECT_COLUMNS) for sha in row if sha is not None}
    except sqlite3.DatabaseError as error:
        report.integrity.append(f"cannot list the catalogued objects: {error}")
        return report
    report.missing = sorted(referenced - stored)
    report.orphaned = sorted((stored - referenced) | (referenced - used))
    if rehash:
        for sha256 in sorted(stored & referenced):
            try:
                ok = content_sha256(store.get(sha256)) == sha256
            except Exception:  # a truncated or unreadable file is exactly what this looks for
                ok = False
            if not ok:
                report.corrupt.append(sha256)
    return report
