"""`swatchlab fit`: fit a material's fiber parameters to its `fit` shots, evaluate on all its shots, catalogue it.

The photographs are the session's calibrated ones (the newest calibration's
matrix applied) on the sample region, clipped pixels excluded. The fit runs at
a reduced resolution (`FitSettings.max_width`, a measured dial: the gradient
needs far fewer pixels than the gallery) on box-averaged photographs; the evaluation
renders every shot of the material at the photograph's own resolution with
the fitted parameters, so that fit and held-out errors can be read apart.
A fit, its evaluation renders and their errors are stored in one transaction.
"""

from __future__ import annotations

import math
import time
import uuid
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from catalog import EvaluationRecord, FitRecord, Workspace
from configuration import parameters_as_lists
from configuration.vocabulary import SPLITS
from fit.fitting import FitSettings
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
    settings: FitSettings,
    *,
    uncalibrated: bool = False,
    on_step: Callable | None = None,
    on_evaluation: Callable[[dict], None] | None = None,
) -> dict:
    """Fit `material` as `settings` says, evaluate it on all its shots, store it; returns the stored summary
    (JSON-ready). `uncalibrated`: the photographs as they are (already in render RGB), no colour matrix."""
    from fit.fitting import fit

    inputs = _fit_inputs(workspace, session_name, material, uncalibrated)
    photos = {row.image_id: calibrated_photo(workspace, row, inputs.matrix) for row in inputs.rows}
    targets = _fit_targets(inputs.fit_rows, photos, settings.max_width)
    started = time.perf_counter()
    result = fit(targets, inputs.fabric, inputs.initial, settings, on_step=on_step)
    fit_seconds = time.perf_counter() - started
    evaluations, shots = _evaluate(workspace, inputs, photos, result.parameters, settings, on_evaluation)

    plot = workspace.root / "reports" / f"fit-{_safe(session_name)}-{_safe(material)}-{uuid.uuid4().hex[:8]}.png"
    history = _history(result)
    from fit.report import write_fit_png

    write_fit_png(plot, history, title=f"{session_name} / {material}: {settings.parameterisation} fit, "
                                       f"{settings.iterations} iterations")  # fmt: skip
    record = FitRecord(
        session=session_name, material=material, model="fiber",
        calibration_id=inputs.calibration_id,
        parameters=parameters_as_lists(result.parameters), initial=parameters_as_lists(inputs.initial),
        settings={**asdict(settings), "targets": [t.name for t in targets]},
        history=history, loss=result.final_loss, iterations=settings.iterations, seconds=fit_seconds,
        variant=result.variant, plot=str(plot),
    )  # fmt: skip
    fit_id = workspace.fits.add(record, evaluations)
    return {
        "session": session_name,
        "material": material,
        "fit_id": fit_id,
        "parameters": record.parameters,
        "initial": record.initial,
        "loss": record.loss,
        "iterations": settings.iterations,
        "seconds": fit_seconds,
        "calibration_id": record.calibration_id,
        "plot": str(plot),
        "mean_loss": {split: _mean([s["loss"] for s in shots if s["split"] == split]) for split in SPLITS},
        "shots": shots,
    }


@dataclass(frozen=True)
class _FitInputs:
    """What a fit of one material reads from the workspace and the manifest."""

    rows: list  # every sample shot of the material (`ShotImage`s)
    fit_rows: list  # those with split = "fit"
    calibration_id: int | None
    matrix: np.ndarray | None
    initial: dict  # the parameters the fit starts from: the preset's, overridden by the manifest
    fabric: object  # what `render` takes as `fabric`


