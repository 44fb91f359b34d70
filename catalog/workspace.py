"""A workspace folder: catalog.sqlite (WAL, foreign keys, migrations) beside the object store.

Only the coordinating process writes the catalogue. A row that names an object
is committed only once that object is on disk, so a crash at any moment leaves
either nothing or a whole, consistent record.
"""

from __future__ import annotations

import json
import os
import sqlite3
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from catalog.object_store import ObjectStore, content_sha256
from catalog.schema import MIGRATIONS, SCHEMA_VERSION

WORKSPACE_ENV = "SWATCHLAB_WORKSPACE"
DEFAULT_WORKSPACE = "swatchlab-workspace"


def default_workspace_path() -> Path:
    """$SWATCHLAB_WORKSPACE, else ./swatchlab-workspace."""
    return Path(os.environ.get(WORKSPACE_ENV) or DEFAULT_WORKSPACE)


def utc_now() -> str:
    return datetime.now(UTC).isoformat(timespec="microseconds")


# The id of a session's newest manifest (one parameter: the session's name).
_NEWEST_MANIFEST = (
    "(SELECT MAX(manifests.id) FROM manifests JOIN sessions ON manifests.session_id = sessions.id"
    " WHERE sessions.name = ?)"
)


@dataclass(frozen=True)
class ImageRecord:
    """One ingested image version, as it crosses from ingest into the catalogue."""

    shot_id: int
    raw_sha256: str
    raw_bytes: int
    recipe: dict
    object_sha256: str
    object_bytes: int
    mask_sha256: str | None
    mask_bytes: int
    width: int
    height: int
    iso: float
    exposure_s: float
    f_number: float
    scale: float
    clipped_fraction: float
    dark_image_id: int | None
    seconds: float


@dataclass(frozen=True)
class RenderRecord:
    """One render of a shot's configuration, as it crosses into the catalogue."""

    shot_id: int
    image_id: int
    model: str
    parameters: dict
    quality: str
    spp: int
    seed: int
    width: int
    height: int
    seconds: float
    noise: float
    fibers_kept: int
    control_points: int
    variant: str
    object_sha256: str
    object_bytes: int
    fit_id: int | None = None  # the fit whose parameters it rendered, if any
    job_key: str | None = None  # the content address of its inputs (`swatchlab.jobs.RenderJob.key`)
    target_noise: float | None = None  # the noise it rendered to; None: a fixed spp


@dataclass(frozen=True)
class FitRecord:
    """A fit of one material's parameters, as it crosses into the catalogue."""

    session: str
    material: str
    model: str
    calibration_id: int | None
    parameters: dict
    initial: dict
    settings: dict
    history: dict  # losses and parameter trajectories per iteration
    loss: float
    iterations: int
    seconds: float
    variant: str
    plot: str | None


@dataclass(frozen=True)
class EvaluationRecord:
    """A fit's render of one shot and its error against the calibrated photograph."""

    render: RenderRecord
    split: str
    loss: float
    rmse: float
    pixels: int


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


