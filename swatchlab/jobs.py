"""Render and comparison jobs as pure data, and the functions any worker runs on them: what to render
(`RenderJob`, its content address `RenderJob.key`, `run_render_job`), and what to compare
(`CompareJob`, `run_compare_job`).

A job holds everything its result depends on: the configuration, the model,
the fiber parameters, the quality, resolution, fabric, seed, and the sample
budget (spp, or a target noise with its caps). It reads no catalogue and
writes nothing: the coordinator (`render_jobs.render_session`) alone does. The
key is the SHA-256 of the job's canonical JSON with the contents (not the
names) of the files it reads, this swatchlab's version and the Mitsuba variant
asked for: the same inputs give the same key, so a re-run finds its results.
Renders are deterministic for a seed, across processes and thread counts
(tested), so a job run twice gives the same bytes.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

from configuration import Configuration, parameters_as_lists


@dataclass(frozen=True)
class RenderJob:
    configuration: Configuration
    model: str
    parameters: dict
    quality: str
    resolution: tuple[int, int]
    fabric: object  # a preset name, a traced-fiber file (Path), or a render_backend.geometry.voxel_grid.ScannedFabric
    seed: int = 0
    spp: int | None = None  # None: the quality's (or, with a target noise, as many as it takes)
    target_noise: float | None = None
    max_spp: int | None = None  # target-noise caps
    max_seconds: float | None = None
    label: str = field(default="", compare=False)  # for messages only (the shot's file); not part of the key

    def key(self) -> str:
        """The content address of the job's result (hex SHA-256)."""
        from swatchlab import __version__

        description = {
            "kind": "render",
            "swatchlab": __version__,
            "variant": os.environ.get("SWATCHLAB_VARIANT"),
            "configuration": self.configuration.to_dict(),
            "model": self.model,
            "parameters": parameters_as_lists(self.parameters),
            "quality": self.quality,
            "resolution": list(self.resolution),
            "fabric": _fabric_identity(self.fabric),
            "seed": self.seed,
            "spp": self.spp,
            "target_noise": self.target_noise,
            "max_spp": self.max_spp,
            "max_seconds": self.max_seconds,
        }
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


def _fabric_identity(fabric) -> dict:
    from render_backend.geometry.voxel_grid import ScannedFabric

    if isinstance(fabric, str):
        return {"preset": fabric}
    if isinstance(fabric, ScannedFabric):
        return {"scan": [_file_digest(fabric.density), _file_digest(fabric.orientation)],
                "fiber_radius_m": fabric.fiber_radius_m}  # fmt: skip
    return {"traced": _file_digest(Path(fabric))}


_SCENES: dict = {}  # per worker process: shots under one camera share a built scene (only the light moves)


def run_render_job(job: RenderJob):
    """Render one job (a `RenderResult` without its halves, which only a fit needs); pure up to the
    process-local scene cache, which changes no pixel."""
    from render_backend.render import render

    result = render(job.configuration, job.model, job.parameters, job.quality, resolution=tuple(job.resolution),
                    fabric=job.fabric, seed=job.seed, spp=job.spp, target_noise=job.target_noise,
                    max_spp=job.max_spp, max_seconds=job.max_seconds, scenes=_SCENES)  # fmt: skip
    if len(_SCENES) > 8:  # a worker serving many cameras keeps only the newest scenes
        for stale in list(_SCENES)[:-8]:
            del _SCENES[stale]
    return replace(result, halves=None)


@dataclass(frozen=True)
class CompareJob:
    """One render against its photograph, by reference: the workspace's object store (a worker reads it;
    past one machine, on a shared file system), the photograph's image and clipped-mask objects, the
    render's object, the colour matrix (None: uncalibrated), the shot's configuration, and whether to
    align first. The coordinator stores what comes back."""

    objects: str
    photo: str
    clipped: str | None
    render: str
    matrix: tuple | None
    configuration: Configuration
    align: bool = False
    label: str = field(default="", compare=False)


@dataclass(frozen=True)
class CompareJobResult:
    metrics: dict  # the `compare.ComparisonMetrics` fields
    shift: tuple[float, float]
    photo: object  # the calibrated photograph, float32 H x W x 3
    maps: dict  # the error images (`compare.error_images`)
    seconds: float


def run_compare_job(job: CompareJob) -> CompareJobResult:
    """Compare one render with its calibrated photograph: metrics, the shift applied, the error images."""
    import time
    from dataclasses import asdict

    import numpy as np

    from catalog.object_store import ObjectStore
    from compare import compare_images, error_images, phase_correlation_shift, shifted
    from swatchlab.sessions.photos import calibrate

    started = time.perf_counter()
    store = ObjectStore(job.objects, create=False)
    clipped = store.get(job.clipped)["Y"] > 0 if job.clipped else None
    photo, usable = calibrate(store.get(job.photo)["RGB"], clipped, job.matrix, job.configuration)
    rendered = store.get(job.render)["RGB"].astype(np.float64)
    if rendered.shape != photo.shape:
        raise ValueError(f"shot {job.label}: render {rendered.shape[1]}x{rendered.shape[0]} and photograph "
                         f"{photo.shape[1]}x{photo.shape[0]} differ; render it again")  # fmt: skip
    shift = phase_correlation_shift(photo, rendered) if job.align else (0.0, 0.0)
    if job.align:
        rendered = shifted(rendered, shift)
    metrics, flip_error = compare_images(photo, rendered, usable)
    maps = error_images(photo, rendered, usable, flip_error, epsilon=metrics.relative_epsilon)
    return CompareJobResult(asdict(metrics), (float(shift[0]), float(shift[1])),
                            np.ascontiguousarray(photo, dtype=np.float32), maps, time.perf_counter() - started)  # fmt: skip
