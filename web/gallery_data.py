"""What the gallery shows, as plain dicts read from a workspace: the same data feeds the pages and the JSON API."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from catalog import ShotImage, StoredCalibration, StoredComparison, StoredFit, Workspace
from catalog.refinement_status import read_status
from configuration import FIBER_PARAMETER_DOMAIN
from configuration.vocabulary import METRIC_NAMES, METRICS, MODEL_NAMES, SPLITS
from web.images import auto_exposure_ev, rgb_of

PAGE_SIZE = 48
# The metrics as the pages head their columns: label, which way is better, meaning (the vocabulary's), by name.
METRIC_INFO = {name: {"label": m.label, "lower_is_better": m.lower_is_better, "meaning": m.meaning}
               for name, m in METRICS.items()}  # fmt: skip


class NotFound(LookupError):
    """A session, material or shot the workspace does not have."""


def _model_order(model: str) -> tuple:
    """The vocabulary's order of the models (Khungurn et al. 2015's), others after them by name."""
    return (MODEL_NAMES.index(model) if model in MODEL_NAMES else len(MODEL_NAMES), model)


def _models(names) -> list[str]:
    return sorted(set(names), key=_model_order)


def sessions(workspace: Workspace) -> list[dict]:
    rows = []
    for name in workspace.images.sessions():
        images = workspace.images.of_session(name)
        calibration = workspace.calibrations.newest(name)
        rows.append({
            "name": name,
            "samples": sum(r.role == "sample" for r in images),
            "materials": len({r.material for r in images if r.role == "sample"}),
            "calibration_delta_e": calibration.mean_delta_e if calibration else None,
        })  # fmt: skip
    return rows


def _session_rows(workspace: Workspace, session: str) -> tuple[list[ShotImage], dict[int, dict[str, StoredComparison]]]:
    """The session's sample shots, and their newest comparisons by shot id, then model."""
    if session not in workspace.images.sessions():
        raise NotFound(f"no session {session!r}")
    samples = [r for r in workspace.images.of_session(session) if r.role == "sample"]
    comparisons: dict[int, dict[str, StoredComparison]] = {}
    for comparison in workspace.comparisons.of_session(session):
        comparisons.setdefault(comparison.shot_id, {})[comparison.model] = comparison
    return samples, comparisons


def _photo_of(row: ShotImage, by_model: dict[str, StoredComparison]) -> tuple[str, bool]:
    """(object, calibrated) of the photograph a shot is shown by, in the viewer and in every thumbnail alike:
    the calibrated photograph its comparisons stored (the session's matrix applied), else the ingested image."""
    if by_model:
        return next(iter(by_model.values())).photo_sha256, True
    return row.object_sha256, False


def materials(workspace: Workspace, session: str) -> dict:
    """Per material: shots, and per model the mean of each metric over fit and over held-out shots."""
    samples, comparisons = _session_rows(workspace, session)
    models = _models(m for by_model in comparisons.values() for m in by_model)
    means = {(m.material, m.model, m.split): m.means for m in workspace.comparisons.means_of_session(session)}
    none = dict.fromkeys(METRIC_NAMES)
    result = []
    for material in sorted({r.material for r in samples}):
        shots = [r for r in samples if r.material == material]
        errors = {model: {split: dict(means.get((material, model, split), none)) for split in SPLITS}
                  for model in models}  # fmt: skip
        fit = workspace.fits.newest(session, material)
        result.append({
            "name": material,
            "shots": len(shots),
            "fit_shots": sum(r.split == "fit" for r in shots),
            "holdout_shots": sum(r.split == "holdout" for r in shots),
            "thumbnail": _photo_of(shots[0], comparisons.get(shots[0].shot_id, {}))[0] if shots else None,
            "errors": errors,
            "fits": [{"id": f.id, "model": f.model, "loss": f.loss, "iterations": f.iterations}
                     for f in _newest_fits(workspace, session, material)],
            "fit": None if fit is None else {
                "id": fit.id, "loss": fit.loss, "iterations": fit.iterations,
                "parameters": fit.parameters, "created_at": fit.created_at,
            },
        })  # fmt: skip
    return {"session": session, "models": models, "metrics": list(METRIC_NAMES), "metric_info": METRIC_INFO,
            "materials": result, "refinement": refinement(workspace, session)}  # fmt: skip


