"""`swatchlab compare`: each sample shot's newest render of each model against its calibrated photograph.

Metrics and error images come from `compare`; this job feeds them from the
workspace, stores the calibrated photograph and the error images as objects,
and one catalogue row per comparison. A render already compared under the same
calibration (and alignment setting) is reported `unchanged`, not recomputed
(unless that comparison predates the yarn-scale metrics or the weave periods: it is made again, so
an old workspace gains them on its next compare).

The yarn-scale metrics (`compare.texture`) take one yarn period in pixels:
`Configuration.yarn_period_px`, the material's yarn spacing over the camera's
pixel footprint at the sample's centre.
Each comparison is a `jobs.CompareJob` (by object reference), so it runs on
any executor, as renders do; this process alone writes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from catalog import ComparisonRecord, ShotRender, Workspace
from compare.metrics import METRICS_VERSION
from configuration.vocabulary import METRIC_NAMES
from swatchlab.executors import DEFAULT_RETRIES, InProcess, JobFailed
from swatchlab.jobs import CompareJob, run_compare_job
from swatchlab.sessions.photos import session_matrix

# The yarn period of a material with no preset to read it from (traced or scanned geometry alone): 0.3 mm, the
# median of the presets' yarn spacings (0.12 mm silk .. 0.6 mm fleece; cotton's and velvet's).
FALLBACK_YARN_SPACING_M = 0.3e-3


class CompareJobError(ValueError):
    """The session cannot be compared as asked; the message says why and what to do."""


def yarn_spacing_m(preset_name: str | None) -> float:
    """The yarn period of a material, in metres: its preset's weave's yarn spacing
    (`render_backend.geometry.fabric_presets`), the procedural fabric it renders with; for traced or scanned
    geometry, the preset it names for its parameters (the nearest description of its weave there is), and
    `FALLBACK_YARN_SPACING_M` when it names none."""
    from render_backend.geometry.fabric_presets import preset

    return preset(preset_name).weave.yarn_spacing_m if preset_name else FALLBACK_YARN_SPACING_M


def _material_presets(manifest_text: str) -> dict[str, str | None]:
    """Each material's preset name as the session's manifest gives it. Read from the catalogued text (the
    manifest was validated at ingest), not parsed again: that would look for the session's files, and a
    comparison needs none of them."""
    import tomllib

    tables = tomllib.loads(manifest_text).get("materials", {})
    return {name: table.get("preset") for name, table in tables.items() if isinstance(table, dict)}


@dataclass(frozen=True)
class CompareSettings:
    """The dials of a comparison, the one source of their defaults: `align` shifts each render onto its
    photograph by phase correlation first (the shift is recorded); `uncalibrated` takes the photographs
    without a colour matrix (already in render RGB)."""

    align: bool = False
    uncalibrated: bool = False


def compare_session(workspace: Workspace, session_name: str, settings: CompareSettings, *, executor=None,
                    retries: int = DEFAULT_RETRIES, on_progress: Callable[[dict], None] | None = None) -> dict:  # fmt: skip
    """Compare every newest render of the session as `settings` says, on `executor` (in this process when
    None); returns the comparisons (compared, unchanged, or failed with its error) and their aggregates
    (`aggregate`). Only this process writes the catalogue and the store, each comparison as it arrives. A
    second compare of the session meanwhile waits for this one (the workspace's stage lock, one line on
    stderr), then finds its comparisons `unchanged`."""
    with workspace.stage_lock(session_name, "compare"):
        return _compare_locked(workspace, session_name, settings, executor, retries, on_progress)


def _compare_locked(workspace: Workspace, session_name: str, settings: CompareSettings, executor, retries: int,
                    on_progress: Callable[[dict], None] | None) -> dict:  # fmt: skip
    """`compare_session`'s work, under the session's compare lock: planned from what the catalogue holds now."""
    align, uncalibrated = settings.align, settings.uncalibrated
    manifest = workspace.images.newest_manifest(session_name)
    if manifest is None:
        known = ", ".join(workspace.images.sessions()) or "none yet"
        raise CompareJobError(f"no session {session_name!r} in {workspace.root} (sessions: {known})")
    presets = _material_presets(manifest.text)
    try:
        calibration_id, matrix = session_matrix(workspace, session_name, uncalibrated=uncalibrated)
    except ValueError as error:
        raise CompareJobError(str(error)) from None
    renders = workspace.renders.of_session(session_name)
    if not renders:
        raise CompareJobError(
            f"session {session_name!r} has no renders to compare: run swatchlab render {session_name}"
        )
    images = {row.image_id: row for row in workspace.images.of_session(session_name)}
    results: dict[int, dict] = {}
    comparison_ids: list[int] = []

    def finish(index: int, item: ShotRender, status: str, found=None, error: str | None = None) -> None:
        """Report one render's comparison; `found`: its stored comparison or the record just stored (a NaN
        metric reported as None, as the catalogue stores it)."""
        metrics = {name: _as_stored(getattr(found, name)) if found else None for name in METRIC_NAMES}
        results[index] = {"file": item.file, "material": item.material, "split": item.split,
                          "model": item.render.model, "status": status, "render": item.render.object_sha256,
                          "shift": [found.shift_y, found.shift_x] if found else None,
                          "pixels": found.pixels if found else None,
                          "yarn_scale_px": found.yarn_scale_px if found else None, **metrics,
                          "spectrum_noise_removed": found.spectrum_noise_removed if found else None,
                          **{name: _as_stored(getattr(found, name)) if found else None
                             for name in ("photo_period_px", "render_period_px", "weave_direction_deg")}}  # fmt: skip
        if error:
            results[index]["error"] = error
        if on_progress:
            on_progress(results[index])

    pending, jobs = [], []
    for index, item in enumerate(renders):
        found = workspace.comparisons.find(item.render.id, calibration_id, align)
        if found is not None and not _predates_metrics(found):
            comparison_ids.append(found.id)
            finish(index, item, "unchanged", found)
            continue
        image = images[item.render.image_id]
        scale = item.configuration.yarn_period_px(item.render.width, yarn_spacing_m(presets.get(item.material)))
        jobs.append(CompareJob(objects=str(workspace.objects.root), photo=image.object_sha256,
                               clipped=image.mask_sha256, render=item.render.object_sha256,
                               matrix=None if matrix is None else tuple(map(tuple, matrix.tolist())),
                               configuration=item.configuration, align=align, yarn_scale_px=scale,
                               label=item.file))  # fmt: skip
        pending.append(index)
    own = executor is None
    executor = executor or InProcess()
    try:
        for job_index, result in executor.run(run_compare_job, jobs, retries=retries):
            index = pending[job_index]
            item = renders[index]
            if isinstance(result, JobFailed):
                attempts = f"{result.attempts} attempt{'s' if result.attempts != 1 else ''}"
                finish(index, item, "failed", None, f"{result.error} (after {attempts})")
                continue
            objects = {"photo": workspace.objects.put({"RGB": result.photo})}
            objects.update({name: workspace.objects.put({"RGB": image}) for name, image in result.maps.items()})
            record = comparison_record(item, result, calibration_id=calibration_id, align=align)
            comparison_ids.append(workspace.comparisons.add(record, objects))
            finish(index, item, "compared", record)
    finally:
        if own:
            executor.close()
    ordered = [results[index] for index in range(len(renders))]
    return {"session": session_name, "calibration_id": calibration_id, "aligned": align,
            "comparisons": ordered, "aggregates": aggregate(workspace, comparison_ids)}  # fmt: skip


def comparison_record(item: ShotRender, result, *, calibration_id: int | None, align: bool) -> ComparisonRecord:
    """The catalogue record of a `jobs.CompareJobResult` of the render `item`."""
    metrics = result.metrics
    return ComparisonRecord(
        render_id=item.render.id, image_id=item.render.image_id, shot_id=item.render.shot_id,
        calibration_id=calibration_id, model=item.render.model, split=item.split, aligned=align,
        shift_y=result.shift[0], shift_x=result.shift[1], rmse=metrics["rmse"], relative_mse=metrics["relative_mse"],
        relative_epsilon=metrics["relative_epsilon"], ssim=metrics["ssim"], ssim_exposure=metrics["ssim_exposure"],
        flip=metrics["flip"], delta_e=metrics["delta_e_mean_colour"], pixels=metrics["pixels"],
        seconds=result.seconds, yarn_scale_px=metrics["yarn_scale_px"], yarn_scale_error=metrics["yarn_scale_error"],
        histogram_distance=metrics["histogram_distance"], spectrum_distance=metrics["spectrum_distance"],
        spectrum_noise_removed=metrics["spectrum_noise_removed"], photo_period_px=metrics["photo_period_px"],
        render_period_px=metrics["render_period_px"], weave_direction_deg=metrics["weave_direction_deg"],
        metrics_version=metrics["metrics_version"],
    )  # fmt: skip


def _predates_metrics(found) -> bool:
    """Whether a stored comparison was computed by older definitions of the metrics than this code's
    (`compare.metrics.METRICS_VERSION`; none recorded before catalogue schema 11). It is then made again."""
    return (found.metrics_version or 0) < METRICS_VERSION


def _as_stored(value):
    """A metric as the catalogue keeps it: NaN (undefined) is NULL, None."""
    return None if isinstance(value, float) and math.isnan(value) else value


def aggregate(workspace: Workspace, comparison_ids: list[int]) -> list[dict]:
    """Mean of each metric per (material, model, split) over these comparisons (the catalogue's one aggregate,
    `Comparisons.means_of`, which the gallery's too), fit before held-out; `shots`: the comparisons averaged
    (a failed one is not among them)."""
    return [means.as_dict() for means in workspace.comparisons.means_of(comparison_ids)]
