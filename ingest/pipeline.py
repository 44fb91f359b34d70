"""Ingest a capture session into a workspace: decode every shot, store its image, catalogue it.

With `jobs` > 1, shots are decoded in worker processes, which also write their
image objects into the store (content-addressed, so a duplicate write is
harmless); in process, one shot decodes while the previous one is written and
fsynced. Only this coordinating process writes the catalogue, one transaction
per image, after the image's objects are on disk. Dark frames go first so that
the shots they match (same ISO and shutter time) can subtract them.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import multiprocessing
import os
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from catalog import ImageRecord, ObjectStore, Workspace
from ingest.exposure import checked_exposure, exposure_scale
from ingest.manifest import CaptureSession, Exposure, ExposureOverride, Shot
from ingest.raw_decode import CLIP_FRACTION, LinearImage, RawDecodeError, RawFile, read_regular_file

RECIPE_VERSION = 1
_DARK_MATCH_TOLERANCE = 0.01


@dataclass(frozen=True)
class DarkFrame:
    """A dark shot that other shots may subtract."""

    file: str
    path: str
    raw_sha256: str
    exposure: Exposure
    image_id: int


@dataclass(frozen=True)
class ShotTask:
    """Everything a worker needs to ingest one shot (picklable, no catalogue)."""

    index: int
    file: str
    path: str
    demosaic: str
    compression: str
    store_root: str
    reference: Exposure
    override: ExposureOverride
    darks: tuple[DarkFrame, ...]
    known: frozenset[tuple[str, str]]  # (raw_sha256, recipe json) already in the catalogue


@dataclass(frozen=True)
class ShotResult:
    """What a worker did: either a new image in the store, or the name of an image already catalogued."""

    index: int
    raw_sha256: str = ""
    raw_bytes: int = 0
    recipe: dict = field(default_factory=dict)
    already_known: bool = False
    exposure: Exposure | None = None
    scale: float = 0.0
    object_sha256: str | None = None
    object_bytes: int = 0
    mask_sha256: str | None = None
    mask_bytes: int = 0
    width: int = 0
    height: int = 0
    clipped_fraction: float = 0.0
    dark: DarkFrame | None = None
    seconds: float = 0.0
    error: str | None = None
    warnings: tuple[str, ...] = ()  # what about its exposure looks wrong, though it was used


@dataclass
class ShotOutcome:
    """One line of the ingest report."""

    file: str
    status: str  # ingested | unchanged | failed
    image: str | None = None
    image_path: str | None = None
    scale: float | None = None
    clipped_fraction: float | None = None
    changed: bool = False
    dark: str | None = None
    error: str | None = None
    warning: str | None = None  # e.g. an implausible exposure that was used; the table's note shows it


@dataclass
class IngestReport:
    session: str
    shots: list[ShotOutcome]
    seconds: float = 0.0

    @property
    def failed(self) -> int:
        return sum(outcome.status == "failed" for outcome in self.shots)

    def to_dict(self) -> dict:
        return {"session": self.session, "shots": [asdict(outcome) for outcome in self.shots]}


def _match_dark(exposure: Exposure, darks: Iterable[DarkFrame]) -> DarkFrame | None:
    for dark in darks:
        if (
            abs(dark.exposure.iso - exposure.iso) <= _DARK_MATCH_TOLERANCE * exposure.iso
            and abs(dark.exposure.exposure_s - exposure.exposure_s) <= _DARK_MATCH_TOLERANCE * exposure.exposure_s
        ):
            return dark
    return None


def recipe_key(recipe: dict) -> str:
    return json.dumps(recipe, sort_keys=True)


def decode_shot(task: ShotTask) -> tuple[ShotResult, LinearImage | None]:
    """Read, identify and decode one shot; the image is None when it failed or is already catalogued."""
    started = time.perf_counter()
    try:
        data = read_regular_file(task.path)  # a FIFO or a device is refused before it is opened for reading
    except FileNotFoundError:
        return ShotResult(task.index, error=f"not found in {Path(task.path).parent}"), None
    except OSError as error:
        return ShotResult(task.index, error=f"cannot read: {error.strerror or error}"), None
    except RawDecodeError as error:
        return ShotResult(task.index, error=str(error)), None
    raw_sha256 = hashlib.sha256(data).hexdigest()
    try:
        with RawFile(data, task.file) as raw:
            exposure, warnings = checked_exposure(raw.exposure, task.override)
            dark = _match_dark(exposure, task.darks)
            recipe = {
                "version": RECIPE_VERSION,
                "demosaic": task.demosaic,
                "clip_fraction": CLIP_FRACTION,
                "exposure": asdict(exposure),
                "reference_exposure": asdict(task.reference),
                "dark_raw_sha256": dark.raw_sha256 if dark else None,
            }
            scale = exposure_scale(exposure, task.reference)
            result = ShotResult(
                task.index,
                raw_sha256=raw_sha256,
                raw_bytes=len(data),
                recipe=recipe,
                exposure=exposure,
                scale=scale,
                dark=dark,
                already_known=(raw_sha256, recipe_key(recipe)) in task.known,
                warnings=warnings,
            )
            if result.already_known:
                return result, None
            if dark is not None:
                with RawFile.open(dark.path) as dark_raw:
                    raw.subtract_dark(dark_raw)
            image = raw.decode(task.demosaic, scale=scale)
    except (RawDecodeError, ValueError) as error:
        return ShotResult(task.index, raw_sha256=raw_sha256, raw_bytes=len(data), error=str(error)), None
    return replace(result, seconds=time.perf_counter() - started), image


def store_shot(task: ShotTask, result: ShotResult, image: LinearImage | None) -> ShotResult:
    """Write a decoded shot's image (and mask, when any pixel clipped) into the store."""
    if image is None:
        return result
    started = time.perf_counter()
    store = ObjectStore(task.store_root)
    try:
        object_sha256, object_bytes = store.put({"RGB": image.rgb}, compression=task.compression)
        mask_sha256, mask_bytes = None, 0
        if image.clipped.any():
            # Mostly zeros: ZIP makes it small and costs little.
            mask_sha256, mask_bytes = store.put({"Y": image.clipped.astype(np.float16)}, compression="zip")
    except OSError as error:
        return replace(result, error=f"cannot store its image in {store.root}: {error.strerror or error}")
    return replace(
        result,
        object_sha256=object_sha256,
        object_bytes=object_bytes,
        mask_sha256=mask_sha256,
        mask_bytes=mask_bytes,
        width=image.rgb.shape[1],
        height=image.rgb.shape[0],
        clipped_fraction=image.clipped_fraction,
        seconds=result.seconds + time.perf_counter() - started,
    )