def refinement(workspace: Workspace, session: str) -> dict | None:
    """The session's background refinement (`catalog.refinement_status`, written by `swatchlab demo` while it
    serves), as the pages say it: its state, target noise, the models done and the one at work; None when no
    refinement was started."""
    status = read_status(workspace.root, session)
    if status is None or status.get("state") not in ("running", "finished", "stopped", "failed"):
        return None
    done = [m for m in status.get("done", []) if isinstance(m, str)]
    pending = [m for m in status.get("models", []) if isinstance(m, str) and m not in done]
    return {"state": status["state"], "target_noise": status.get("target_noise"),
            "max_seconds": status.get("max_seconds"), "second_pass_seconds": status.get("second_pass_seconds"),
            "done": done, "pending": pending, "refined": list(dict.fromkeys(m.removesuffix(" again") for m in done)),
            "current": status.get("current"), "step": status.get("step"), "failed": status.get("failed")}  # fmt: skip


def lighting(configuration) -> dict | None:
    """A shot's light and camera as a card shows them: elevations over the sample's plane (degrees, rounded;
    negative: the light under the sample) and whether it is back-lit (the photograph shows transmitted light).

    >>> from configuration import Camera, Light, Spectrum
    >>> from configuration import Configuration
    >>> shot = Configuration(camera=Camera((0, -1, 1), (0, 0, 0), (0, 0, 1), 5.0),
    ...                      light=Light((1, 0, -1), Spectrum("d65"), 1.0))
    >>> lighting(shot)
    {'light_deg': -45, 'camera_deg': 45, 'back_lit': True}
    """
    if configuration is None or configuration.light is None:
        return None

    def elevation(point) -> int:
        x, y, z = point
        return round(math.degrees(math.atan2(z, math.hypot(x, y))))

    return {"light_deg": elevation(configuration.light.position), "camera_deg": elevation(configuration.camera.position),
            "back_lit": configuration.back_lit}  # fmt: skip


def configurations(workspace: Workspace, session: str, material: str, *, sort: str = "shot", model: str | None = None,
                   descending: bool = False, split: str | None = None, page: int = 1) -> dict:  # fmt: skip
    """One material's shots with each model's metrics: sorted (by shot order or a metric of one model),
    filtered by split, one page of PAGE_SIZE."""
    samples, comparisons = _session_rows(workspace, session)
    shots = [r for r in samples if r.material == material]
    if not shots:
        raise NotFound(f"no material {material!r} in session {session!r}")
    if sort not in ("shot", *METRIC_NAMES):
        raise ValueError(f"sort {sort!r}: expected shot or one of {', '.join(METRIC_NAMES)}")
    if split not in (None, "", *SPLITS):
        raise ValueError(f"split {split!r}: expected fit or holdout")
    models = _models(m for r in shots for m in comparisons.get(r.shot_id, {}))
    model = model or (models[0] if models else None)
    items = []
    for row in shots:
        if split and row.split != split:
            continue
        by_model = comparisons.get(row.shot_id, {})
        photo, calibrated = _photo_of(row, by_model)
        items.append({
            "shot_id": row.shot_id, "file": row.file, "split": row.split, "index": row.shot_index,
            "photo": photo, "calibrated": calibrated, "width": row.width, "height": row.height,
            "metrics": {m: by_model[m].metrics for m in by_model}, "lighting": lighting(row.configuration),
        })  # fmt: skip
    if sort != "shot":
        missing = math.inf if (not METRICS[sort].lower_is_better) == descending else -math.inf

        def key(item):
            value = item["metrics"].get(model, {}).get(sort)
            return missing if value is None else value

        items.sort(key=key, reverse=descending)
    pages = max(1, math.ceil(len(items) / PAGE_SIZE))
    page = min(max(1, page), pages)
    return {
        "session": session, "material": material, "models": models, "sort": sort, "model": model,
        "descending": descending, "split": split or None, "page": page, "pages": pages, "total": len(items),
        "items": items[(page - 1) * PAGE_SIZE : page * PAGE_SIZE], "metrics": list(METRIC_NAMES),
        "metric_info": METRIC_INFO, "fits": [_fit_summary(workspace, fit) for fit in _newest_fits(workspace, session,
                                                                                                 material)],
        "refinement": refinement(workspace, session),
    }  # fmt: skip


