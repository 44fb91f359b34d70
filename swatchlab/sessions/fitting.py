"""`swatchlab fit`: fit a material's fiber parameters to its `fit` shots, evaluate on all its shots, catalogue it.

The photographs are the session's calibrated ones (the newest calibration's
matrix applied) on the sample region, clipped pixels excluded. The fit runs at
a reduced resolution (`max_width`, a measured dial: the gradient needs far
fewer pixels than the gallery) on box-averaged photographs; the evaluation
renders every shot of the material at the photograph's own resolution with
the fitted parameters, so that fit and held-out errors can be read apart.
A fit, its evaluation renders and their errors are stored in one transaction.
"""

from __future__ import annotations

import json
import math
import time
import uuid
from collections.abc import Callable
from dataclasses import asdict

import numpy as np

from catalog import Workspace
from catalog.workspace import EvaluationRecord, FitRecord
from configuration import Configuration, parameters_as_lists
from configuration.vocabulary import SPLITS
from ingest import parse_session
from swatchlab.sessions.photos import calibrated_photo, session_matrix
from swatchlab.sessions.rendering import RenderJobError, fabric_of, material_parameters, render_record


class FitJobError(ValueError):
    """The material cannot be fitted as asked; the message says why and what to do."""


def image_errors(rendered, photo: np.ndarray, usable: np.ndarray) -> tuple[float, float, int]:
    """(loss as the fit defines it, RMSE, pixels) of a `RenderResult` against a photograph on the usable
    pixels. The loss leaves the render's own noise out (see `RenderResult.squared_error`); the RMSE is the
    plain one of the averaged image, noise included."""
    weight = usable.astype(np.float64)[..., None]
    pixels = int(usable.sum())
    if pixels == 0:
        return math.nan, math.nan, 0
    squared = float((weight * (rendered.image - photo) ** 2).sum()) / (3 * pixels)
    mean = float((weight * photo).sum()) / (3 * pixels)
    return rendered.squared_error(photo, usable) / max(mean, 1e-12) ** 2, math.sqrt(squared), pixels


