"""The catalogue's renders of shots' configurations (`Workspace.renders`)."""

from __future__ import annotations

import json
from dataclasses import asdict

from catalog.database import NEWEST_MANIFEST, Database, utc_now
from catalog.records import RENDER_COLUMNS, RENDER_OBJECTS, RenderRecord, ShotRender, StoredRender


class Renders:
    """The renders of one catalogue."""

    def __init__(self, database: Database) -> None:
        self.database = database

    def add(self, record: RenderRecord) -> int:
        """Insert a render; its image object must already be in the store."""
        with self.database.transaction():
            return self.insert(record)

    def insert(self, record: RenderRecord, *, fit_id: int | None = None) -> int:
        """Insert a render inside the caller's transaction (a fit stores its evaluation renders so), with
        `fit_id` in place of the record's when given."""
        self.database.register_objects([(record.object_sha256, record.object_bytes)])
        values = asdict(record)
        del values["object_bytes"]
        values["parameters"] = json.dumps(record.parameters, sort_keys=True)
        if fit_id is not None:
            values["fit_id"] = fit_id
        return self.database.insert("renders", {**values, "created_at": utc_now()})

    def get(self, render_id: int) -> StoredRender | None:
        """One render, or None."""
        row = self.database.one(f"SELECT {RENDER_COLUMNS} FROM renders {RENDER_OBJECTS} WHERE renders.id = ?", (render_id,))
        return None if row is None else StoredRender.from_row(row)

    def newest(self, image_id: int, model: str, size: tuple[int, int] | None = None) -> StoredRender | None:
        """The newest render of an image with a model at `size` (width, height; None: the photograph's own,
        the one `of_session` lists; a quick look at another size never stands for it), or None."""
        if size is None:
            row = self.database.one(
                f"SELECT {RENDER_COLUMNS} FROM renders {RENDER_OBJECTS} JOIN images ON images.id = renders.image_id"
                " WHERE renders.image_id = ? AND renders.model = ? AND renders.width = images.width"
                " AND renders.height = images.height ORDER BY renders.id DESC LIMIT 1", (image_id, model)
            )
        else:
            row = self.database.one(
                f"SELECT {RENDER_COLUMNS} FROM renders {RENDER_OBJECTS} WHERE image_id = ? AND model = ?"
                " AND width = ? AND height = ? ORDER BY renders.id DESC LIMIT 1", (image_id, model, *size)
            )
        return None if row is None else StoredRender.from_row(row)

    def for_job(self, job_key: str) -> StoredRender | None:
        """The newest render of a job (any shot) whose object is still in the store, or None."""
        query = f"SELECT {RENDER_COLUMNS} FROM renders {RENDER_OBJECTS} WHERE job_key = ? ORDER BY renders.id DESC"
        for row in self.database.execute(query, (job_key,)):
            if self.database.objects.exists(row["object_sha256"]):
                return StoredRender.from_row(row)
        return None

    def of_session(self, session_name: str) -> list[ShotRender]:
        """The newest render of each model, at its photograph's size (quick looks at another size are not
        listed), for the newest image of every sample shot of the session's newest manifest, in shot order,
        then by model."""
        rows = self.database.all(
            f"SELECT {RENDER_COLUMNS}, shots.file, shots.material, shots.split, shots.shot_index, shots.configuration"
            f" FROM renders {RENDER_OBJECTS} JOIN shots ON renders.shot_id = shots.id"
            " WHERE shots.role = 'sample' AND shots.manifest_id = "
            + NEWEST_MANIFEST
            + " AND renders.image_id = (SELECT MAX(id) FROM images WHERE images.shot_id = shots.id)"
            " AND renders.id = (SELECT MAX(r.id) FROM renders r JOIN images i ON i.id = r.image_id"
            "   WHERE r.image_id = renders.image_id AND r.model = renders.model"
            "   AND r.width = i.width AND r.height = i.height)"
            " ORDER BY shots.shot_index, renders.model",
            (session_name,),
        )
        return [ShotRender.from_row(row) for row in rows]