def _newest_fits(workspace: Workspace, session: str, material: str) -> list[StoredFit]:
    """The newest fit of each model of the material, in the models' order."""
    return sorted(workspace.fits.newest_of_each_model(session, material), key=lambda fit: _model_order(fit.model))


# A render whose relative noise per value is above this is more Monte Carlo noise than texture: the viewer says so
# (the demo's 16 spp renders: fiber 0.6-2.2, microflake 0.3-2.2; its weave is visible at 1:1 below about 0.5).
SPECKLE_NOISE = 0.5
# A render's weave period (`compare.texture.weave_period`) more than this share off the photograph's is marked: it
# does not show the weave at its period. The spectrum's rings are 1 / N wide (N the usable window's shorter side,
# 60 in the demo), so at cotton's 7.5 px one ring off is 11 to 14 %; 20 % allows that and no more.
PERIOD_TOLERANCE = 0.2
BOUND_TOLERANCE = 1e-3  # a fitted value within this share of its domain's width of an end "ended at the bound"


def _at_bound(value: float, low: float, high: float) -> str | None:
    """"lower" or "upper" when `value` ended at that end of [low, high] (BOUND_TOLERANCE), else None."""
    margin = BOUND_TOLERANCE * (high - low)
    return "lower" if value <= low + margin else "upper" if value >= high - margin else None


def _slot(label: str) -> tuple[str, int]:
    """A fit's slot label ("c_r[g]", "beta_r_deg") as (parameter, channel)."""
    name, _, channel = label.partition("[")
    return name, "rgb".index(channel[0]) if channel else 0


def _fit_parameters(parameters: dict, history: dict) -> list[dict]:
    """A fit's parameters for the page: each value (RGB as three), its domain where the vocabulary has one
    (FIBER_PARAMETER_DOMAIN), whether the fit moved it (the history's slot `labels`; a fit that stored none moved
    them all), and per value the bound it ended at: the fit's own `at_bound` when it stored one, else measured
    here against the domain."""
    fitted = {_slot(label)[0] for label in history.get("labels", [])} or set(parameters)
    stored = {_slot(label): side for label, side in history["at_bound"].items()} if "at_bound" in history else None
    order = list(FIBER_PARAMETER_DOMAIN)
    rows = []
    for name, value in sorted(parameters.items(), key=lambda item: (order.index(item[0]) if item[0] in order
                                                                     else len(order), item[0])):  # fmt: skip
        values = [float(v) for v in value] if isinstance(value, list | tuple) else [float(value)]
        low, high, _ = FIBER_PARAMETER_DOMAIN.get(name, (None, None, False))
        if name not in fitted:
            bounds = [None] * len(values)
        elif stored is not None:
            bounds = [stored.get((name, channel)) for channel in range(len(values))]
        else:
            bounds = [None if low is None else _at_bound(v, low, high) for v in values]
        rows.append({"name": name, "numbers": values, "low": low, "high": high, "fitted": name in fitted,
                     "at_bound": bounds})  # fmt: skip
    return rows


