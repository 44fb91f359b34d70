"""`swatchlab compare`: each sample shot's newest render of each model against its calibrated photograph.

Metrics and error images come from `compare`; this job feeds them from the
workspace, stores the calibrated photograph and the error images as objects,
and one catalogue row per comparison. A render already compared under the same
calibration (and alignment setting) is reported `unchanged`, not recomputed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from catalog import Workspace
from swatchlab.photos import calibrated_photo, session_matrix

METRICS = ("rmse", "relative_mse", "ssim", "flip", "delta_e")


class CompareJobError(ValueError):
    """The session cannot be compared as asked; the message says why and what to do."""


def compare_session(workspace: Workspace, session_name: str, *, align: bool = False, uncalibrated: bool = False,
                    on_progress: Callable[[dict], None] | None = None) -> dict:  # fmt: skip
    """Compare every newest render of the session; returns the comparisons and their aggregates."""
    from compare import compare_images, error_images, phase_correlation_shift, shifted

    if workspace.latest_manifest(session_name) is None:
        known = ", ".join(workspace.session_names()) or "none yet"
        raise CompareJobError(f"no session {session_name!r} in {workspace.root} (sessions: {known})")
    try:
        calibration_id, matrix = session_matrix(workspace, session_name, uncalibrated=uncalibrated)
    except ValueError as error:
        raise CompareJobError(str(error)) from None
    renders = workspace.latest_renders(session_name)
    if not renders:
        raise CompareJobError(
            f"session {session_name!r} has no renders to compare: run swatchlab render {session_name}"
        )
    images = {row["id"]: row for row in workspace.images_of_session(session_name)}
    photos: dict[int, tuple] = {}
    results = []
    for render in renders:
        started = time.perf_counter()
        found = workspace.find_comparison(render["id"], calibration_id, align)
        status = "unchanged"
        if found is None:
            status = "compared"
            image_row = images[render["image_id"]]
            if render["image_id"] not in photos:
                photos[render["image_id"]] = calibrated_photo(workspace, image_row, matrix)
            photo, usable = photos[render["image_id"]]
            rendered = workspace.objects.get(render["object_sha256"])["RGB"].astype(np.float64)
            if rendered.shape != photo.shape:
                raise CompareJobError(f"shot {render['file']}: render {rendered.shape[1]}x{rendered.shape[0]} and "
                                      f"photograph {photo.shape[1]}x{photo.shape[0]} differ; render it again")  # fmt: skip
            shift = phase_correlation_shift(photo, rendered) if align else (0.0, 0.0)
            if align:
                rendered = shifted(rendered, shift)
            metrics, flip_error = compare_images(photo, rendered, usable)
            maps = error_images(photo, rendered, usable, flip_error, epsilon=metrics.relative_epsilon)
            objects = {"photo": workspace.objects.put({"RGB": np.ascontiguousarray(photo, dtype=np.float32)})}
            objects.update({name: workspace.objects.put({"RGB": image}) for name, image in maps.items()})
            record = {
                "render_id": render["id"], "image_id": render["image_id"], "shot_id": render["shot_id"],
                "calibration_id": calibration_id, "model": render["model"], "split": render["split"],
                "aligned": int(align), "shift_y": shift[0], "shift_x": shift[1], "rmse": metrics.rmse,
                "relative_mse": metrics.relative_mse, "relative_epsilon": metrics.relative_epsilon,
                "ssim": metrics.ssim, "ssim_exposure": metrics.ssim_exposure, "flip": metrics.flip,
                "delta_e": metrics.delta_e_mean_colour, "pixels": metrics.pixels,
                "seconds": time.perf_counter() - started,
            }  # fmt: skip
            workspace.add_comparison(record, objects)
            found = record
        result = {"file": render["file"], "material": render["material"], "split": render["split"],
                  "model": render["model"], "status": status, "render": render["object_sha256"],
                  "shift": [found["shift_y"], found["shift_x"]], "pixels": found["pixels"],
                  **{name: found[name] for name in METRICS}}  # fmt: skip
        results.append(result)
        if on_progress:
            on_progress(result)
    return {"session": session_name, "calibration_id": calibration_id, "aligned": align,
            "comparisons": results, "aggregates": aggregate(results)}  # fmt: skip


def aggregate(results: list[dict]) -> list[dict]:
    """Mean of each metric per (material, model, split), fit before held-out."""
    groups: dict[tuple, list[dict]] = {}
    for result in results:
        groups.setdefault((result["material"], result["model"], result["split"]), []).append(result)
    rows = []
    for (material, model, split), members in sorted(groups.items()):
        means = {}
        for name in METRICS:
            values = [m[name] for m in members if m[name] is not None and math.isfinite(m[name])]
            means[name] = float(np.mean(values)) if values else None
        rows.append({"material": material, "model": model, "split": split, "shots": len(members), **means})
    return rows
