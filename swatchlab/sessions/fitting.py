"""`swatchlab fit`: fit each appearance model to a material's `fit` shots, evaluate on all its shots, catalogue each.

The photographs are the session's calibrated ones (the newest calibration's
matrix applied) on the sample region, clipped pixels excluded. The fit runs at
a reduced resolution (`FitSettings.max_width`, a measured dial: the gradient
needs far fewer pixels than the gallery) on box-averaged photographs; the evaluation
renders every shot of the material at the photograph's own resolution with
the fitted parameters, so that fit and held-out errors can be read apart; both
losses are the fit's objective (`fit.target_loss`, the yarn-scale one unless
`FitSettings.loss` says otherwise), in the same units. Each model's fit, its
evaluation renders and their errors are stored in one transaction.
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
from configuration.vocabulary import MODEL_NAMES, SPLITS
from fit.fitting import FitSettings
from ingest import parse_session
from swatchlab.jobs import RenderJob
from swatchlab.sessions.comparison import yarn_spacing_m
from swatchlab.sessions.photos import calibrated_photo, session_matrix
from swatchlab.sessions.rendering import RenderJobError, fabric_of, material_parameters, render_object, render_record


class FitJobError(ValueError):
    """The material cannot be fitted as asked; the message says why and what to do."""


def image_errors(rendered, photo: np.ndarray, usable: np.ndarray, loss) -> tuple[float, float, int]:
    """(loss as the fit defines it, RMSE, pixels) of a `RenderResult` against a photograph on the usable
    pixels. The loss is `loss` (the photograph's `TargetLoss`; None: NaN) of the render's two independent
    halves, so the render's own noise is left out; the RMSE is the plain one of the averaged image, noise included."""
    weight = usable.astype(np.float64)[..., None]
    pixels = int(usable.sum())
    if pixels == 0:
        return math.nan, math.nan, 0
    squared = float((weight * (rendered.image - photo) ** 2).sum()) / (3 * pixels)
    value = math.nan if loss is None else loss.value(rendered.halves[0], rendered.halves[1])
    return value, math.sqrt(squared), pixels


def fit_material(
    workspace: Workspace,
    session_name: str,
    material: str,
    settings: FitSettings,
    *,
    models: tuple[str, ...] = MODEL_NAMES,
    uncalibrated: bool = False,
    on_model: Callable[[str], None] | None = None,
    on_step: Callable | None = None,
    on_evaluation: Callable[[dict], None] | None = None,
) -> dict:
    """Fit each of `models` to `material` as `settings` says, evaluate each on all its shots, store each as its
    own fit (one transaction per model); returns {"session", "material", "fits": [one summary per model,
    JSON-ready]}. `uncalibrated`: the photographs as they are (already in render RGB), no colour matrix.
    `on_model(model)` hears when each model's fit begins."""
    unknown = [m for m in models if m not in MODEL_NAMES]
    if unknown or not models:
        raise FitJobError(f"model {', '.join(unknown) or 'none'}: expected one or more of {', '.join(MODEL_NAMES)}")
    inputs = _fit_inputs(workspace, session_name, material, uncalibrated)
    photos = {row.image_id: calibrated_photo(workspace, row, inputs.matrix) for row in inputs.rows}
    targets = _fit_targets(inputs, photos, settings.max_width)
    fits = []
    for model in models:
        if on_model:
            on_model(model)
        fits.append(_fit_model(workspace, session_name, material, model, settings, inputs, photos, targets,
                               on_step, on_evaluation))  # fmt: skip
    return {"session": session_name, "material": material, "fits": fits}


def _fit_model(workspace: Workspace, session_name: str, material: str, model: str, settings: FitSettings,
               inputs, photos: dict, targets: list, on_step, on_evaluation) -> dict:  # fmt: skip
    """Fit, evaluate and store one model; its JSON-ready summary."""
    from fit.fitting import fit
    from fit.report import write_fit_png

    started = time.perf_counter()
    result = fit(targets, inputs.fabric, inputs.initial, settings, model=model, on_step=on_step)
    fit_seconds = time.perf_counter() - started
    evaluations, shots = _evaluate(workspace, inputs, photos, model, result.parameters, settings, on_evaluation)
    plot = (workspace.root / "reports" /
            f"fit-{_safe(session_name)}-{_safe(material)}-{model}-{uuid.uuid4().hex[:8]}.png")  # fmt: skip
    history = _history(result)
    write_fit_png(plot, history, title=f"{session_name} / {material}, {model}: {settings.parameterisation} fit, "
                                       f"{settings.iterations} iterations")  # fmt: skip
    record = FitRecord(
        session=session_name, material=material, model=model,
        calibration_id=inputs.calibration_id,
        parameters=parameters_as_lists(result.parameters), initial=parameters_as_lists(result.initial),
        settings={**asdict(settings), "targets": [t.name for t in targets]},
        history=history, loss=result.final_loss, iterations=settings.iterations, seconds=fit_seconds,
        variant=result.variant, plot=str(plot),
    )  # fmt: skip
    fit_id = workspace.fits.add(record, evaluations)
    fitted = [u.name for u in result.space.unknowns]
    return {
        "model": model,
        "fit_id": fit_id,
        "parameters": record.parameters,
        "initial": record.initial,
        "fitted": fitted,
        "at_bound": result.at_bound,
        "weak": {label: list(v) for label, v in result.weak.items()},
        "warnings": result.warnings(),
        "loss": record.loss,
        "loss_kind": settings.loss,
        "iterations": settings.iterations,
        "seconds": fit_seconds,
        "calibration_id": record.calibration_id,
        "plot": str(plot),
        "mean_loss": {split: _mean([s["loss"] for s in shots if s["split"] == split]) for split in SPLITS},
        "shots": shots,
    }


def fit_report_lines(report: dict) -> list[str]:
    """The printed form of `fit_material`'s report: per model, its parameters (those at a bound said so), the
    per-shot evaluation losses, the optimiser's final loss in the same units, and what the gap means."""
    lines = []
    for summary in report["fits"]:
        model = summary["model"]
        lines.append(f"{model}: fitted {', '.join(summary['fitted'])}")
        for name in summary["fitted"]:
            value, start = summary["parameters"][name], summary["initial"][name]
            note = _bound_note(name, summary["at_bound"])
            lines.append(f"  {name:13s} {_shown(start)} -> {_shown(value)}{note}")
        lines.append(f"  {'shot':24s} {'split':8s} {'loss':>9s} {'rmse':>9s}")
        for shot in summary["shots"]:
            lines.append(f"  {shot['file'][:24]:24s} {shot['split']:8s} {shot['loss']:9.4g} {shot['rmse']:9.4g}")
        means = {k: "none" if v is None else f"{v:.4g}" for k, v in summary["mean_loss"].items()}
        lines.append(f"  fit {summary['fit_id']}: optimiser's final loss {summary['loss']:.4g} ({summary['loss_kind']}"
                     f" loss, squared relative error, at the fit's resolution) after {summary['iterations']} steps "
                     f"({summary['seconds']:.1f} s); evaluation mean loss: fit shots {means['fit']}, held-out "
                     f"{means['holdout']}")  # fmt: skip
        lines.append(
            "  (fit shots chose the parameters, held-out shots did not: a held-out loss well above the fit"
            " shots' means the fit does not carry over to other lights and views)"
        )
        lines.extend(f"  warning: {warning}" for warning in summary["warnings"])
        lines.append(f"  plot: {summary['plot']}")
    return lines


def _bound_note(name: str, at_bound: dict[str, str]) -> str:
    """' (at its lower bound)' for a scalar, ' (g at its lower bound)' per channel of an RGB one, or ''."""
    if name in at_bound:
        return f" (at its {at_bound[name]} bound)"
    channels = [f"{label[len(name) + 1]} at its {side} bound" for label, side in at_bound.items()
                if label.startswith(f"{name}[")]  # fmt: skip
    return f" ({', '.join(channels)})" if channels else ""


def _shown(value) -> str:
    return ", ".join(f"{v:.4g}" for v in value) if isinstance(value, list | tuple) else f"{value:.4g}"


@dataclass(frozen=True)
class _FitInputs:
    """What a fit of one material reads from the workspace and the manifest."""

    rows: list  # every sample shot of the material (`ShotImage`s)
    fit_rows: list  # those with split = "fit"
    calibration_id: int | None
    matrix: np.ndarray | None
    initial: dict  # the parameters the fit starts from: the preset's, overridden by the manifest
    fabric: object  # what `render` takes as `fabric`
    yarn_spacing_m: float  # the yarn-scale loss's period (`sessions.comparison.yarn_spacing_m`)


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
        raise FitJobError(f"material {material!r} is a scanned grid: a fit builds every model's scenes from fiber "
                          "curves (give a preset or a traced geometry file to fit it)")  # fmt: skip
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
    return _FitInputs(rows, fit_rows, calibration_id, matrix, initial, fabric_of(spec, session.root),
                      yarn_spacing_m(spec.preset))  # fmt: skip


def _photo_target(row, photos: dict, yarn_spacing: float):
    """A shot's calibrated photograph as a `FitTarget` at its own resolution."""
    from fit.targets import FitTarget

    image, usable = photos[row.image_id]
    if not usable.any():
        raise FitJobError(f"shot {row.file}: no usable pixel (the sample is out of view or all clipped)")
    return FitTarget(row.configuration, image, usable.astype(np.float64), name=row.file,
                     yarn_period_px=row.configuration.yarn_period_px(row.width, yarn_spacing))  # fmt: skip


def _fit_targets(inputs: _FitInputs, photos: dict, max_width: int) -> list:
    """The fit's targets: each fit shot's calibrated photograph, box-averaged to at most `max_width` pixels."""
    targets = []
    for row in inputs.fit_rows:
        target = _photo_target(row, photos, inputs.yarn_spacing_m)
        small = target.box_averaged(max(1, math.ceil(row.width / max_width)))
        if not (small.weight > 0).any():
            raise FitJobError(f"shot {row.file}: no block of usable pixels at --max-width {max_width}")
        targets.append(small)
    return targets


def _evaluate(workspace: Workspace, inputs: _FitInputs, photos: dict, model: str, parameters: dict,
              settings: FitSettings, on_evaluation: Callable[[dict], None] | None) -> tuple[list, list[dict]]:  # fmt: skip
    """(evaluation records, summary per shot): every shot of the material rendered by `model` with the fitted
    `parameters` at its photograph's resolution (`settings.render_settings`), its objects stored, its
    errors measured. Shots under one camera share a scene through a `SceneCache` of this call's. Each render is
    catalogued under its job's key, so `swatchlab render` at the same quality and seed finds it `unchanged`
    instead of rendering it again."""
    from render_backend.render import render
    from render_backend.scene_cache import SceneCache

    render_settings = settings.render_settings
    scenes = SceneCache()
    evaluations, shots = [], []
    for row in inputs.rows:
        image, usable = photos[row.image_id]
        rendered = render(row.configuration, model, parameters, render_settings, resolution=(row.width, row.height),
                          fabric=inputs.fabric, scenes=scenes)  # fmt: skip
        loss, rmse, pixels = image_errors(rendered, image, usable, _shot_objective(row, photos, inputs, settings))
        sha, size = workspace.objects.put(render_object(rendered))
        job = RenderJob(configuration=row.configuration, model=model, parameters=parameters, settings=render_settings,
                        resolution=(row.width, row.height), fabric=inputs.fabric, label=row.file)  # fmt: skip
        # fit_id: set when stored
        record = render_record(row, rendered, sha, size, seed=render_settings.seed, job_key=job.key())
        evaluations.append(EvaluationRecord(render=record, split=row.split, loss=loss, rmse=rmse, pixels=pixels))
        shot = {"file": row.file, "model": model, "split": row.split, "loss": loss, "rmse": rmse, "pixels": pixels,
                "render": sha, "seconds": rendered.seconds}  # fmt: skip
        shots.append(shot)
        if on_evaluation:
            on_evaluation(shot)
    return evaluations, shots


def _shot_objective(row, photos: dict, inputs: _FitInputs, settings: FitSettings):
    """The fit's objective on a shot's photograph at its own resolution, or None where it has none (no usable
    or only black pixels: its loss is then NaN, as its other errors are)."""
    try:
        return _photo_target(row, photos, inputs.yarn_spacing_m).loss(settings.loss)
    except ValueError:  # FitJobError included
        return None


def _history(result) -> dict:
    """A fit's loss and parameter history as the catalogue and the plot keep it."""
    from fit.parameters import to_vector

    space = result.space
    return {
        "labels": [space.slot_label(slot) for slot in space.slots],
        "losses": [loss if math.isfinite(loss) else None for loss in result.losses],  # None: not measured
        "seconds": [step.seconds for step in result.steps],
        # trajectory[i]: the parameters (rescaled units) at which losses[i] was measured
        "trajectory": [to_vector(step.parameters, "rescaled", space).tolist() for step in result.steps],
        "final": to_vector(result.parameters, "rescaled", space).tolist(),
        "unrounded": to_vector(result.unrounded, "rescaled", space).tolist(),
        "at_bound": result.at_bound,  # slot label -> "lower" | "upper"
        "weak": {label: list(v) for label, v in result.weak.items()},  # label -> [mean gradient, standard error]
        "warnings": result.warnings(),
    }


def _mean(values: list[float]) -> float | None:
    values = [v for v in values if math.isfinite(v)]
    return float(np.mean(values)) if values else None


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)[:40]