def _fit_summary(workspace: Workspace, fit: StoredFit) -> dict:
    """One model's newest fit of a material: its parameters (bounds noted) and its errors on fit and held-out
    shots (the mean over its per-shot evaluations)."""
    evaluations = workspace.fits.evaluations(fit.id)
    errors = {}
    for split in SPLITS:
        chosen = [e for e in evaluations if e.split == split]
        errors[split] = {"shots": len(chosen),
                         "loss": float(np.mean([e.loss for e in chosen])) if chosen else None,
                         "rmse": float(np.mean([e.rmse for e in chosen])) if chosen else None}  # fmt: skip
    return {"id": fit.id, "model": fit.model, "created_at": fit.created_at, "iterations": fit.iterations,
            "loss": fit.loss, "parameters": _fit_parameters(fit.parameters, fit.history), "errors": errors,
            "warnings": list(fit.history.get("warnings", []))}  # fmt: skip


def _off_period(comparison: StoredComparison) -> bool:
    """Whether the render's weave period is more than `PERIOD_TOLERANCE` off the photograph's (False where either
    is unknown)."""
    photo, render = comparison.photo_period_px, comparison.render_period_px
    return bool(photo and render and abs(render / photo - 1) > PERIOD_TOLERANCE)


def shot(workspace: Workspace, session: str, shot_id: int) -> dict:
    """One configuration: the calibrated photograph and each model's render, error images and metrics."""
    samples, comparisons = _session_rows(workspace, session)
    row = next((r for r in samples if r.shot_id == shot_id), None)
    if row is None:
        raise NotFound(f"no sample shot {shot_id} in session {session!r}")
    by_model = comparisons.get(shot_id, {})
    panes = []
    photo, calibrated = _photo_of(row, by_model)
    panes.append({"key": "photo", "label": "photograph" + ("" if calibrated else " (uncalibrated)"), "object": photo})
    for model in _models(by_model):
        c = by_model[model]
        panes.append({
            "key": model, "label": model, "object": c.render_sha256,
            "diffs": {"relative": c.relative_sha256, "false_colour": c.false_colour_sha256, "flip": c.flip_sha256},
            "metrics": c.metrics,
            "render": {"quality": c.quality, "spp": c.spp, "noise": c.render_noise, "fit_id": c.fit_id,
                       "speckle": c.render_noise > SPECKLE_NOISE, "aligned": c.aligned,
                       "shift": [c.shift_y, c.shift_x], "pixels": c.pixels, "yarn_scale_px": c.yarn_scale_px,
                       "period_px": c.render_period_px, "off_period": _off_period(c)},
        })  # fmt: skip
    image = workspace.images.get(row.image_id)
    directions = [c.weave_direction_deg for c in by_model.values()]  # the photograph's: every model's the same
    return {
        "session": session, "shot_id": shot_id, "file": row.file, "material": row.material,
        "split": row.split, "width": row.width, "height": row.height,
        "configuration": row.configuration.to_dict(), "panes": panes, "metrics": list(METRIC_NAMES),
        "metric_info": METRIC_INFO, "auto_ev": auto_exposure_ev(rgb_of(workspace.objects.get(photo))),
        "speckle_noise": SPECKLE_NOISE, "refinement": refinement(workspace, session),
        "photo_period_px": next((c.photo_period_px for c in by_model.values() if c.photo_period_px), None),
        "weave_direction_deg": next((d for d in directions if d is not None), None),
        "period_tolerance": PERIOD_TOLERANCE,
        "exposure": {"iso": image.iso, "exposure_s": image.exposure_s, "f_number": image.f_number,
                     "scale": image.scale, "clipped_fraction": image.clipped_fraction},
        "processing": processing(image.recipe),
    }  # fmt: skip


