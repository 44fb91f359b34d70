"""What the gallery shows, as plain dicts read from a workspace: the same data feeds the pages and the JSON API."""

from __future__ import annotations

import math

from catalog import ShotImage, StoredComparison, Workspace
from configuration.vocabulary import METRIC_NAMES, METRICS, MODEL_NAMES, SPLITS

PAGE_SIZE = 48


class NotFound(LookupError):
    """A session, material or shot the workspace does not have."""


def _models(names) -> list[str]:
    return sorted(set(names), key=lambda m: (MODEL_NAMES.index(m) if m in MODEL_NAMES else 99, m))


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
            "thumbnail": shots[0].object_sha256 if shots else None,
            "errors": errors,
            "fit": None if fit is None else {
                "id": fit.id, "loss": fit.loss, "iterations": fit.iterations,
                "parameters": fit.parameters, "created_at": fit.created_at,
            },
        })  # fmt: skip
    return {"session": session, "models": models, "metrics": list(METRIC_NAMES), "materials": result}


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
        items.append({
            "shot_id": row.shot_id, "file": row.file, "split": row.split, "index": row.shot_index,
            "photo": row.object_sha256, "width": row.width, "height": row.height,
            "metrics": {m: by_model[m].metrics for m in by_model},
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
    }  # fmt: skip


def shot(workspace: Workspace, session: str, shot_id: int) -> dict:
    """One configuration: the calibrated photograph and each model's render, error images and metrics."""
    samples, comparisons = _session_rows(workspace, session)
    row = next((r for r in samples if r.shot_id == shot_id), None)
    if row is None:
        raise NotFound(f"no sample shot {shot_id} in session {session!r}")
    by_model = comparisons.get(shot_id, {})
    panes = []
    photo = next(iter(by_model.values())).photo_sha256 if by_model else row.object_sha256
    panes.append({"key": "photo", "label": "photograph" + ("" if by_model else " (uncalibrated)"), "object": photo})
    for model in _models(by_model):
        c = by_model[model]
        panes.append({
            "key": model, "label": model, "object": c.render_sha256,
            "diffs": {"relative": c.relative_sha256, "false_colour": c.false_colour_sha256, "flip": c.flip_sha256},
            "metrics": c.metrics,
            "render": {"quality": c.quality, "spp": c.spp, "fit_id": c.fit_id, "aligned": c.aligned,
                       "shift": [c.shift_y, c.shift_x], "pixels": c.pixels},
        })  # fmt: skip
    return {
        "session": session, "shot_id": shot_id, "file": row.file, "material": row.material,
        "split": row.split, "width": row.width, "height": row.height,
        "configuration": row.configuration.to_dict(), "panes": panes, "metrics": list(METRIC_NAMES),
    }  # fmt: skip


def calibration(workspace: Workspace, session: str) -> dict:
    if session not in workspace.images.sessions():
        raise NotFound(f"no session {session!r}")
    stored = workspace.calibrations.newest(session)
    if stored is None:
        raise NotFound(f"session {session!r} has no calibration")
    image = workspace.images.get(stored.image_id)
    return {"session": session, "id": stored.id, "created_at": stored.created_at, "chart_image": image.object_sha256,
            **stored.report}  # fmt: skip
