"""The catalogue's one SQLite connection: pragmas, forward migrations, the read-only open, transactions, and the
one place that registers a stored object (refusing one that is not on disk).

The table modules (`images`, `renders`, `calibrations`, `fits`, `comparisons`, `integrity`) all work through
one `Database`, so every write shares its transactions and its crash-safety rule.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

from catalog.object_store import ObjectStore
from catalog.schema import MIGRATIONS, SCHEMA_VERSION

DATABASE_NAME = "catalog.sqlite"

# The id of a session's newest manifest (one parameter: the session's name).
NEWEST_MANIFEST = (
    "(SELECT MAX(manifests.id) FROM manifests JOIN sessions ON manifests.session_id = sessions.id"
    " WHERE sessions.name = ?)"
)


def utc_now() -> str:
    return datetime.now(UTC).isoformat(timespec="microseconds")


class Database:
    """The SQLite catalogue of the workspace at `root` (WAL, foreign keys on, full sync), migrated forward on
    open; or, with `read_only`, an existing one opened `mode=ro`, refused unless it is of this schema version.
    `objects` is the store whose files the catalogue's object rows name."""

    def __init__(self, root: Path, objects: ObjectStore, *, read_only: bool = False) -> None:
        self.root = root
        self.objects = objects
        path = root / DATABASE_NAME
        if read_only:
            if not path.is_file():
                raise FileNotFoundError(f"workspace {root}: no {DATABASE_NAME} (run swatchlab ingest first)")
            self.connection = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True, timeout=30.0,
                                              isolation_level=None, check_same_thread=False)  # fmt: skip
            self.connection.row_factory = sqlite3.Row
            self.connection.execute("PRAGMA busy_timeout=30000")
            if self.schema_version != SCHEMA_VERSION:
                version = self.schema_version
                self.connection.close()
                raise RuntimeError(
                    f"workspace {root}: catalogue schema version {version}, this swatchlab reads "
                    f"{SCHEMA_VERSION}; run any swatchlab command on it once (or upgrade swatchlab)"
                )
            return
        self.connection = sqlite3.connect(path, timeout=30.0, isolation_level=None)
        self.connection.row_factory = sqlite3.Row
        for pragma in ("journal_mode=WAL", "foreign_keys=ON", "busy_timeout=30000", "synchronous=FULL"):
            self.connection.execute(f"PRAGMA {pragma}")
        self._migrate()

    def close(self) -> None:
        self.connection.close()

    @property
    def schema_version(self) -> int:
        return self.connection.execute("PRAGMA user_version").fetchone()[0]

    def _migrate(self) -> None:
        with self.transaction():
            version = self.schema_version
            if version > SCHEMA_VERSION:
                raise RuntimeError(
                    f"workspace {self.root}: catalogue schema version {version} is newer than this "
                    f"swatchlab understands ({SCHEMA_VERSION}); upgrade swatchlab"
                )
            for step in range(version, SCHEMA_VERSION):
                for statement in MIGRATIONS[step].split(";"):
                    if statement.strip():
                        self.connection.execute(statement)
                self.connection.execute(f"PRAGMA user_version = {step + 1}")

    # -- statements ----------------------------------------------------------------------------------------------

    def execute(self, sql: str, parameters: Iterable = ()) -> sqlite3.Cursor:
        """Run one statement (rows come as `sqlite3.Row`); for the table modules, and tests that look inside."""
        return self.connection.execute(sql, tuple(parameters))

    def one(self, sql: str, parameters: Iterable = ()) -> sqlite3.Row | None:
        return self.execute(sql, parameters).fetchone()

    def all(self, sql: str, parameters: Iterable = ()) -> list[sqlite3.Row]:
        return self.execute(sql, parameters).fetchall()

    def insert(self, table: str, values: dict) -> int:
        """Insert one row of `values` (column: value) into `table`; its id. Inside a `transaction()`."""
        names = ", ".join(values)
        marks = ", ".join("?" for _ in values)
        return self.execute(f"INSERT INTO {table}({names}) VALUES ({marks})", values.values()).lastrowid

    @contextmanager
    def transaction(self) -> Iterator[None]:
        """BEGIN IMMEDIATE ... COMMIT, or ROLLBACK when the block raises: a write is whole or absent."""
        self.connection.execute("BEGIN IMMEDIATE")
        try:
            yield
        except BaseException:
            self.connection.execute("ROLLBACK")
            raise
        self.connection.execute("COMMIT")

    # -- objects -------------------------------------------------------------------------------------------------

    def register_objects(self, objects: Iterable[tuple[str | None, int]]) -> None:
        """Catalogue stored objects, (sha256, bytes) each (a None sha256 is skipped), inside the caller's
        transaction. An object not on disk is refused (RuntimeError, so the transaction rolls back): a row that
        names an object is committed only once the object is there."""
        objects = [(sha256, size) for sha256, size in objects if sha256 is not None]
        for sha256, _ in objects:
            if not self.objects.exists(sha256):
                raise RuntimeError(f"object {sha256} is not in the store; refusing to catalogue it")
        for sha256, size in objects:
            self.execute("INSERT OR IGNORE INTO objects(sha256, bytes, created_at) VALUES (?, ?, ?)",
                         (sha256, size, utc_now()))  # fmt: skip

    def knows_object(self, sha256: str) -> bool:
        """Whether the catalogue knows object `sha256` (the gallery serves nothing else)."""
        return self.one("SELECT 1 FROM objects WHERE sha256 = ?", (sha256,)) is not None
