"""`swatchlab compare`: each sample shot's newest render of each model against its calibrated photograph.

Metrics and error images come from `compare`; this job feeds them from the
workspace, stores the calibrated photograph and the error images as objects,
and one catalogue row per comparison. A render already compared under the same
calibration (and alignment setting) is reported `unchanged`, not recomputed.
Each comparison is a `jobs.CompareJob` (by object reference), so it runs on
any executor, as renders do; this process alone writes.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable

import numpy as np

from catalog import Workspace
from configuration import Configuration
from configuration.vocabulary import METRIC_NAMES
from swatchlab.executors import DEFAULT_RETRIES, InProcess, JobFailed
from swatchlab.jobs import CompareJob, run_compare_job
from swatchlab.sessions.photos import session_matrix


class CompareJobError(ValueError):
    """The session cannot be compared as asked; the message says why and what to do."""


def compare_session(workspace: Workspace, session_name: str, *, align: bool = False, uncalibrated: bool = False,
                    executor=None, retries: int = DEFAULT_RETRIES,
                    on_progress: Callable[[dict], None] | None = None) -> dict:  # fmt: skip
    """Compare every newest render of the session on `executor` (in this process when None); returns the
    comparisons (compared, unchanged, or failed with its error) and their aggregates. Only this process
    writes the catalogue and the store, each comparison as it arrives."""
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
    results: dict[int, dict] = {}

    def finish(index: int, render, status: str, found: dict | None, error: str | None = None) -> None:
        metrics = {name: found[name] if found else None for name in METRIC_NAMES}
        results[index] = {"file": render["file"], "material": render["material"], "split": render["split"],
                          "model": render["model"], "status": status, "render": render["object_sha256"],
                          "shift": [found["shift_y"], found["shift_x"]] if found else None,
                          "pixels": found["pixels"] if found else None, **metrics}  # fmt: skip
        if error:
            results[index]["error"] = error
        if on_progress:
            on_progress(results[index])

    pending, jobs = [], []
    for index, render in enumerate(renders):
        found = workspace.find_comparison(render["id"], calibration_id, align)
        if found is not None:
            finish(index, render, "unchanged", found)
            continue
        image = images[render["image_id"]]
        jobs.append(CompareJob(objects=str(workspace.objects.root), photo=image["object_sha256"],
                               clipped=image["mask_sha256"], render=render["object_sha256"],
                               matrix=None if matrix is None else tuple(map(tuple, matrix.tolist())),
                               configuration=Configuration.from_dict(json.loads(render["configuration"])),
                               align=align, label=render["file"]))  # fmt: skip
        pending.append(index)
    own = executor is None
    executor = executor or InProcess()
    try:
        for job_index, result in executor.run(run_compare_job, jobs, retries=retries):
            index = pending[job_index]
            render = renders[index]
            if isinstance(result, JobFailed):
                finish(index, render, "failed", None, f"{result.error} (after {result.attempts} attempts)")
                continue
            objects = {"photo": workspace.objects.put({"RGB": result.photo})}
            objects.update({name: workspace.objects.put({"RGB": image}) for name, image in result.maps.items()})
            metrics = result.metrics
            record = {
                "render_id": render["id"], "image_id": render["image_id"], "shot_id": render["shot_id"],
                "calibration_id": calibration_id, "model": render["model"], "split": render["split"],
                "aligned": int(align), "shift_y": result.shift[0], "shift_x": result.shift[1],
                "rmse": metrics["rmse"], "relative_mse": metrics["relative_mse"],
                "relative_epsilon": metrics["relative_epsilon"], "ssim": metrics["ssim"],
                "ssim_exposure": metrics["ssim_exposure"], "flip": metrics["flip"],
                "delta_e": metrics["delta_e_mean_colour"], "pixels": metrics["pixels"], "seconds": result.seconds,
            }  # fmt: skip
            workspace.add_comparison(record, objects)
            finish(index, render, "compared", record)
    finally:
        if own:
            executor.close()
    ordered = [results[index] for index in range(len(renders))]
    return {"session": session_name, "calibration_id": calibration_id, "aligned": align,
            "comparisons": ordered, "aggregates": aggregate(ordered)}  # fmt: skip


def aggregate(results: list[dict]) -> list[dict]:
    """Mean of each metric per (material, model, split), fit before held-out."""
    groups: dict[tuple, list[dict]] = {}
    for result in results:
        groups.setdefault((result["material"], result["model"], result["split"]), []).append(result)
    rows = []
    for (material, model, split), members in sorted(groups.items()):
        means = {}
        for name in METRIC_NAMES:
            values = [m[name] for m in members if m[name] is not None and math.isfinite(m[name])]
            means[name] = float(np.mean(values)) if values else None
        rows.append({"material": material, "model": model, "split": split, "shots": len(members), **means})
    return rows
