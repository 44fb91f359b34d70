"""The catalogue's one SQLite connection: pragmas, forward migrations, the read-only open, transactions, and the
one place that registers a stored object (refusing one that is not on disk).

The table modules (`images`, `renders`, `calibrations`, `fits`, `comparisons`, `integrity`) all work through
one `Database`, so every write shares its transactions and its crash-safety rule.
"""

from __future__ import annotations

import os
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


class WorkspaceError(RuntimeError):
    """A workspace whose catalogue cannot be opened or used as it is; the message is one line naming the
    workspace and what to do."""


def _folder_writable(folder: Path) -> bool:
    return os.access(folder, os.W_OK)


def read_only_uri(path: Path) -> str:
    """The URI a reader opens the catalogue `path` by, needing no write.

    Where its folder can be written, `mode=ro`: a writer may be at work there, and SQLite's shared memory
    (the -shm file, made beside the catalogue, and a -wal) keeps the reader consistent with it. Where the
    folder cannot be written no writer can be at work, and `immutable=1` reads the file as it is, with no
    lock and no -shm (which could not be made); that is only sound without a writer, which is why it is not
    used elsewhere. A writer that died there may have left commits in a -wal that immutable would not see:
    with its -shm beside it, `mode=ro` reads them without writing."""
    uri = path.resolve().as_uri()
    if _folder_writable(path.parent):
        return f"{uri}?mode=ro"
    wal, shm = path.with_name(f"{path.name}-wal"), path.with_name(f"{path.name}-shm")
    if wal.is_file() and wal.stat().st_size > 0 and shm.is_file():
        return f"{uri}?mode=ro"
    return f"{uri}?immutable=1"


class Database:
    """The SQLite catalogue of the workspace at `root` (WAL, foreign keys on, full sync), migrated forward on
    open; or, with `read_only`, an existing one opened without writing (`read_only_uri`), refused unless it
    is of this schema version. `objects` is the store whose files the catalogue's object rows name. A
    catalogue that cannot be opened raises `WorkspaceError`, one line."""

    def __init__(self, root: Path, objects: ObjectStore, *, read_only: bool = False) -> None:
        self.root = root
        self.objects = objects
        path = root / DATABASE_NAME
        if read_only and not path.is_file():
            raise FileNotFoundError(f"workspace {root}: no {DATABASE_NAME} (run swatchlab ingest first)")
        self.connection: sqlite3.Connection | None = None
        try:
            if read_only:
                self._open_read_only(path)
            else:
                self._open_to_write(path)
        except BaseException as error:
            if self.connection is not None:
                self.connection.close()
            if isinstance(error, sqlite3.Error):
                raise WorkspaceError(f"workspace {root}: cannot open its catalogue {path}: {error}") from None
            raise

    def _open_to_write(self, path: Path) -> None:
        self.uri = str(path)
        self.connection = sqlite3.connect(path, timeout=30.0, isolation_level=None)
        self.connection.row_factory = sqlite3.Row
        for pragma in ("journal_mode=WAL", "foreign_keys=ON", "busy_timeout=30000", "synchronous=FULL"):
            self.connection.execute(f"PRAGMA {pragma}")
        self._migrate()

    def _open_read_only(self, path: Path) -> None:
        self.uri = read_only_uri(path)
        self.connection = sqlite3.connect(self.uri, uri=True, timeout=30.0, isolation_level=None,
                                          check_same_thread=False)  # fmt: skip
        self.connection.row_factory = sqlite3.Row
        self.connection.execute("PRAGMA busy_timeout=30000")
        if self.schema_version != SCHEMA_VERSION:
            raise WorkspaceError(
                f"workspace {self.root}: catalogue schema version {self.schema_version}, this swatchlab reads "
                f"{SCHEMA_VERSION}; run any swatchlab command on it once (or upgrade swatchlab)"
            )

    def close(self) -> None:
        self.connection.close()

    @property
    def schema_version(self) -> int:
        return self.connection.execute("PRAGMA user_version").fetchone()[0]

    def _migrate(self) -> None:
        with self.transaction():
            version = self.schema_version
            if version > SCHEMA_VERSION:
                raise WorkspaceError(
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