def ingest_shot(task: ShotTask) -> ShotResult:
    """Decode and store one shot; what a worker process runs."""
    return store_shot(task, *decode_shot(task))


@contextlib.contextmanager
def _one_openmp_thread_per_worker():
    """Parallel workers each decode on one core: LibRaw's OpenMP threads in every worker would
    oversubscribe the machine. A user's own OMP_NUM_THREADS is respected."""
    if "OMP_NUM_THREADS" in os.environ:
        yield
        return
    os.environ["OMP_NUM_THREADS"] = "1"
    try:
        yield
    finally:
        os.environ.pop("OMP_NUM_THREADS", None)


def _run_tasks(tasks: list[ShotTask], jobs: int) -> Iterable[ShotResult]:
    if jobs <= 1 or len(tasks) <= 1:
        # In process, two shots in flight: one decodes while the last one's write and fsync finish.
        with ThreadPoolExecutor(max_workers=1) as writer:
            pending = None
            for task in tasks:
                decoded = decode_shot(task)
                if pending is not None:
                    yield pending.result()
                pending = writer.submit(store_shot, task, *decoded)
            if pending is not None:
                yield pending.result()
        return
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=context) as pool:
        with _one_openmp_thread_per_worker():  # workers start during the submits
            futures = {pool.submit(ingest_shot, task): task for task in tasks}
        for future in as_completed(futures):
            try:
                yield future.result()
            except BrokenProcessPool:
                yield ShotResult(futures[future].index, error="the worker process died while decoding it")


@dataclass(frozen=True)
class IngestSettings:
    """The dials of an ingest, the one source of their defaults: `demosaic` "full" (LibRaw AHD) or "half"
    (2x2 CFA superpixels, quarter resolution), the stored images' EXR `compression` (all lossless), and
    `jobs`, how many shots decode at once (above 1, in as many spawned worker processes)."""

    demosaic: str = "full"
    compression: str = "none"
    jobs: int = 1

    def __post_init__(self) -> None:
        from catalog.exr_io import COMPRESSIONS
        from ingest.raw_decode import DEMOSAIC_MODES

        if self.demosaic not in DEMOSAIC_MODES:
            raise ValueError(f"demosaic {self.demosaic!r}: expected one of {', '.join(DEMOSAIC_MODES)}")
        if self.compression not in COMPRESSIONS:
            raise ValueError(f"compression {self.compression!r}: expected one of {', '.join(COMPRESSIONS)}")
        if self.jobs < 1:
            raise ValueError(f"jobs {self.jobs}: expected at least 1")