def processing(recipe: dict) -> dict:
    """What ingest did to a photograph beyond decoding it, from its image's recipe (`ingest.pipeline`): the dark
    frame subtracted (or none), the flat field it was divided by, the other exposures of its bracket merged
    into it (file and shutter time, each), and the lens intrinsics it was undistorted through (None for each
    step not taken)."""
    flat = recipe.get("flat") or None
    lens = recipe.get("undistortion") or None
    lens_keys = ("fx", "cx", "cy", "width_px", "height_px", "k1", "k2", "p1", "p2", "k3")
    bracket = [{"file": member.get("file"), "exposure_s": (member.get("exposure") or {}).get("exposure_s")}
               for member in recipe.get("bracket") or []]  # fmt: skip
    return {
        "dark": recipe.get("dark_raw_sha256") is not None,
        "flat": flat.get("file") if isinstance(flat, dict) else None,
        "bracket": bracket,
        "undistortion": {key: lens.get(key) for key in lens_keys} if isinstance(lens, dict) else None,
    }


# -- the calibration page -------------------------------------------------------------------------

WORST_PATCHES = 3  # how many of the highest-ΔE00 patches the page marks
_REPORT_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*\.png")
_DETECTIONS = {"mcc": "OpenCV's MCC detector", "corners_px": "the manifest's chart.corners_px (placed by hand)"}


def calibration_record(workspace: Workspace, session: str, calibration_id: int | None = None) -> StoredCalibration:
    """The session's calibration `calibration_id` (None: its newest, the one applied); NotFound otherwise."""
    if session not in workspace.images.sessions():
        raise NotFound(f"no session {session!r}")
    if calibration_id is None:
        stored = workspace.calibrations.newest(session)
    else:
        stored = workspace.calibrations.get(calibration_id)
        if stored is not None and all(r.shot_id != stored.shot_id for r in workspace.images.of_session(session)):
            stored = None
    if stored is None:
        what = "no calibration" if calibration_id is None else f"no calibration {calibration_id}"
        raise NotFound(f"session {session!r} has {what}")
    return stored


def calibration_report_file(workspace: Workspace, report: dict) -> Path | None:
    """The report PNG the calibration names, if it is a regular file (no symlink) directly inside the
    workspace's reports/; else None. A workspace moved since keeps its reports: the name is looked up in
    the current reports/ when the catalogue's path was a reports/ folder's."""
    named = report.get("report_png")
    if not isinstance(named, str) or not named:
        return None
    path = Path(named)
    reports = workspace.root / "reports"
    if not _REPORT_NAME.fullmatch(path.name) or reports.is_symlink() or not reports.is_dir():
        return None
    folder = reports.resolve()
    candidates = [path] if path.is_absolute() else [workspace.root / path]
    if path.parent.name == "reports":
        candidates.append(reports / path.name)
    for candidate in candidates:
        if not candidate.is_symlink() and candidate.is_file() and candidate.resolve().parent == folder:
            return candidate
    return None


def _display_hex(rgb, scale: float) -> str | None:
    """Linear Rec.709 `rgb` over `scale` as an sRGB hex colour (clipped), or None."""
    if rgb is None or not scale > 0:
        return None
    v = np.clip(np.asarray(rgb, dtype=float) / scale, 0.0, 1.0)
    encoded = np.where(v <= 0.0031308, 12.92 * v, 1.055 * np.power(v, 1 / 2.4) - 0.055)
    return "#" + "".join(f"{round(float(c) * 255):02x}" for c in encoded)


def display_white(report: dict) -> float | None:
    """The linear render RGB the page shows as white, as the report PNG does: the rendered anchor's brightest
    channel over 0.95; None when the report has no patch colours (an older calibration)."""
    patches = report.get("patches", [])
    anchor = report.get("anchor_index")
    anchor_rgb = patches[anchor].get("rendered_rgb") if isinstance(anchor, int) and 0 <= anchor < len(patches) else None
    return 1.05 * max(anchor_rgb) if anchor_rgb and max(anchor_rgb) > 0 else None


