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
from catalog.worker_lifetime import die_with_parent
from configuration import Camera, CameraIntrinsics
from ingest.exposure import checked_exposure, exposure_scale
from ingest.flat_field import (
    FLAT_MAX_NOISE,
    FLAT_POLYNOMIAL_DEGREE,
    divide_by_flat,
    flat_field_from_image,
    sample_centre_pixel,
)
from ingest.hdr_merge import BracketExposure, SensorNoise, merge_exposures
from ingest.manifest import CaptureSession, Exposure, ExposureOverride, Shot
from ingest.raw_decode import CLIP_FRACTION, LinearImage, RawDecodeError, RawFile, read_regular_file
from ingest.undistortion import undistort_linear_image

RECIPE_VERSION = 1
_DARK_MATCH_TOLERANCE = 0.01
_FLAT_APERTURE_TOLERANCE = 0.01  # vignetting changes with the aperture: a flat applies at its own f-number


@dataclass(frozen=True)
class FlatFrame:
    """An ingested flat shot whose gain map (the store's object `gain_sha256`) other shots are divided by."""

    file: str
    raw_sha256: str
    gain_sha256: str
    f_number: float
    image_id: int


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
    bracket: tuple[tuple[str, str], ...] = ()  # the shot's other exposures, (file, path) each, merged to HDR
    sensor_noise: SensorNoise = field(default_factory=SensorNoise)  # what the merge weights by
    flat: FlatFrame | None = None  # the flat it is divided by
    flat_error: str | None = None  # why its flat cannot be applied (the flat failed): the shot fails with it
    flat_camera: Camera | None = None  # for a flat shot: its camera, which says where the sample's centre lies
    lens: CameraIntrinsics | None = None  # its camera's calibrated lens: the image is undistorted last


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
    flat: FlatFrame | None = None  # the flat it was divided by
    bracket: tuple[str, ...] = ()  # the other exposures merged with it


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
    iso: float | None = None  # the exposure it was normalised from (the file's, or the manifest's)
    exposure_s: float | None = None
    f_number: float | None = None
    no_dark: str | None = None  # why a chart or sample shot had no dark frame subtracted; None when it had one
    flat: str | None = None  # the flat shot it was divided by
    bracket: list[str] | None = None  # the other exposures merged with it into one HDR image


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


def _read_member(file: str, path: str, main: bool) -> bytes:
    """The bytes of one exposure's raw file; RawDecodeError with the cause (a bracket member's named)."""
    where = "" if main else f"bracket {file!r}: "
    try:
        return read_regular_file(path)  # a FIFO or a device is refused before it is opened for reading
    except FileNotFoundError:
        raise RawDecodeError(f"{where}not found in {Path(path).parent}") from None
    except OSError as error:
        raise RawDecodeError(f"{where}cannot read: {error.strerror or error}") from None
    except RawDecodeError as error:
        raise RawDecodeError(f"{where}{error}") from None


def _check_flat_aperture(task: ShotTask, file: str, exposure: Exposure) -> None:
    flat = task.flat
    if flat is not None and abs(exposure.f_number - flat.f_number) > _FLAT_APERTURE_TOLERANCE * flat.f_number:
        raise ValueError(f"flat {flat.file!r} was shot at f/{flat.f_number:g}, {file!r} at f/{exposure.f_number:g}: "
                         f"vignetting changes with the aperture; shoot a flat at f/{exposure.f_number:g} and name it "
                         "with flat = \"...\"")  # fmt: skip


def _recipe(task: ShotTask, exposure: Exposure, dark: DarkFrame | None, members: list[dict]) -> dict:
    """What the image is made of, beyond its raw bytes: a change in any of it makes a new image version. The
    flat and bracket entries appear only when used, so images made without them keep their recipes."""
    recipe = {
        "version": RECIPE_VERSION,
        "demosaic": task.demosaic,
        "clip_fraction": CLIP_FRACTION,
        "exposure": asdict(exposure),
        "reference_exposure": asdict(task.reference),
        "dark_raw_sha256": dark.raw_sha256 if dark else None,
    }
    if task.flat_camera is not None:
        recipe["flat_field"] = {"degree": FLAT_POLYNOMIAL_DEGREE, "max_noise": FLAT_MAX_NOISE,
                                "camera": asdict(task.flat_camera)}  # fmt: skip
    if task.flat is not None:
        recipe["flat"] = {"file": task.flat.file, "raw_sha256": task.flat.raw_sha256,
                          "gain_sha256": task.flat.gain_sha256}  # fmt: skip
    if members:
        recipe["bracket"] = members
        recipe["sensor_noise"] = asdict(task.sensor_noise)
    if task.lens is not None and task.lens.is_distorted and task.flat_camera is None:
        recipe["undistortion"] = asdict(task.lens)
    return recipe


