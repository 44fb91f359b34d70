"""The catalogue's colour calibrations of chart shots (`Workspace.calibrations`): a new row every time."""

from __future__ import annotations

import json

from catalog.database import Database, utc_now
from catalog.records import StoredCalibration


class Calibrations:
    """The calibrations of one catalogue."""

    def __init__(self, database: Database) -> None:
        self.database = database

    def add(self, *, shot_id: int, image_id: int, report: dict, spp: int, seconds: float) -> int:
        """Store a calibration (the `calib` JSON report); a new row every time, never an overwrite."""
        with self.database.transaction():
            return self.database.insert("calibrations", {
                "shot_id": shot_id, "image_id": image_id, "matrix": json.dumps(report["matrix"]),
                "anchor_index": report["anchor_index"], "white_residual": report["white_residual"],
                "mean_delta_e": report["delta_e"]["mean"], "verdict": report["verdict"],
                "report": json.dumps(report, sort_keys=True), "spp": spp, "seconds": seconds, "created_at": utc_now(),
            })  # fmt: skip

    def get(self, calibration_id: int) -> StoredCalibration | None:
        """The calibration of that id, or None."""
        row = self.database.one("SELECT * FROM calibrations WHERE id = ?", (calibration_id,))
        return None if row is None else StoredCalibration.from_row(row)

    def newest(self, session_name: str) -> StoredCalibration | None:
        """The session's newest calibration (under any manifest version): the one to apply; or None."""
        row = self.database.one(
            "SELECT calibrations.* FROM calibrations JOIN shots ON calibrations.shot_id = shots.id"
            " JOIN manifests ON shots.manifest_id = manifests.id JOIN sessions ON manifests.session_id = sessions.id"
            " WHERE sessions.name = ? ORDER BY calibrations.id DESC LIMIT 1",
            (session_name,),
        )
        return None if row is None else StoredCalibration.from_row(row)