def _swatches(report: dict) -> list[dict]:
    """Per patch, for the page: the calibrated photo's and the render's display colours (`display_white` as
    white), its ΔE00, and its rank among the WORST_PATCHES highest (None beyond)."""
    patches = report.get("patches", [])
    scale = display_white(report) or 0.0
    ranked = sorted((p for p in patches if p.get("delta_e") is not None), key=lambda p: -p["delta_e"])
    worst = {p["index"]: rank + 1 for rank, p in enumerate(ranked[:WORST_PATCHES])}
    return [{**p, "photo_colour": _display_hex(p.get("calibrated_rgb"), scale),
             "render_colour": _display_hex(p.get("rendered_rgb"), scale), "worst": worst.get(p["index"])}
            for p in patches]  # fmt: skip


def _overlay(report: dict, width: int, height: int) -> dict | None:
    """The detected patch quads as SVG polygons over the chart photograph (its pixel frame), or None."""
    quads = report.get("quads")
    if not quads:
        return None
    size = report.get("image_size") or [width, height]
    by_index = {p["index"]: p for p in _swatches(report)}
    polygons = []
    for index, quad in enumerate(quads):
        patch = by_index.get(index, {})
        kind = "excluded" if patch.get("excluded") else ("worst" if patch.get("worst") else "fitted")
        polygons.append({"index": index, "name": patch.get("name", str(index)), "kind": kind,
                         "delta_e": patch.get("delta_e"), "points": " ".join(f"{x:.1f},{y:.1f}" for x, y in quad),
                         "label_x": sum(x for x, _ in quad) / len(quad), "label_y": sum(y for _, y in quad) / len(quad)})  # fmt: skip
    return {"width": size[0], "height": size[1], "polygons": polygons}


def _geometry_check(report: dict) -> dict | None:
    """The chart's geometry check as the page shows it (`report["geometry"]`, `calib.geometry_check`): RMS and
    max reprojection error in pixels, the threshold and the warning the check stored (set above the threshold),
    and per measured patch its measured and projected centres (pixel corners at integers, as the overlay's
    frame); `measured` False with the reason when the check could not be made; None for a calibration made
    before the check."""
    geometry = report.get("geometry")
    if not isinstance(geometry, dict):
        return None
    if not isinstance(geometry.get("rms_px"), int | float):
        return {"measured": False, "error": geometry.get("error") or "not measured", "warning": None, "marks": []}
    marks = [{"index": p["index"], "name": p.get("name", str(p["index"])), "error_px": p["error_px"],
              "measured": p["detected_px"], "projected": p["projected_px"]}
             for p in geometry.get("patches", []) if p.get("error_px") is not None]  # fmt: skip
    return {"measured": True, "rms_px": geometry["rms_px"], "max_px": geometry["max_px"],
            "threshold_px": geometry.get("threshold_px"), "patches_used": geometry.get("patches_used", len(marks)),
            "warning": geometry.get("warning"), "marks": marks}  # fmt: skip


def calibration(workspace: Workspace, session: str) -> dict:
    """The session's newest calibration: its stored report, and what the page shows of it (the swatches with
    the worst marked, the quads' overlay, the geometry check, the detection in words, whether the report PNG
    can be served)."""
    stored = calibration_record(workspace, session)
    image = workspace.images.get(stored.image_id)
    report = stored.report
    return {
        "session": session, "id": stored.id, "created_at": stored.created_at, "chart_image": image.object_sha256,
        "chart_width": image.width, "chart_height": image.height, "spp": stored.spp, **report,
        "swatches": _swatches(report), "overlay": _overlay(report, image.width, image.height),
        "geometry_check": _geometry_check(report),
        "detection_label": _DETECTIONS.get(report.get("detection"), report.get("detection")),
        "report_available": calibration_report_file(workspace, report) is not None,
    }  # fmt: skip