def decode_shot(task: ShotTask) -> tuple[ShotResult, LinearImage | None]:
    """Read, identify and decode one shot (each exposure of its bracket, merged; divided by its flat; or, for a
    flat shot, its gain map); the image is None when it failed or is already catalogued."""
    started = time.perf_counter()
    if task.flat_error is not None:
        return ShotResult(task.index, error=task.flat_error), None
    files = [(task.file, task.path), *task.bracket]
    raws: list[RawFile] = []
    raw_sha256, raw_bytes = "", 0
    try:
        opened = []  # (file, RawFile, exposure, dark) of every exposure, the shot's own file first
        warnings: list[str] = []
        for position, (file, path) in enumerate(files):
            data = _read_member(file, path, position == 0)
            if position == 0:
                raw_sha256, raw_bytes = hashlib.sha256(data).hexdigest(), len(data)
            try:
                raws.append(RawFile(data, file))
            except RawDecodeError as error:
                raise RawDecodeError(f"bracket {file!r}: {error}" if position else str(error)) from None
            exposure, notes = checked_exposure(raws[-1].exposure, task.override)
            warnings += [f"{file}: {note}" if position else note for note in notes]
            _check_flat_aperture(task, file, exposure)
            member_sha256 = hashlib.sha256(data).hexdigest()
            opened.append((file, raws[-1], exposure, _match_dark(exposure, task.darks), member_sha256))
        exposure, dark = opened[0][2], opened[0][3]
        members = [{"file": file, "raw_sha256": sha, "exposure": asdict(e), "dark_raw_sha256": d.raw_sha256 if d else None}
                   for file, _, e, d, sha in opened[1:]]  # fmt: skip
        recipe = _recipe(task, exposure, dark, members)
        is_flat = task.flat_camera is not None
        scale = 1.0 if is_flat else exposure_scale(exposure, task.reference)  # a flat stays a fraction of the range
        result = ShotResult(task.index, raw_sha256=raw_sha256, raw_bytes=raw_bytes, recipe=recipe, exposure=exposure,
                            scale=scale, dark=dark, already_known=(raw_sha256, recipe_key(recipe)) in task.known,
                            warnings=tuple(warnings), flat=task.flat,
                            bracket=tuple(file for file, *_ in opened[1:]))  # fmt: skip
        if result.already_known:
            return result, None
        exposures = []
        for file, member_raw, member_exposure, member_dark, _ in opened:
            if member_dark is not None:
                with RawFile.open(member_dark.path) as dark_raw:
                    member_raw.subtract_dark(dark_raw)
            member_scale = scale if is_flat else exposure_scale(member_exposure, task.reference)
            exposures.append(BracketExposure(member_raw.decode(task.demosaic, scale=member_scale), member_scale,
                                             member_exposure.iso, _level_range_dn(member_raw), file))  # fmt: skip
        image = merge_exposures(exposures, task.sensor_noise).image if len(exposures) > 1 else exposures[0].image
        if is_flat:
            height, width = image.clipped.shape
            flat = flat_field_from_image(image, sample_centre_pixel(task.flat_camera, (width, height)), name=task.file)
            image = LinearImage(rgb=flat.gain, clipped=image.clipped)
        elif task.flat is not None:
            gain = ObjectStore(task.store_root).get(task.flat.gain_sha256)["RGB"]
            image = divide_by_flat(image, gain, flat_name=task.flat.file)
        if not is_flat:  # a flat stays in the sensor's geometry, as the shots it divides are until here
            image = undistort_linear_image(image, task.lens)
    except (RawDecodeError, ValueError) as error:
        return ShotResult(task.index, raw_sha256=raw_sha256, raw_bytes=raw_bytes, error=str(error)), None
    finally:
        for opened_raw in raws:
            opened_raw.close()
    return replace(result, seconds=time.perf_counter() - started), image