def _fit_inputs(workspace: Workspace, session_name: str, material: str, uncalibrated: bool) -> _FitInputs:
    """The material's shots, colour matrix, starting parameters and fabric; FitJobError says what is missing."""
    manifest = workspace.images.newest_manifest(session_name)
    if manifest is None:
        known = ", ".join(workspace.images.sessions()) or "none yet"
        raise FitJobError(f"no session {session_name!r} in {workspace.root} (sessions: {known}); run swatchlab ingest")
    session = parse_session(manifest.text.encode(), manifest.root)
    if material not in session.materials:
        raise FitJobError(f"session {session_name!r} has no material {material!r} (materials: "
                          f"{', '.join(session.materials) or 'none'})")  # fmt: skip
    spec = session.materials[material]
    if spec.scanned:
        raise FitJobError(f"material {material!r} is a scanned grid: the fit renders the fiber model, which needs "
                          "fiber curves (give a preset or a traced geometry file to fit it)")  # fmt: skip
    rows = [r for r in workspace.images.of_session(session_name) if r.role == "sample" and r.material == material]
    fit_rows = [r for r in rows if r.split == "fit"]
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
    return _FitInputs(rows, fit_rows, calibration_id, matrix, initial, fabric_of(spec, session.root))


def _fit_targets(fit_rows: list, photos: dict, max_width: int) -> list:
    """The fit's targets: each fit shot's calibrated photograph, box-averaged to at most `max_width` pixels."""
    from fit.targets import FitTarget

    targets = []
    for row in fit_rows:
        image, usable = photos[row.image_id]
        if not usable.any():
            raise FitJobError(f"shot {row.file}: no usable pixel (the sample is out of view or all clipped)")
        target = FitTarget(row.configuration, image, usable.astype(np.float64), name=row.file)
        small = target.box_averaged(max(1, math.ceil(row.width / max_width)))
        if not (small.weight > 0).any():
            raise FitJobError(f"shot {row.file}: no block of usable pixels at --max-width {max_width}")
        targets.append(small)
    return targets


def _evaluate(workspace: Workspace, inputs: _FitInputs, photos: dict, parameters: dict, settings: FitSettings,
              on_evaluation: Callable[[dict], None] | None) -> tuple[list, list[dict]]:  # fmt: skip
    """(evaluation records, summary per shot): every shot of the material rendered with the fitted
    `parameters` at its photograph's resolution (`settings.render_settings`), its objects stored, its
    errors measured. Shots under one camera share a scene through a `SceneCache` of this call's."""
    from render_backend.render import render
    from render_backend.scene_cache import SceneCache

    render_settings = settings.render_settings
    scenes = SceneCache()
    evaluations, shots = [], []
    for row in inputs.rows:
        image, usable = photos[row.image_id]
        rendered = render(row.configuration, "fiber", parameters, render_settings, resolution=(row.width, row.height),
                          fabric=inputs.fabric, scenes=scenes)  # fmt: skip
        loss, rmse, pixels = image_errors(rendered, image, usable)
        sha, size = workspace.objects.put({"RGB": rendered.image})
        record = render_record(row, rendered, sha, size, seed=render_settings.seed)  # fit_id: set when stored
        evaluations.append(EvaluationRecord(render=record, split=row.split, loss=loss, rmse=rmse, pixels=pixels))
        shot = {"file": row.file, "split": row.split, "loss": loss, "rmse": rmse, "pixels": pixels,
                "render": sha, "seconds": rendered.seconds}  # fmt: skip
        shots.append(shot)
        if on_evaluation:
            on_evaluation(shot)
    return evaluations, shots


def _history(result) -> dict:
    """A fit's loss and parameter history as the catalogue and the plot keep it."""
    from fit.parameters import SLOTS, slot_label, to_vector

    return {
        "labels": [slot_label(slot) for slot in SLOTS],
        "losses": result.losses,
        "seconds": [step.seconds for step in result.steps],
        # trajectory[i]: the parameters (rescaled units) at which losses[i] was measured
        "trajectory": [to_vector(step.parameters, "rescaled").tolist() for step in result.steps],
        "final": to_vector(result.parameters, "rescaled").tolist(),
    }


def _mean(values: list[float]) -> float | None:
    values = [v for v in values if math.isfinite(v)]
    return float(np.mean(values)) if values else None


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)[:40]
