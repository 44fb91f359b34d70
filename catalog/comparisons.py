"""The catalogue's comparisons of renders with their calibrated photographs, and the one query that averages
their metrics per material, model and split (`Workspace.comparisons`)."""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import asdict

from catalog.database import NEWEST_MANIFEST, Database, utc_now
from catalog.records import COMPARISON_IMAGES, ComparisonRecord, MetricMeans, StoredComparison
from configuration.vocabulary import METRIC_NAMES

# A comparison with its shot and render (the columns `StoredComparison` adds to the table's).
_SELECT = (
    "SELECT comparisons.*, shots.file, shots.material, shots.shot_index, renders.object_sha256 AS render_sha256,"
    " renders.fit_id, renders.quality, renders.spp, renders.noise AS render_noise FROM comparisons"
    " JOIN shots ON comparisons.shot_id = shots.id JOIN renders ON comparisons.render_id = renders.id"
)
# The newest comparison of each model of every shot of a session's newest manifest (one parameter: its name).
_NEWEST_OF_SESSION = (
    " WHERE comparisons.id = (SELECT MAX(c.id) FROM comparisons c WHERE c.shot_id = comparisons.shot_id"
    "   AND c.model = comparisons.model)"
    " AND shots.manifest_id = " + NEWEST_MANIFEST
)
# The mean of a metric column over its finite values: NaN is stored as NULL, and 9e999 reads as +infinity in
# SQLite, so abs() < 9e999 leaves both infinities out too. AVG skips the NULLs; all NULL gives NULL.
_FINITE_MEAN = "AVG(CASE WHEN abs(comparisons.{0}) < 9e999 THEN comparisons.{0} END) AS {0}"


class Comparisons:
    """The comparisons of one catalogue."""

    def __init__(self, database: Database) -> None:
        self.database = database

    def add(self, record: ComparisonRecord, objects: dict[str, tuple[str, int]]) -> int:
        """Store a comparison; `objects` maps each of `COMPARISON_IMAGES` (photo, relative, false_colour, flip)
        to its (sha256, bytes), all already in the store."""
        if set(objects) != set(COMPARISON_IMAGES):
            raise ValueError(f"comparison objects {sorted(objects)}: expected {', '.join(COMPARISON_IMAGES)}")
        db = self.database
        removed = record.spectrum_noise_removed
        values = {**asdict(record), "aligned": int(record.aligned),
                  "spectrum_noise_removed": None if removed is None else int(removed)}  # fmt: skip
        values.update({f"{name}_sha256": sha for name, (sha, _) in objects.items()})
        with db.transaction():
            db.register_objects(objects.values())
            return db.insert("comparisons", {**values, "created_at": utc_now()})

    def find(self, render_id: int, calibration_id: int | None, aligned: bool) -> StoredComparison | None:
        """The newest comparison of this render under this calibration (None: uncalibrated) and alignment."""
        row = self.database.one(
            _SELECT + " WHERE comparisons.render_id = ? AND comparisons.calibration_id IS ? AND comparisons.aligned = ?"
            " ORDER BY comparisons.id DESC LIMIT 1",
            (render_id, calibration_id, int(aligned)),
        )
        return None if row is None else StoredComparison.from_row(row)

    def of_session(self, session_name: str) -> list[StoredComparison]:
        """The newest comparison of each model of every shot of the session's newest manifest, in shot order."""
        rows = self.database.all(
            _SELECT + _NEWEST_OF_SESSION + " ORDER BY shots.shot_index, comparisons.model", (session_name,)
        )
        return [StoredComparison.from_row(row) for row in rows]

    def means_of_session(self, session_name: str) -> list[MetricMeans]:
        """The metrics' means per (material, model, split) over the comparisons `of_session` lists (what the
        gallery shows)."""
        return self._means(_NEWEST_OF_SESSION, (session_name,))

    def means_of(self, comparison_ids: Iterable[int]) -> list[MetricMeans]:
        """The metrics' means per (material, model, split) over these comparisons (what one compare run made or
        found)."""
        return self._means(" WHERE comparisons.id IN (SELECT value FROM json_each(?))",
                           (json.dumps(sorted(set(comparison_ids))),))  # fmt: skip

    def _means(self, where: str, parameters: tuple) -> list[MetricMeans]:
        """The one aggregate: GROUP BY material, model, split with the finite mean of every metric, fit before
        held-out (sorted by material, then model, then split)."""
        rows = self.database.all(
            "SELECT shots.material, comparisons.model, comparisons.split, COUNT(*) AS shots, "
            + ", ".join(_FINITE_MEAN.format(name) for name in METRIC_NAMES)
            + " FROM comparisons JOIN shots ON comparisons.shot_id = shots.id"
            + where
            + " GROUP BY shots.material, comparisons.model, comparisons.split"
            " ORDER BY shots.material, comparisons.model, comparisons.split",
            parameters,
        )
        return [MetricMeans(material=row["material"], model=row["model"], split=row["split"], shots=row["shots"],
                            means={name: row[name] for name in METRIC_NAMES}) for row in rows]  # fmt: skip
