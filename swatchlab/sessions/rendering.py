"""`swatchlab render`: render every sample shot of a session in its own configuration, and catalogue each render.

Each shot renders at its photograph's resolution, with its material's fiber
parameters: that model's latest fit's (`swatchlab fit`) when there is one, else the
preset's overridden by the manifest's `[materials.M.parameters]`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from catalog import RenderRecord, ShotImage, StoredRender, Workspace
from configuration import MaterialSpec, parameters_as_lists
from configuration.vocabulary import FIBER_PARAMETERS
from ingest import parse_session
from render_backend.settings import RenderSettings
from swatchlab.executors import DEFAULT_RETRIES, InProcess, JobFailed
from swatchlab.jobs import RenderJob, RenderRunner


class RenderJobError(ValueError):
    """The session cannot be rendered as asked; the message says why and what to do."""


@dataclass
class RenderOutcome:
    file: str
    material: str
    model: str
    status: str  # rendered | reused | unchanged | failed
    render: str | None = None  # object sha256
    render_path: str | None = None
    spp: int | None = None
    seconds: float | None = None
    noise: float | None = None
    fibers_kept: int | None = None
    control_points: int | None = None
    fit_id: int | None = None  # the fit whose parameters it used; None: preset and manifest
    target_noise: float | None = None
    error: str | None = None  # why it failed
    render_id: int | None = None  # its catalogue row
    width: int | None = None  # its size: the photograph's, or a quick look's (`render_size`)
    height: int | None = None


def material_parameters(spec: MaterialSpec) -> dict:
    """The fiber parameters a material renders with: its preset's, overridden by the manifest."""
    from render_backend.geometry.fabric_presets import preset

    base = dict(preset(spec.preset).parameters) if spec.preset else {}
    base.update(spec.parameters)
    missing = set(FIBER_PARAMETERS) - set(base)
    if missing:
        raise RenderJobError(
            f"material {spec.name!r}: no preset, and [materials.{spec.name}.parameters] lacks {', '.join(sorted(missing))}"
        )
    return base


def fabric_of(spec: MaterialSpec, root: Path):
    """What a material's fibers are made of, as `render` takes it: a preset name, a traced-fiber file
    (Path), or a `ScannedFabric`."""
    from render_backend.geometry.voxel_grid import ScannedFabric

    if spec.scanned:
        return ScannedFabric(root / spec.density_grid, root / (spec.orientation_grid or spec.density_grid),
                             spec.fiber_radius_m)  # fmt: skip
    return root / spec.geometry_file if spec.geometry_file else spec.preset


def render_session(
    workspace: Workspace,
    session_name: str,
    *,
    model: str,
    settings: RenderSettings,
    executor=None,
    retries: int = DEFAULT_RETRIES,
    on_progress: Callable[[RenderOutcome], None] | None = None,
    on_skip: Callable[[str, str], None] | None = None,
    resolution: tuple[int, int] | None = None,
    max_width: int | None = None,
    only_noisier_than: float | None = None,
) -> list[RenderOutcome]:
    """Render the newest image of every sample shot of `session_name` with `model`, as `settings` says, on
    `executor` (in this process when None); returns one outcome per shot: rendered, reused (another shot's
    identical job), unchanged (this shot's result is already catalogued) or failed (after `retries` more
    attempts; the message says why). A shot the model cannot render (a scanned material for the fiber
    model) is skipped: `on_skip(file, why)`. Each shot renders at its photograph's size, or a quick look's
    (`resolution` or `max_width`: `render_size`). With `only_noisier_than`, a shot whose newest render at this
    size with these parameters has a noise per value at most that is not rendered again: it stays as it is,
    `unchanged` (a second, longer pass of a target-noise render over the shots still above it). Only this
    process writes the catalogue, each render as it
    arrives. The jobs run through one `RenderRunner` of this call's: its scene cache serves them in this
    process, and each worker process of a pool or cluster holds its own copy (`swatchlab.executors`). A
    second render of the session meanwhile waits for this one (the workspace's stage lock, one line on
    stderr), then finds its renders `unchanged`."""
    with workspace.stage_lock(session_name, "render"):
        return _render_locked(workspace, session_name, model, settings, executor, retries, on_progress, on_skip,
                              resolution=resolution, max_width=max_width,
                              only_noisier_than=only_noisier_than)  # fmt: skip