def fit_material(
    workspace: Workspace,
    session_name: str,
    material: str,
    *,
    iterations: int = 40,
    learning_rate: float = 0.05,
    parameterisation: str = "rescaled",
    quality: str = "preview",
    spp: int = 16,
    max_width: int = 64,
    seed: int = 0,
    uncalibrated: bool = False,
    on_step: Callable | None = None,
    on_evaluation: Callable[[dict], None] | None = None,
) -> dict:
    """Fit `material`, evaluate it on all its shots, store it; returns the stored summary (JSON-ready)."""
    from fit.fitting import FitSettings, fit
    from fit.parameters import SLOTS, slot_label, to_vector
    from fit.targets import FitTarget
    from render_backend.quality import quality_preset
    from render_backend.render import render

    manifest = workspace.latest_manifest(session_name)
    if manifest is None:
        known = ", ".join(workspace.session_names()) or "none yet"
        raise FitJobError(f"no session {session_name!r} in {workspace.root} (sessions: {known}); run swatchlab ingest")
    session = parse_session(manifest["text"].encode(), manifest["root"])
    if material not in session.materials:
        raise FitJobError(f"session {session_name!r} has no material {material!r} (materials: "
                          f"{', '.join(session.materials) or 'none'})")  # fmt: skip
    if max_width < 4:
        raise FitJobError(f"--max-width {max_width}: expected at least 4 pixels")
    quality_preset(quality)  # an unknown quality fails before anything is rendered
    spec = session.materials[material]
    if spec.scanned:
        raise FitJobError(f"material {material!r} is a scanned grid: the fit renders the fiber model, which needs "
                          "fiber curves (give a preset or a traced geometry file to fit it)")  # fmt: skip
    rows = [r for r in workspace.images_of_session(session_name) if r["role"] == "sample" and r["material"] == material]
    fit_rows = [r for r in rows if r["split"] == "fit"]
    if not fit_rows:
        raise FitJobError(f'material {material!r} has no ingested shots with split = "fit" to fit to')
    try:
        calibration_id, matrix = session_matrix(workspace, session_name, uncalibrated=uncalibrated)
    except ValueError as error:
        raise FitJobError(str(error)) from None
    try:
        initial = material_parameters(spec)
    except RenderJobError as error:
        raise FitJobError(str(error)) from None
    fabric = fabric_of(spec, session.root)

    targets, photos = [], {}
    for row in rows:
        photos[row["id"]] = calibrated_photo(workspace, row, matrix)
    for row in fit_rows:
        image, usable = photos[row["id"]]
        if not usable.any():
            raise FitJobError(f"shot {row['file']}: no usable pixel (the sample is out of view or all clipped)")
        configuration = Configuration.from_dict(json.loads(row["configuration"]))
        target = FitTarget(configuration, image, usable.astype(np.float64), name=row["file"])
        small = target.box_averaged(max(1, math.ceil(row["width"] / max_width)))
        if not (small.weight > 0).any():
            raise FitJobError(f"shot {row['file']}: no block of usable pixels at --max-width {max_width}")
        targets.append(small)

    settings = FitSettings(iterations=iterations, learning_rate=learning_rate, parameterisation=parameterisation,
                           quality=quality, spp=spp, seed=seed)  # fmt: skip
    started = time.perf_counter()
    result = fit(targets, fabric, initial, settings, on_step=on_step)
    fit_seconds = time.perf_counter() - started

    labels = [slot_label(slot) for slot in SLOTS]
    history = {
        "labels": labels,
        "losses": result.losses,
        "seconds": [step.seconds for step in result.steps],
        # trajectory[i]: the parameters (rescaled units) at which losses[i] was measured
        "trajectory": [to_vector(step.parameters, "rescaled").tolist() for step in result.steps],
        "final": to_vector(result.parameters, "rescaled").tolist(),
    }

    evaluations, summary_shots = [], []
    scenes: dict = {}
    for row in rows:
        image, usable = photos[row["id"]]
        configuration = Configuration.from_dict(json.loads(row["configuration"]))
        rendered = render(configuration, "fiber", result.parameters, quality, resolution=(row["width"], row["height"]),
                          fabric=fabric, seed=seed, scenes=scenes)  # fmt: skip
        loss, rmse, pixels = image_errors(rendered, image, usable)
        sha, size = workspace.objects.put({"RGB": rendered.image})
        record = render_record(row, rendered, sha, size, seed=seed)  # fit_id is set when the fit is stored
        evaluations.append(EvaluationRecord(render=record, split=row["split"], loss=loss, rmse=rmse, pixels=pixels))
        shot = {"file": row["file"], "split": row["split"], "loss": loss, "rmse": rmse, "pixels": pixels,
                "render": sha, "seconds": rendered.seconds}  # fmt: skip
        summary_shots.append(shot)
        if on_evaluation:
            on_evaluation(shot)

    plot = workspace.root / "reports" / f"fit-{_safe(session_name)}-{_safe(material)}-{uuid.uuid4().hex[:8]}.png"
    from fit.report import write_fit_png

    write_fit_png(plot, history, title=f"{session_name} / {material}: {parameterisation} fit, {iterations} iterations")
    record = FitRecord(
        session=session_name, material=material, model="fiber",
        calibration_id=calibration_id,
        parameters=parameters_as_lists(result.parameters), initial=parameters_as_lists(initial),
        settings={**asdict(settings), "max_width": max_width, "targets": [t.name for t in targets]},
        history=history, loss=result.final_loss, iterations=iterations, seconds=fit_seconds,
        variant=result.variant, plot=str(plot),
    )  # fmt: skip
    fit_id = workspace.add_fit(record, evaluations)
    return {
        "session": session_name,
        "material": material,
        "fit_id": fit_id,
        "parameters": record.parameters,
        "initial": record.initial,
        "loss": record.loss,
        "iterations": iterations,
        "seconds": fit_seconds,
        "calibration_id": record.calibration_id,
        "plot": str(plot),
        "mean_loss": {split: _mean([s["loss"] for s in summary_shots if s["split"] == split]) for split in SPLITS},
        "shots": summary_shots,
    }


def _mean(values: list[float]) -> float | None:
    values = [v for v in values if math.isfinite(v)]
    return float(np.mean(values)) if values else None


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)[:40]