def ingest_session(
    session: CaptureSession,
    workspace: Workspace,
    settings: IngestSettings = IngestSettings(),
    *,
    on_progress: Callable[[ShotOutcome], None] | None = None,
) -> IngestReport:
    """Ingest every shot of `session` as `settings` says; failed shots are reported, the good ones kept."""
    demosaic, compression, jobs = settings.demosaic, settings.compression, settings.jobs
    started = time.perf_counter()
    workspace.objects.sweep_temporaries()
    session_id, manifest_id = workspace.images.add_manifest(session.name, str(session.root), session.text, session.sha256)
    shot_ids = {
        shot.index: workspace.images.add_shot(
            manifest_id,
            shot.index,
            file=shot.file,
            role=shot.role,
            material=shot.material,
            split=shot.split,
            configuration=shot.configuration.to_dict() if shot.configuration else None,
        )
        for shot in session.shots
    }
    outcomes: dict[int, ShotOutcome] = {}
    darks: dict[int, DarkFrame] = {}
    by_index = {shot.index: shot for shot in session.shots}

    def make_task(shot: Shot) -> ShotTask:
        known = frozenset(
            (image.raw_sha256, recipe_key(image.recipe)) for image in workspace.images.of_file(session_id, shot.file)
        )
        return ShotTask(
            index=shot.index,
            file=shot.file,
            path=str(session.root / shot.file),
            demosaic=demosaic,
            compression=compression,
            store_root=str(workspace.objects.root),
            reference=session.reference_exposure,
            override=shot.exposure,
            darks=tuple(darks[i] for i in sorted(darks)) if shot.role != "dark" else (),
            known=known,
        )

    for dark_phase in (True, False):
        shots = [shot for shot in session.shots if (shot.role == "dark") == dark_phase]
        previous = {shot.index: workspace.images.newest_raw(session_id, shot.file) for shot in shots}
        for result in _run_tasks([make_task(shot) for shot in shots], jobs):
            shot = by_index[result.index]
            outcome, image_id = _record(workspace, shot_ids[shot.index], session_id, shot, result, previous[shot.index])
            outcomes[shot.index] = outcome
            if dark_phase and image_id is not None:
                darks[shot.index] = DarkFrame(
                    shot.file, str(session.root / shot.file), result.raw_sha256, result.exposure, image_id
                )
            if on_progress:
                on_progress(outcome)
    return IngestReport(
        session=session.name,
        shots=[outcomes[shot.index] for shot in session.shots],
        seconds=time.perf_counter() - started,
    )


def _record(
    workspace: Workspace, shot_id: int, session_id: int, shot: Shot, result: ShotResult, previous_raw: str | None
) -> tuple[ShotOutcome, int | None]:
    """Catalogue a worker's result; returns the report line and the image id (None when it failed)."""
    if result.error is not None:
        return ShotOutcome(file=shot.file, status="failed", error=result.error), None
    key = recipe_key(result.recipe)
    same = [
        image
        for image in workspace.images.of_file(session_id, shot.file)
        if image.raw_sha256 == result.raw_sha256 and recipe_key(image.recipe) == key
    ]
    mine = next((image for image in same if image.shot_id == shot_id), None)
    status = "unchanged"
    if mine is None:
        if result.already_known:
            # Same bytes and recipe under an earlier version of the manifest: link that image to this shot.
            record = same[0].as_record(shot_id=shot_id, raw_bytes=result.raw_bytes, recipe=result.recipe)
        else:
            status = "ingested"
            record = ImageRecord(
                shot_id=shot_id,
                raw_sha256=result.raw_sha256,
                raw_bytes=result.raw_bytes,
                recipe=result.recipe,
                object_sha256=result.object_sha256,
                object_bytes=result.object_bytes,
                mask_sha256=result.mask_sha256,
                mask_bytes=result.mask_bytes,
                width=result.width,
                height=result.height,
                iso=result.exposure.iso,
                exposure_s=result.exposure.exposure_s,
                f_number=result.exposure.f_number,
                scale=result.scale,
                clipped_fraction=result.clipped_fraction,
                dark_image_id=result.dark.image_id if result.dark else None,
                seconds=result.seconds,
            )
        workspace.images.add(record)
        mine = workspace.images.find(shot_id, result.raw_sha256, result.recipe)
    outcome = ShotOutcome(
        file=shot.file,
        status=status,
        image=mine.object_sha256,
        image_path=str(workspace.objects.path(mine.object_sha256)),
        scale=mine.scale,
        clipped_fraction=mine.clipped_fraction,
        changed=previous_raw is not None and previous_raw != result.raw_sha256,
        dark=result.dark.file if result.dark else None,
        warning="; ".join(result.warnings) or None,
    )
    return outcome, mine.id