def _render_locked(workspace: Workspace, session_name: str, model: str, settings: RenderSettings, executor,
                   retries: int, on_progress, on_skip, *, resolution: tuple[int, int] | None,
                   max_width: int | None, only_noisier_than: float | None = None) -> list[RenderOutcome]:  # fmt: skip
    """`render_session`'s work, under the session's render lock: planned from what the catalogue holds now."""
    manifest = workspace.images.newest_manifest(session_name)
    if manifest is None:
        known = ", ".join(workspace.images.sessions()) or "none yet"
        raise RenderJobError(
            f"no session {session_name!r} in {workspace.root} (sessions: {known}); run swatchlab ingest"
        )
    session = parse_session(manifest.text.encode(), manifest.root)
    shots = [row for row in workspace.images.of_session(session_name) if row.role == "sample"]
    if not shots:
        raise RenderJobError(f"session {session_name!r} has no ingested sample shots to render")
    sizes = {row.file: render_size(row, resolution=resolution, max_width=max_width) for row in shots}
    planned = _planned_jobs(workspace, session_name, session, shots, model, settings, on_skip, sizes)

    outcomes: list[RenderOutcome] = []

    def finish(outcome: RenderOutcome) -> None:
        outcomes.append(outcome)
        if on_progress:
            on_progress(outcome)

    to_run: dict[str, list[int]] = {}  # job key -> indices into `planned` (identical jobs render once)
    for index, (row, fit_id, job, key) in enumerate(planned):
        existing = workspace.renders.for_job(key)
        newest = workspace.renders.newest(row.image_id, model, sizes[row.file])
        # unchanged: this image's newest render at this size is this job's (identical jobs of other shots share
        # the key, so the newest row of the key may be another shot's)
        if existing is not None and newest is not None and newest.job_key == key:
            finish(_outcome(workspace, row, existing, "unchanged"))
        elif only_noisier_than is not None and _quiet_enough(newest, job, only_noisier_than):
            finish(_outcome(workspace, row, newest, "unchanged"))
        elif existing is not None:
            record = existing.as_record(shot_id=row.shot_id, image_id=row.image_id, fit_id=fit_id)
            render_id = workspace.renders.add(record)
            finish(_outcome(workspace, row, workspace.renders.get(render_id), "reused"))
        else:
            to_run.setdefault(key, []).append(index)
    own = executor is None
    executor = executor or InProcess()
    try:
        _run_planned(workspace, planned, to_run, model, executor, retries, finish)
    finally:
        if own:
            executor.close()
    order = {row.file: i for i, row in enumerate(shots)}
    return sorted(outcomes, key=lambda o: order[o.file])


def _quiet_enough(newest: StoredRender | None, job: RenderJob, noise: float) -> bool:
    """Whether a shot's newest render is of `job`'s parameters and at most `noise` (`only_noisier_than`)."""
    if newest is None or newest.noise > noise:
        return False
    return parameters_as_lists(newest.parameters) == parameters_as_lists(job.parameters)


def render_size(row: ShotImage, *, resolution: tuple[int, int] | None = None,
                max_width: int | None = None) -> tuple[int, int]:  # fmt: skip
    """The (width, height) shot `row` renders at: its photograph's, or a quick look's: `resolution` (the
    photograph's aspect ratio to a pixel, else `RenderJobError`), or at most `max_width` wide with the aspect
    ratio kept. The job's key and the render's row hold the size, so a quick look never stands for a full
    render (and `compare` refuses one of another size than its photograph)."""
    width, height = row.width, row.height
    if resolution is not None:
        asked_width, asked_height = resolution
        if abs(asked_width * height - asked_height * width) > max(width, height):  # off by more than a pixel
            fitting = f"{asked_width}x{max(1, round(asked_width * height / width))}"
            raise RenderJobError(f"--resolution {asked_width}x{asked_height}: shot {row.file}'s photograph is"
                                 f" {width}x{height}, another aspect ratio; try {fitting}, or --max-width")  # fmt: skip
        return asked_width, asked_height
    if max_width is not None and width > max_width:
        return max_width, max(1, round(height * max_width / width))
    return width, height


