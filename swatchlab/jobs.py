"""Render and comparison jobs as pure data, and the functions any worker runs on them: what to render
(`RenderJob`, its content address `RenderJob.key`, `run_render_job`, and `RenderRunner`, the job runner
that holds a worker's scene cache), and what to compare (`CompareJob`, `run_compare_job`).

A job holds everything its result depends on: the configuration, the model,
the fiber parameters, the resolution, the fabric, and how to render it (one
`RenderSettings`: quality, seeds, and the sample budget: spp, or a target noise
with its caps). It reads no catalogue and writes nothing: the coordinator
(`swatchlab.sessions.rendering.render_session`) alone does. The key is the
SHA-256 of the job's canonical JSON with the contents (not the names) of the
files it reads, this swatchlab's version and the Mitsuba variant asked for: the
same inputs give the same key, so a re-run finds its results. Renders are
deterministic for a seed, across processes and thread counts (tested), so a job
run twice gives the same bytes.
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
from dataclasses import dataclass, field, replace
from pathlib import Path

from configuration import Configuration, parameters_as_lists
from render_backend.scene_cache import SceneCache
from render_backend.settings import RenderSettings
from swatchlab.executors import JobInputError


@dataclass(frozen=True)
class RenderJob:
    configuration: Configuration
    model: str
    parameters: dict
    settings: RenderSettings
    resolution: tuple[int, int]
    fabric: object  # a preset name, a traced-fiber file (Path), or a render_backend.geometry.voxel_grid.ScannedFabric
    label: str = field(default="", compare=False)  # for messages only (the shot's file); not part of the key

    def key(self) -> str:
        """The content address of the job's result (hex SHA-256): every field that changes a pixel."""
        from swatchlab import __version__

        settings = self.settings
        description = {
            "kind": "render",
            "swatchlab": __version__,
            "variant": os.environ.get("SWATCHLAB_VARIANT"),
            "configuration": self.configuration.to_dict(),
            "model": self.model,
            "parameters": parameters_as_lists(self.parameters),
            "quality": _quality_identity(settings.quality),
            "resolution": list(self.resolution),
            "fabric": _fabric_identity(self.fabric),
            "seed": settings.seed,
            "spp": settings.spp,
            "target_noise": settings.target_noise,
            "max_spp": settings.max_spp,
            "max_seconds": settings.max_seconds,
        }
        if settings.geometry_seed:  # absent at 0, so the keys of renders catalogued before it was a job field hold
            description["geometry_seed"] = settings.geometry_seed
        text = json.dumps(description, sort_keys=True, separators=(",", ":"), default=_json_default)
        return hashlib.sha256(text.encode()).hexdigest()

    def describe(self) -> str:
        return f"{self.label or 'render'} ({self.model})"


def _json_default(value):
    if isinstance(value, tuple):
        return list(value)
    raise TypeError(f"{type(value).__name__} is not part of a job description")


def _file_digest(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _quality_identity(quality) -> str | dict:
    """A preset by name (a `Quality` equal to a preset counts as that preset), any other `Quality` by its dials."""
    from dataclasses import asdict

    from render_backend.quality import QUALITIES

    if isinstance(quality, str):
        return quality
    return quality.name if QUALITIES.get(quality.name) == quality else asdict(quality)


def _fabric_identity(fabric) -> dict:
    from render_backend.geometry.voxel_grid import ScannedFabric

    if isinstance(fabric, str):
        return {"preset": fabric}
    if isinstance(fabric, ScannedFabric):
        return {"scan": [_file_digest(fabric.density), _file_digest(fabric.orientation)],
                "fiber_radius_m": fabric.fiber_radius_m}  # fmt: skip
    return {"traced": _file_digest(Path(fabric))}


def run_render_job(job: RenderJob, scenes: SceneCache | None = None):
    """Render one job (a `RenderResult` without its halves, which only a fit needs; its noise image stays);
    pure up to `scenes`, the caller's scene cache, which changes no pixel. What `render` refuses in its input
    (ValueError: no sample placement, a model that cannot render the fabric, an empty voxel grid) is a
    `JobInputError`."""
    from render_backend.render import render

    try:
        result = render(job.configuration, job.model, job.parameters, job.settings, resolution=tuple(job.resolution),
                        fabric=job.fabric, scenes=scenes)  # fmt: skip
    except ValueError as error:
        raise JobInputError(f"shot {job.label or '?'} ({job.model}): {error}") from None
    return replace(result, halves=None)


class RenderRunner:
    """The job runner an executor is given for render jobs: `run_render_job` with a `SceneCache` of
    `cache_size` scenes that lives exactly as long as this object, in the process that holds it:

    - `InProcess`: `render_session` makes one runner per call; its cache serves that call's jobs.
    - `LocalPool`: the pool's initializer receives the runner once per worker process and keeps that
      process's copy for the pool's life (`swatchlab.executors`): one cache per worker process.
    - `DaskCluster`: the runner travels in a worker plugin; each Dask worker keeps its copy (and cache) in
      `worker.plugins`, until the next command's runner replaces it.

    A copy made by pickling starts with an empty cache of the same size (built scenes never leave the
    process that built them). Runners of one size are equal: an executor keeps its workers, and their
    caches, for an equal runner (one `render --model all` run, model after model). One job at a time
    per runner (a lock): a cached scene's light moves for each job, so two threads must not share it."""

    def __init__(self, cache_size: int = SceneCache.DEFAULT_SIZE) -> None:
        self.scenes = SceneCache(cache_size)
        self._lock = threading.Lock()

    def __call__(self, job: RenderJob):
        with self._lock:
            return run_render_job(job, self.scenes)

    def __getstate__(self) -> dict:
        return {"cache_size": self.scenes.size}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["cache_size"])

    def __eq__(self, other) -> bool:
        return isinstance(other, RenderRunner) and other.scenes.size == self.scenes.size

    def __hash__(self) -> int:
        return hash((RenderRunner, self.scenes.size))


