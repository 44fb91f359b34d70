"""The catalogue's sessions, their manifest versions, shots and ingested images (`Workspace.images`)."""

from __future__ import annotations

import json
from dataclasses import asdict

from catalog.database import NEWEST_MANIFEST, Database, utc_now
from catalog.records import IMAGE_COLUMNS, IMAGE_OBJECTS, ImageRecord, ShotImage, StoredImage, StoredManifest

# An image version under a file name of a session, under any manifest version (parameters: session id, file).
_IMAGES_OF_FILE = (
    f"SELECT {IMAGE_COLUMNS} FROM images {IMAGE_OBJECTS} JOIN shots ON images.shot_id = shots.id"
    " JOIN manifests ON shots.manifest_id = manifests.id WHERE manifests.session_id = ? AND shots.file = ?"
)


class Images:
    """Sessions, manifests, shots and images of one catalogue."""

    def __init__(self, database: Database) -> None:
        self.database = database

    # -- sessions and manifests ----------------------------------------------------------------------------------

    def add_manifest(self, session_name: str, root: str, text: str, sha256: str) -> tuple[int, int]:
        """(session_id, manifest_id) for this manifest text, created when new."""
        db = self.database
        with db.transaction():
            db.execute("INSERT OR IGNORE INTO sessions(name, created_at) VALUES (?, ?)", (session_name, utc_now()))
            session_id = db.one("SELECT id FROM sessions WHERE name = ?", (session_name,))[0]
            db.execute(
                "INSERT OR IGNORE INTO manifests(session_id, sha256, root, text, created_at) VALUES (?, ?, ?, ?, ?)",
                (session_id, sha256, root, text, utc_now()),
            )
            manifest_id = db.one(
                "SELECT id FROM manifests WHERE session_id = ? AND sha256 = ? AND root = ?", (session_id, sha256, root)
            )[0]
        return session_id, manifest_id

    def sessions(self) -> list[str]:
        """Every session's name, sorted."""
        return [row[0] for row in self.database.execute("SELECT name FROM sessions ORDER BY name")]

    def newest_manifest(self, session_name: str) -> StoredManifest | None:
        """The newest manifest ingested for this session (text and root), or None."""
        row = self.database.one(
            "SELECT manifests.* FROM manifests JOIN sessions ON manifests.session_id = sessions.id"
            " WHERE sessions.name = ? ORDER BY manifests.id DESC LIMIT 1",
            (session_name,),
        )
        return None if row is None else StoredManifest.from_row(row)

    # -- shots ---------------------------------------------------------------------------------------------------

    def add_shot(self, manifest_id: int, shot_index: int, *, file: str, role: str, material: str | None,
                 split: str | None, configuration: dict | None) -> int:  # fmt: skip
        """The shot row for (manifest, index), created when new; `configuration` as `Configuration.to_dict`."""
        db = self.database
        with db.transaction():
            db.execute(
                "INSERT OR IGNORE INTO shots(manifest_id, shot_index, file, role, material, split, configuration)"
                " VALUES (?, ?, ?, ?, ?, ?, ?)",
                (manifest_id, shot_index, file, role, material, split, json.dumps(configuration, sort_keys=True)),
            )
            return db.one("SELECT id FROM shots WHERE manifest_id = ? AND shot_index = ?", (manifest_id, shot_index))[0]

    def of_session(self, session_name: str) -> list[ShotImage]:
        """The newest image of every shot of the session's newest manifest, in shot order."""
        rows = self.database.all(
            "SELECT shots.id AS shot_id, shots.shot_index, shots.file, shots.role, shots.material, shots.split,"
            " shots.configuration, images.id AS image_id, images.object_sha256, images.mask_sha256, images.width,"
            " images.height, images.scale, images.clipped_fraction"
            " FROM shots JOIN images ON images.id = (SELECT MAX(id) FROM images WHERE images.shot_id = shots.id)"
            " WHERE shots.manifest_id = " + NEWEST_MANIFEST + " ORDER BY shots.shot_index",
            (session_name,),
        )
        return [ShotImage.from_row(row) for row in rows]

    # -- images --------------------------------------------------------------------------------------------------

    def add(self, record: ImageRecord) -> int:
        """Insert an image version (its objects, image and mask, must already be in the store); its id. An image
        already there (same shot, raw bytes and recipe: a concurrent ingest got there first) is kept, its id
        returned: behind the ingest lock, a second line of defence against the race."""
        db = self.database
        values = asdict(record)
        del values["object_bytes"], values["mask_bytes"]
        values["recipe"] = json.dumps(record.recipe, sort_keys=True)
        values["created_at"] = utc_now()
        with db.transaction():
            db.register_objects([(record.object_sha256, record.object_bytes), (record.mask_sha256, record.mask_bytes)])
            db.execute(f"INSERT INTO images({', '.join(values)}) VALUES ({', '.join('?' * len(values))})"
                       " ON CONFLICT(shot_id, raw_sha256, recipe) DO NOTHING", tuple(values.values()))  # fmt: skip
            return db.one("SELECT id FROM images WHERE shot_id = ? AND raw_sha256 = ? AND recipe = ?",
                          (record.shot_id, record.raw_sha256, values["recipe"]))[0]  # fmt: skip

    def get(self, image_id: int) -> StoredImage | None:
        """One ingested image version, or None."""
        row = self.database.one(f"SELECT {IMAGE_COLUMNS} FROM images {IMAGE_OBJECTS} WHERE images.id = ?", (image_id,))
        return None if row is None else StoredImage.from_row(row)

    def find(self, shot_id: int, raw_sha256: str, recipe: dict) -> StoredImage | None:
        """The image of this shot made from these raw bytes with this recipe, if any."""
        row = self.database.one(
            f"SELECT {IMAGE_COLUMNS} FROM images {IMAGE_OBJECTS} WHERE shot_id = ? AND raw_sha256 = ? AND recipe = ?",
            (shot_id, raw_sha256, json.dumps(recipe, sort_keys=True)),
        )
        return None if row is None else StoredImage.from_row(row)

    def of_file(self, session_id: int, file: str) -> list[StoredImage]:
        """Every image ingested under this file name in this session, under any manifest version, oldest first."""
        rows = self.database.all(_IMAGES_OF_FILE + " ORDER BY images.id", (session_id, file))
        return [StoredImage.from_row(row) for row in rows]

    def newest_raw(self, session_id: int, file: str) -> str | None:
        """The raw file hash of the newest image ingested under this file name in this session, or None."""
        row = self.database.one(_IMAGES_OF_FILE + " ORDER BY images.id DESC LIMIT 1", (session_id, file))
        return None if row is None else row["raw_sha256"]