def _planned_jobs(workspace: Workspace, session_name: str, session, shots: list, model: str,
                  settings: RenderSettings, on_skip, sizes: dict[str, tuple[int, int]]) -> list[tuple]:  # fmt: skip
    """(shot row, fit id, job, key) of each shot `model` can render; `on_skip` hears of the others."""
    from render_backend.models.registry import appearance_model

    model_spec = appearance_model(model)
    planned = []
    for row in shots:
        spec = session.materials[row.material]
        if spec.scanned and model_spec.grid_shapes is None:
            if on_skip:
                on_skip(row.file, f"material {spec.name!r} is a scanned grid; the {model} model needs fiber curves")
            continue
        # Each model renders with its own latest fit (`swatchlab fit --model`); without one, the material's.
        fitted = workspace.fits.newest(session_name, row.material, model)
        parameters = fitted.parameters if fitted else material_parameters(spec)
        job = RenderJob(configuration=row.configuration, model=model, parameters=parameters, settings=settings,
                        resolution=sizes[row.file], fabric=fabric_of(spec, session.root),
                        label=row.file)  # fmt: skip
        planned.append((row, fitted.id if fitted else None, job, job.key()))
    return planned


def _run_planned(workspace: Workspace, planned: list[tuple], to_run: dict[str, list[int]], model: str, executor,
                 retries: int, finish: Callable[[RenderOutcome], None]) -> None:  # fmt: skip
    """Render each job of `to_run` once on `executor`, cataloguing its result for every shot that asked for it."""
    keys = list(to_run)
    jobs = [planned[to_run[key][0]][2] for key in keys]
    for job_index, result in executor.run(RenderRunner(), jobs, retries=retries):
        for position, index in enumerate(to_run[keys[job_index]]):
            row, fit_id, job, key = planned[index]
            if isinstance(result, JobFailed):
                finish(RenderOutcome(file=row.file, material=row.material, model=model, status="failed",
                                     error=f"{result.error} (after {result.attempts} attempts)"))  # fmt: skip
                continue
            sha, size = workspace.objects.put(render_object(result))
            record = render_record(row, result, sha, size, seed=job.settings.seed, fit_id=fit_id, job_key=key,
                                   target_noise=job.settings.target_noise)  # fmt: skip
            render_id = workspace.renders.add(record)
            finish(_outcome(workspace, row, workspace.renders.get(render_id), "rendered" if position == 0 else "reused"))


def _outcome(workspace: Workspace, shot: ShotImage, render: StoredRender, status: str) -> RenderOutcome:
    return RenderOutcome(file=shot.file, material=shot.material, model=render.model, status=status,
                         render=render.object_sha256, render_path=str(workspace.objects.path(render.object_sha256)),
                         spp=render.spp, seconds=render.seconds, noise=render.noise,
                         fibers_kept=render.fibers_kept, control_points=render.control_points,
                         fit_id=render.fit_id, target_noise=render.target_noise, render_id=render.id,
                         width=render.width, height=render.height)  # fmt: skip


def render_object(result) -> dict:
    """The object store's channels of a render (a `RenderResult`): the image as "RGB" and, where the render
    kept it, its noise image as "noise" (the comparison's spectrum distance takes the noise out with it).
    Readers of the image take "RGB" alone."""
    channels = {"RGB": result.image}
    if result.noise_image is not None:
        channels["noise"] = result.noise_image
    return channels


def render_record(row: ShotImage, result, sha: str, size: int, *, seed: int, fit_id: int | None = None,
                  job_key: str | None = None, target_noise: float | None = None) -> RenderRecord:  # fmt: skip
    """The catalogue row of `result` (a `RenderResult`) of the shot image `row`, stored as object `sha`, with
    the render's own size (a quick look's is smaller than the photograph's)."""
    height, width = result.image.shape[:2]
    return RenderRecord(
        shot_id=row.shot_id,
        image_id=row.image_id,
        model=result.model,
        parameters=parameters_as_lists(result.parameters),
        quality=result.quality,
        spp=result.spp,
        seed=seed,
        width=width,
        height=height,
        seconds=result.seconds,
        noise=result.noise,
        fibers_kept=result.fibers_kept,
        control_points=result.control_points,
        variant=result.variant,
        object_sha256=sha,
        object_bytes=size,
        fit_id=fit_id,
        job_key=job_key,
        target_noise=target_noise,
    )


def outcomes_to_dict(session: str, outcomes: list[RenderOutcome]) -> dict:
    return {"session": session, "renders": [asdict(o) for o in outcomes]}