class Workspace:
    """The catalogue and object store under `root`, created on first use.

    `read_only=True` (the gallery) opens an existing workspace without the
    right to write: no folder is created, no migration runs, and a catalogue
    of another schema version is refused with what to do."""

    def __init__(self, root: str | os.PathLike, *, read_only: bool = False) -> None:
        self.root = Path(root)
        self.read_only = read_only
        if read_only:
            database = self.root / "catalog.sqlite"
            if not database.is_file():
                raise FileNotFoundError(f"workspace {self.root}: no catalog.sqlite (run swatchlab ingest first)")
            self.objects = ObjectStore(self.root / "objects", create=False)
            self.db = sqlite3.connect(f"{database.resolve().as_uri()}?mode=ro", uri=True, timeout=30.0,
                                      isolation_level=None, check_same_thread=False)  # fmt: skip
            self.db.row_factory = sqlite3.Row
            self.db.execute("PRAGMA busy_timeout=30000")
            if self.schema_version != SCHEMA_VERSION:
                self.db.close()
                raise RuntimeError(
                    f"workspace {self.root}: catalogue schema version {self.schema_version}, this swatchlab reads "
                    f"{SCHEMA_VERSION}; run any swatchlab command on it once (or upgrade swatchlab)"
                )
            return
        self.root.mkdir(parents=True, exist_ok=True)
        self.objects = ObjectStore(self.root / "objects")
        self.db = sqlite3.connect(self.root / "catalog.sqlite", timeout=30.0, isolation_level=None)
        self.db.row_factory = sqlite3.Row
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA foreign_keys=ON")
        self.db.execute("PRAGMA busy_timeout=30000")
        self.db.execute("PRAGMA synchronous=FULL")
        self._migrate()

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> Workspace:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def schema_version(self) -> int:
        return self.db.execute("PRAGMA user_version").fetchone()[0]

    def _migrate(self) -> None:
        self.db.execute("BEGIN IMMEDIATE")
        try:
            version = self.schema_version
            if version > SCHEMA_VERSION:
                raise RuntimeError(
                    f"workspace {self.root}: catalogue schema version {version} is newer than this "
                    f"swatchlab understands ({SCHEMA_VERSION}); upgrade swatchlab"
                )
            for step in range(version, SCHEMA_VERSION):
                for statement in MIGRATIONS[step].split(";"):
                    if statement.strip():
                        self.db.execute(statement)
                self.db.execute(f"PRAGMA user_version = {step + 1}")
            self.db.execute("COMMIT")
        except BaseException:
            self.db.execute("ROLLBACK")
            raise

    # -- sessions, manifests, shots ------------------------------------------------

    def record_manifest(self, session_name: str, root: str, text: str, sha256: str) -> tuple[int, int]:
        """(session_id, manifest_id) for this manifest text, created when new."""
        with self._transaction():
            self.db.execute("INSERT OR IGNORE INTO sessions(name, created_at) VALUES (?, ?)", (session_name, utc_now()))
            session_id = self.db.execute("SELECT id FROM sessions WHERE name = ?", (session_name,)).fetchone()[0]
            self.db.execute(
                "INSERT OR IGNORE INTO manifests(session_id, sha256, root, text, created_at) VALUES (?, ?, ?, ?, ?)",
                (session_id, sha256, root, text, utc_now()),
            )
            manifest_id = self.db.execute(
                "SELECT id FROM manifests WHERE session_id = ? AND sha256 = ? AND root = ?",
                (session_id, sha256, root),
            ).fetchone()[0]
        return session_id, manifest_id

    def record_shot(
        self,
        manifest_id: int,
        shot_index: int,
        *,
        file: str,
        role: str,
        material: str | None,
        split: str | None,
        configuration: dict,
    ) -> int:
        """The shot row for (manifest, index), created when new."""
        with self._transaction():
            self.db.execute(
                "INSERT OR IGNORE INTO shots(manifest_id, shot_index, file, role, material, split, configuration)"
                " VALUES (?, ?, ?, ?, ?, ?, ?)",
                (manifest_id, shot_index, file, role, material, split, json.dumps(configuration, sort_keys=True)),
            )
            return self.db.execute(
                "SELECT id FROM shots WHERE manifest_id = ? AND shot_index = ?", (manifest_id, shot_index)
            ).fetchone()[0]

    # -- images ----------------------------------------------------------------------

    def find_image(self, shot_id: int, raw_sha256: str, recipe: dict) -> sqlite3.Row | None:
        """The image of this shot made from these raw bytes with this recipe, if any."""
        return self.db.execute(
            "SELECT * FROM images WHERE shot_id = ? AND raw_sha256 = ? AND recipe = ?",
            (shot_id, raw_sha256, json.dumps(recipe, sort_keys=True)),
        ).fetchone()

    def images_of_file(self, session_id: int, file: str) -> list[sqlite3.Row]:
        """Every image ingested under this file name in this session, under any manifest version, oldest first."""
        return self.db.execute(
            "SELECT images.* FROM images JOIN shots ON images.shot_id = shots.id"
            " JOIN manifests ON shots.manifest_id = manifests.id"
            " WHERE manifests.session_id = ? AND shots.file = ? ORDER BY images.id",
            (session_id, file),
        ).fetchall()

    def latest_raw_sha256(self, session_id: int, file: str) -> str | None:
        """The raw file hash of the newest image ingested under this file name in this session."""
        row = self.db.execute(
            "SELECT images.raw_sha256 FROM images JOIN shots ON images.shot_id = shots.id"
            " JOIN manifests ON shots.manifest_id = manifests.id"
            " WHERE manifests.session_id = ? AND shots.file = ? ORDER BY images.id DESC LIMIT 1",
            (session_id, file),
        ).fetchone()
        return row[0] if row else None

    def add_image(self, record: ImageRecord) -> int:
        """Insert an image version; its objects must already be in the store."""
        for sha256 in (record.object_sha256, record.mask_sha256):
            if sha256 is not None and not self.objects.exists(sha256):
                raise RuntimeError(f"object {sha256} is not in the store; refusing to catalogue it")
        with self._transaction():
            for sha256, size in ((record.object_sha256, record.object_bytes), (record.mask_sha256, record.mask_bytes)):
                if sha256 is not None:
                    self.db.execute(
                        "INSERT OR IGNORE INTO objects(sha256, bytes, created_at) VALUES (?, ?, ?)",
                        (sha256, size, utc_now()),
                    )
            cursor = self.db.execute(
                "INSERT INTO images(shot_id, raw_sha256, raw_bytes, recipe, object_sha256, mask_sha256, width, height,"
                " iso, exposure_s, f_number, scale, clipped_fraction, dark_image_id, seconds, created_at)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    record.shot_id,
                    record.raw_sha256,
                    record.raw_bytes,
                    json.dumps(record.recipe, sort_keys=True),
                    record.object_sha256,
                    record.mask_sha256,
                    record.width,
                    record.height,
                    record.iso,
                    record.exposure_s,
                    record.f_number,
                    record.scale,
                    record.clipped_fraction,
                    record.dark_image_id,
                    record.seconds,
                    utc_now(),
                ),
            )
            return cursor.lastrowid

    def images_of_session(self, session_name: str) -> list[sqlite3.Row]:
        """The newest image of every shot of the session's newest manifest, in shot order."""
        return self.db.execute(
            "SELECT shots.shot_index, shots.file, shots.role, shots.material, shots.split, shots.configuration,"
            " images.* FROM shots JOIN images ON images.id = ("
            "   SELECT MAX(id) FROM images WHERE images.shot_id = shots.id)"
            " WHERE shots.manifest_id = " + _NEWEST_MANIFEST + " ORDER BY shots.shot_index",
            (session_name,),
        ).fetchall()

    def latest_manifest(self, session_name: str) -> sqlite3.Row | None:
        """The newest manifest ingested for this session (text and root), or None."""
        return self.db.execute(
            "SELECT manifests.* FROM manifests JOIN sessions ON manifests.session_id = sessions.id"
            " WHERE sessions.name = ? ORDER BY manifests.id DESC LIMIT 1",
            (session_name,),
        ).fetchone()

    def session_names(self) -> list[str]:
        return [row[0] for row in self.db.execute("SELECT name FROM sessions ORDER BY name")]

    # -- renders ---------------------------------------------------------------------

    def add_render(self, record: RenderRecord) -> int:
        """Insert a render; its image object must already be in the store."""
        with self._transaction():
            return self._insert_render(record)

    def _insert_render(self, record: RenderRecord, fit_id: int | None = None) -> int:
        if not self.objects.exists(record.object_sha256):
            raise RuntimeError(f"object {record.object_sha256} is not in the store; refusing to catalogue it")
        self.db.execute(
            "INSERT OR IGNORE INTO objects(sha256, bytes, created_at) VALUES (?, ?, ?)",
            (record.object_sha256, record.object_bytes, utc_now()),
        )
        cursor = self.db.execute(
            "INSERT INTO renders(shot_id, image_id, model, parameters, quality, spp, seed, width, height, seconds,"
            " noise, fibers_kept, control_points, variant, object_sha256, created_at, fit_id, job_key, target_noise)"
            " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (
                record.shot_id,
                record.image_id,
                record.model,
                json.dumps(record.parameters, sort_keys=True),
                record.quality,
                record.spp,
                record.seed,
                record.width,
                record.height,
                record.seconds,
                record.noise,
                record.fibers_kept,
                record.control_points,
                record.variant,
                record.object_sha256,
                utc_now(),
                record.fit_id if fit_id is None else fit_id,
                record.job_key,
                record.target_noise,
            ),
        )
        return cursor.lastrowid

    def render(self, render_id: int) -> sqlite3.Row | None:
        return self.db.execute("SELECT * FROM renders WHERE id = ?", (render_id,)).fetchone()

    def newest_render(self, image_id: int, model: str) -> sqlite3.Row | None:
        """The newest render of an image with a model (the one `latest_renders` shows), or None."""
        return self.db.execute(
            "SELECT * FROM renders WHERE image_id = ? AND model = ? ORDER BY id DESC LIMIT 1", (image_id, model)
        ).fetchone()

    def render_by_job_key(self, job_key: str) -> sqlite3.Row | None:
        """The newest render of a job (any shot) whose object is still in the store, or None."""
        for row in self.db.execute("SELECT * FROM renders WHERE job_key = ? ORDER BY id DESC", (job_key,)):
            if self.objects.exists(row["object_sha256"]):
                return row
        return None

    # -- calibrations ----------------------------------------------------------------

    def add_calibration(self, *, shot_id: int, image_id: int, report: dict, spp: int, seconds: float) -> int:
        """Store a calibration (the `calib` JSON report); a new row every time, never an overwrite."""
        with self._transaction():
            cursor = self.db.execute(
                "INSERT INTO calibrations(shot_id, image_id, matrix, anchor_index, white_residual, mean_delta_e,"
                " verdict, report, spp, seconds, created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    shot_id,
                    image_id,
                    json.dumps(report["matrix"]),
                    report["anchor_index"],
                    report["white_residual"],
                    report["delta_e"]["mean"],
                    report["verdict"],
                    json.dumps(report, sort_keys=True),
                    spp,
                    seconds,
                    utc_now(),
                ),
            )
            return cursor.lastrowid

    def latest_calibration(self, session_name: str) -> sqlite3.Row | None:
        """The session's newest calibration (under any manifest version), or None."""
        return self.db.execute(
            "SELECT calibrations.* FROM calibrations JOIN shots ON calibrations.shot_id = shots.id"
            " JOIN manifests ON shots.manifest_id = manifests.id JOIN sessions ON manifests.session_id = sessions.id"
            " WHERE sessions.name = ? ORDER BY calibrations.id DESC LIMIT 1",
            (session_name,),
        ).fetchone()

    # -- fits ------------------------------------------------------------------------

    def add_fit(self, record: FitRecord, evaluations: list[EvaluationRecord]) -> int:
        """Store a fit with its evaluation renders, all in one transaction: a fit is never half-stored."""
        with self._transaction():
            session = self.db.execute("SELECT id FROM sessions WHERE name = ?", (record.session,)).fetchone()
            if session is None:
                raise RuntimeError(f"no session {record.session!r} in the catalogue")
            fit_id = self.db.execute(
                "INSERT INTO fits(session_id, material, model, calibration_id, parameters, initial, settings,"
                " history, loss, iterations, seconds, variant, plot, created_at)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    session["id"],
                    record.material,
                    record.model,
                    record.calibration_id,
                    json.dumps(record.parameters, sort_keys=True),
                    json.dumps(record.initial, sort_keys=True),
                    json.dumps(record.settings, sort_keys=True),
                    json.dumps(record.history),
                    record.loss,
                    record.iterations,
                    record.seconds,
                    record.variant,
                    record.plot,
                    utc_now(),
                ),
            ).lastrowid
            for evaluation in evaluations:
                render_id = self._insert_render(evaluation.render, fit_id=fit_id)
                self.db.execute(
                    "INSERT INTO fit_evaluations(fit_id, shot_id, render_id, split, loss, rmse, pixels)"
                    " VALUES (?, ?, ?, ?, ?, ?, ?)",
                    (fit_id, evaluation.render.shot_id, render_id, evaluation.split, evaluation.loss,
                     evaluation.rmse, evaluation.pixels),
                )  # fmt: skip
            return fit_id

    def latest_fit(self, session_name: str, material: str) -> sqlite3.Row | None:
        """The newest fit of `material` in the session, or None."""
        return self.db.execute(
            "SELECT fits.* FROM fits JOIN sessions ON fits.session_id = sessions.id"
            " WHERE sessions.name = ? AND fits.material = ? ORDER BY fits.id DESC LIMIT 1",
            (session_name, material),
        ).fetchone()

    def fit_evaluations(self, fit_id: int) -> list[sqlite3.Row]:
        """A fit's per-shot evaluations (with the shot's file), fit shots first."""
        return self.db.execute(
            "SELECT fit_evaluations.*, shots.file, renders.object_sha256 FROM fit_evaluations"
            " JOIN shots ON fit_evaluations.shot_id = shots.id JOIN renders ON fit_evaluations.render_id = renders.id"
            " WHERE fit_id = ? ORDER BY fit_evaluations.split, shots.shot_index",
            (fit_id,),
        ).fetchall()

    # -- comparisons -----------------------------------------------------------------

    def latest_renders(self, session_name: str) -> list[sqlite3.Row]:
        """The newest render of each model for the newest image of every sample shot, in shot order."""
        return self.db.execute(
            "SELECT renders.*, shots.file, shots.material, shots.split, shots.shot_index, shots.configuration"
            " FROM renders JOIN shots ON renders.shot_id = shots.id"
            " WHERE shots.role = 'sample' AND shots.manifest_id = "
            + _NEWEST_MANIFEST
            + " AND renders.image_id = (SELECT MAX(id) FROM images WHERE images.shot_id = shots.id)"
            " AND renders.id = (SELECT MAX(r.id) FROM renders r WHERE r.image_id = renders.image_id"
            "   AND r.model = renders.model)"
            " ORDER BY shots.shot_index, renders.model",
            (session_name,),
        ).fetchall()

    def find_comparison(self, render_id: int, calibration_id: int | None, aligned: bool) -> sqlite3.Row | None:
        return self.db.execute(
            "SELECT * FROM comparisons WHERE render_id = ? AND calibration_id IS ? AND aligned = ?",
            (render_id, calibration_id, int(aligned)),
        ).fetchone()

    def add_comparison(self, record: dict, objects: dict[str, tuple[str, int]]) -> int:
        """Store a comparison; `objects` maps photo/relative/false_colour/flip to (sha256, bytes), all
        already in the store."""
        for sha, _ in objects.values():
            if not self.objects.exists(sha):
                raise RuntimeError(f"object {sha} is not in the store; refusing to catalogue it")
        columns = {**record, **{f"{name}_sha256": sha for name, (sha, _) in objects.items()}, "created_at": utc_now()}
        with self._transaction():
            for sha, size in objects.values():
                self.db.execute(
                    "INSERT OR IGNORE INTO objects(sha256, bytes, created_at) VALUES (?, ?, ?)", (sha, size, utc_now())
                )
            names = ", ".join(columns)
            marks = ", ".join("?" for _ in columns)
            return self.db.execute(
                f"INSERT INTO comparisons({names}) VALUES ({marks})", list(columns.values())
            ).lastrowid

    def comparisons_of_session(self, session_name: str) -> list[sqlite3.Row]:
        """The newest comparison of each render that `latest_renders` lists, with shot and material."""
        return self.db.execute(
            "SELECT comparisons.*, shots.file, shots.material, shots.shot_index, renders.object_sha256 AS render_sha256,"
            " renders.fit_id, renders.quality, renders.spp FROM comparisons"
            " JOIN shots ON comparisons.shot_id = shots.id JOIN renders ON comparisons.render_id = renders.id"
            " WHERE comparisons.id = (SELECT MAX(c.id) FROM comparisons c WHERE c.shot_id = comparisons.shot_id"
            "   AND c.model = comparisons.model)"
            " AND shots.manifest_id = " + _NEWEST_MANIFEST + " ORDER BY shots.shot_index, comparisons.model",
            (session_name,),
        ).fetchall()

    def image(self, image_id: int) -> sqlite3.Row | None:
        """One ingested image version's row."""
        return self.db.execute("SELECT * FROM images WHERE id = ?", (image_id,)).fetchone()

    def has_object(self, sha256: str) -> bool:
        """Whether the catalogue knows object `sha256` (the gallery serves nothing else)."""
        return self.db.execute("SELECT 1 FROM objects WHERE sha256 = ?", (sha256,)).fetchone() is not None

    # -- integrity -------------------------------------------------------------------

    def verify(self, *, rehash: bool = False) -> VerifyReport:
        """Check that every catalogued object exists (and, with `rehash`, still hashes to its name),
        that no stored object is unreferenced, and that no temp file is left behind."""
        report = VerifyReport()
        referenced = {row[0] for row in self.db.execute("SELECT sha256 FROM objects")}
        used = {
            sha
            for row in self.db.execute(
                "SELECT object_sha256, mask_sha256 FROM images UNION ALL SELECT object_sha256, NULL FROM renders"
                " UNION ALL SELECT photo_sha256, relative_sha256 FROM comparisons"
                " UNION ALL SELECT false_colour_sha256, flip_sha256 FROM comparisons"
            )
            for sha in row
            if sha is not None
        }
        stored = self.objects.all_ids()
        report.objects_checked = len(stored)
        report.missing = sorted(referenced - stored)
        report.orphaned = sorted((stored - referenced) | (referenced - used))
        report.temporaries = sorted(str(p) for p in self.objects.tmp_dir.iterdir())
        if rehash:
            for sha256 in sorted(stored & referenced):
                try:
                    ok = content_sha256(self.objects.get(sha256)) == sha256
                except Exception:  # a truncated or unreadable file is exactly what this looks for
                    ok = False
                if not ok:
                    report.corrupt.append(sha256)
        return report

    def _transaction(self):
        return _Transaction(self.db)


class _Transaction:
    def __init__(self, db: sqlite3.Connection) -> None:
        self.db = db

    def __enter__(self) -> None:
        self.db.execute("BEGIN IMMEDIATE")

    def __exit__(self, exc_type, exc, tb) -> None:
        self.db.execute("COMMIT" if exc_type is None else "ROLLBACK")