def _level_range_dn(raw: RawFile) -> float:
    """The DN range a decoded value of 1 stands for (white - min black), as `RawFile.decode` scales by."""
    return raw.white_level - float(raw.black_levels.min())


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
    # Workers die with this process, even SIGKILLed (catalog.worker_lifetime); started from this thread.
    with ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=context,
                             initializer=die_with_parent, initargs=(os.getpid(),)) as pool:  # fmt: skip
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
    """Ingest every shot of `session` as `settings` says; failed shots are reported, the good ones kept. A
    second ingest of the session meanwhile waits for this one (the workspace's stage lock, one line on
    stderr), then finds its shots `unchanged`."""
    with workspace.stage_lock(session.name, "ingest"):
        return _ingest_locked(session, workspace, settings, on_progress=on_progress)


def _ingest_locked(session: CaptureSession, workspace: Workspace, settings: IngestSettings, *,
                   on_progress: Callable[[ShotOutcome], None] | None) -> IngestReport:  # fmt: skip
    """`ingest_session`'s work, under the session's ingest lock: planned from what the catalogue holds now."""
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
            bracket=tuple((member, str(session.root / member)) for member in shot.bracket),
            sensor_noise=session.sensor_noise,
            flat=flats.get(shot.flat) if shot.flat else None,
            flat_error=_flat_error(shot, flats, flat_errors),
            flat_camera=shot.flat_camera if shot.role == "flat" else None,
            lens=shot.configuration.camera.intrinsics if shot.configuration else None,
        )

    # Dark frames first (every other shot may subtract one), then flats (divided into the rest), then the rest.
    flats: dict[str, FlatFrame] = {}
    flat_errors: dict[str, str] = {}
    for phase in ("dark", "flat", "photograph"):
        shots = [shot for shot in session.shots if _phase(shot) == phase]
        previous = {shot.index: workspace.images.newest_raw(session_id, shot.file) for shot in shots}
        for result in _run_tasks([make_task(shot) for shot in shots], jobs):
            shot = by_index[result.index]
            outcome, image_id = _record(workspace, shot_ids[shot.index], session_id, shot, result, previous[shot.index])
            if phase != "dark" and outcome.status != "failed" and outcome.dark is None:
                outcome.no_dark = _why_no_dark(session, result.exposure, darks.values())
            outcomes[shot.index] = outcome
            if phase == "dark" and image_id is not None:
                darks[shot.index] = DarkFrame(
                    shot.file, str(session.root / shot.file), result.raw_sha256, result.exposure, image_id
                )
            if phase == "flat":
                if image_id is None:
                    flat_errors[shot.file] = outcome.error or "failed"
                else:
                    flats[shot.file] = FlatFrame(shot.file, result.raw_sha256, outcome.image, result.exposure.f_number,
                                                 image_id)  # fmt: skip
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
                flat_image_id=result.flat.image_id if result.flat else None,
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
        iso=result.exposure.iso,
        exposure_s=result.exposure.exposure_s,
        f_number=result.exposure.f_number,
        flat=result.flat.file if result.flat else None,
        bracket=list(result.bracket) or None,
    )
    return outcome, mine.id


def _phase(shot: Shot) -> str:
    """Which of ingest's three passes decodes `shot`: dark frames, flats, then every photograph."""
    return shot.role if shot.role in ("dark", "flat") else "photograph"


def _flat_error(shot: Shot, flats: dict[str, FlatFrame], flat_errors: dict[str, str]) -> str | None:
    """Why `shot`'s flat cannot be applied (the flat shot failed), or None."""
    if shot.flat is None or shot.role == "flat" or shot.flat in flats:
        return None
    return f"its flat {shot.flat!r} was not ingested ({flat_errors.get(shot.flat, 'not found in the session')})"


def _why_no_dark(session: CaptureSession, exposure: Exposure, darks: Iterable[DarkFrame]) -> str:
    """Why a shot at `exposure` had no dark frame subtracted (`darks`: the session's ingested ones)."""
    darks = list(darks)
    if not any(shot.role == "dark" for shot in session.shots):
        return "the session has no dark frames"
    if not darks:
        return "none of the session's dark frames was ingested"
    theirs = "; ".join(f"{dark.file}: ISO {dark.exposure.iso:g}, {dark.exposure.shutter}" for dark in darks)
    return (f"no dark frame at ISO {exposure.iso:g} and {exposure.shutter} (within "
            f"{100 * _DARK_MATCH_TOLERANCE:g}%; the session's: {theirs})")  # fmt: skip