@dataclass(frozen=True)
class CompareJob:
    """One render against its photograph, by reference: the workspace's object store (a worker reads it;
    past one machine, on a shared file system), the photograph's image and clipped-mask objects, the
    render's object, the colour matrix (None: uncalibrated), the shot's configuration, whether to align
    first, and one yarn period in pixels (`yarn_scale_px`: the scale of `compare.texture`'s metrics; None:
    without them). The coordinator stores what comes back."""

    objects: str
    photo: str
    clipped: str | None
    render: str
    matrix: tuple | None
    configuration: Configuration
    align: bool = False
    yarn_scale_px: float | None = None
    label: str = field(default="", compare=False)


@dataclass(frozen=True)
class CompareJobResult:
    metrics: dict  # the `compare.metrics.Metrics` fields, by name
    shift: tuple[float, float]
    photo: object  # the calibrated photograph, float32 H x W x 3
    maps: dict  # the error images (`compare.error_images`)
    seconds: float


def _black_photograph(photo, usable) -> str | None:
    """Why the photograph is black on its usable pixels, or None: its mean is not above zero by more than
    three standard errors (a frame of noise around black, or all zeros). A relative error against it is
    the render over nothing (a relative MSE of 1e9 and more), so the comparison is refused."""
    import numpy as np

    if not usable.any():
        return None  # `compare_images` says "no usable pixel"
    values = photo[usable]
    mean, spread = float(values.mean()), float(values.std())
    if mean > max(3.0 * spread / np.sqrt(values.size), 1e-12):
        return None
    return (f"the photograph is black on its {int(usable.sum())} usable pixels (mean {mean:.3g} in linear units,"
            " not above its noise): a relative error against it means nothing; check the shot's light and exposure")  # fmt: skip


def run_compare_job(job: CompareJob) -> CompareJobResult:
    """Compare one render with its calibrated photograph: metrics, the shift applied, the error images. What
    cannot be compared (sizes that differ, no usable pixel, a black photograph) is a `JobInputError`."""
    import time
    from dataclasses import asdict

    import numpy as np

    from calib.photograph import calibrated_photograph
    from catalog.object_store import ObjectStore
    from compare import MetricInputError, compare_images, error_images, phase_correlation_shift, shifted

    started = time.perf_counter()
    store = ObjectStore(job.objects, create=False)
    clipped = store.get(job.clipped)["Y"] > 0 if job.clipped else None
    photo, usable = calibrated_photograph(store.get(job.photo)["RGB"], clipped, job.matrix, job.configuration)
    channels = store.get(job.render)
    rendered = channels["RGB"].astype(np.float64)
    noise = channels["noise"].astype(np.float64) if "noise" in channels else None  # renders before 23 Dec: none
    if rendered.shape != photo.shape:
        raise JobInputError(f"shot {job.label}: render {rendered.shape[1]}x{rendered.shape[0]} and photograph "
                            f"{photo.shape[1]}x{photo.shape[0]} differ; render it again")  # fmt: skip
    black = _black_photograph(photo, usable)
    if black is not None:
        raise JobInputError(f"shot {job.label}: {black}")
    shift = phase_correlation_shift(photo, rendered) if job.align else (0.0, 0.0)
    if job.align:
        rendered = shifted(rendered, shift)
        noise = None if noise is None else shifted(noise, shift)
    try:
        metrics, flip_error = compare_images(photo, rendered, usable, yarn_scale_px=job.yarn_scale_px,
                                             render_noise=noise)  # fmt: skip
    except MetricInputError as error:
        raise JobInputError(f"shot {job.label}: {error}") from None
    maps = error_images(photo, rendered, usable, flip_error, epsilon=metrics.relative_epsilon)
    return CompareJobResult(asdict(metrics), (float(shift[0]), float(shift[1])),
                            np.ascontiguousarray(photo, dtype=np.float32), maps, time.perf_counter() - started)  # fmt: skip
