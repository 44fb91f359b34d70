"""The catalogue's fits of materials' parameters and their per-shot evaluations (`Workspace.fits`)."""

from __future__ import annotations

import json

from catalog.database import Database, utc_now
from catalog.records import EvaluationRecord, FitRecord, StoredEvaluation, StoredFit
from catalog.renders import Renders


class Fits:
    """The fits of one catalogue; a fit's evaluation renders go in through `renders`, in the fit's transaction."""

    def __init__(self, database: Database, renders: Renders) -> None:
        self.database = database
        self.renders = renders

    def add(self, record: FitRecord, evaluations: list[EvaluationRecord]) -> int:
        """Store a fit with its evaluation renders, all in one transaction: a fit is never half-stored."""
        db = self.database
        with db.transaction():
            session = db.one("SELECT id FROM sessions WHERE name = ?", (record.session,))
            if session is None:
                raise RuntimeError(f"no session {record.session!r} in the catalogue")
            fit_id = db.insert("fits", {
                "session_id": session["id"], "material": record.material, "model": record.model,
                "calibration_id": record.calibration_id,
                "parameters": json.dumps(record.parameters, sort_keys=True),
                "initial": json.dumps(record.initial, sort_keys=True),
                "settings": json.dumps(record.settings, sort_keys=True), "history": json.dumps(record.history),
                "loss": record.loss, "iterations": record.iterations, "seconds": record.seconds,
                "variant": record.variant, "plot": record.plot, "created_at": utc_now(),
            })  # fmt: skip
            for evaluation in evaluations:
                render_id = self.renders.insert(evaluation.render, fit_id=fit_id)
                db.insert("fit_evaluations", {
                    "fit_id": fit_id, "shot_id": evaluation.render.shot_id, "render_id": render_id,
                    "split": evaluation.split, "loss": evaluation.loss, "rmse": evaluation.rmse,
                    "pixels": evaluation.pixels,
                })  # fmt: skip
            return fit_id

    def newest(self, session_name: str, material: str, model: str | None = None) -> StoredFit | None:
        """The newest fit of `material` in the session (of `model`'s, when given), or None."""
        row = self.database.one(
            "SELECT fits.* FROM fits JOIN sessions ON fits.session_id = sessions.id"
            " WHERE sessions.name = ? AND fits.material = ? AND (? IS NULL OR fits.model = ?)"
            " ORDER BY fits.id DESC LIMIT 1",
            (session_name, material, model, model),
        )
        return None if row is None else StoredFit.from_row(row)

    def newest_of_each_model(self, session_name: str, material: str) -> list[StoredFit]:
        """The newest fit of `material` in the session for each model that has one, by model name."""
        rows = self.database.all(
            "SELECT fits.* FROM fits JOIN sessions ON fits.session_id = sessions.id"
            " WHERE sessions.name = ? AND fits.material = ? AND fits.id = (SELECT MAX(f.id) FROM fits f"
            "   WHERE f.session_id = fits.session_id AND f.material = fits.material AND f.model = fits.model)"
            " ORDER BY fits.model",
            (session_name, material),
        )
        return [StoredFit.from_row(row) for row in rows]

    def evaluations(self, fit_id: int) -> list[StoredEvaluation]:
        """A fit's per-shot evaluations (with the shot's file and the render's object), fit shots first."""
        rows = self.database.all(
            "SELECT fit_evaluations.*, shots.file, renders.object_sha256 AS render_sha256 FROM fit_evaluations"
            " JOIN shots ON fit_evaluations.shot_id = shots.id JOIN renders ON fit_evaluations.render_id = renders.id"
            " WHERE fit_evaluations.fit_id = ? ORDER BY fit_evaluations.split, shots.shot_index",
            (fit_id,),
        )
        return [StoredEvaluation.from_row(row) for row in rows]
