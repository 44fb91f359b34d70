"""Render jobs as pure data: what to render (`RenderJob`), its content address (`RenderJob.key`), and the
function any worker runs on it (`run_render_job`).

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
from dataclasses import dataclass, field
from pathlib import Path

from configuration import Configuration, parameters_as_lists


@dataclass(frozen=True)
class RenderJob:
    configuration: Configuration
    model: str
    parameters: dict
    quality: str
    resolution: tuple[int, int]
    fabric: object  # a preset name, a traced-fiber file (Path), or a render_backend.voxel_grid.ScannedFabric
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
    from render_backend.voxel_grid import ScannedFabric

    if isinstance(fabric, str):
        return {"preset": fabric}
    if isinstance(fabric, ScannedFabric):
        return {"scan": [_file_digest(fabric.density), _file_digest(fabric.orientation)],
                "fiber_radius_m": fabric.fiber_radius_m}  # fmt: skip
    return {"traced": _file_digest(Path(fabric))}


@dataclass(frozen=True)
class RenderJobResult:
    """What a render job sends back: the image and how it was made (`RenderResult` less its halves)."""

    image: object  # float32 H x W x 3
    model: str
    parameters: dict
    quality: str
    spp: int
    seconds: float
    noise: float
    fibers_kept: int
    control_points: int
    variant: str
    target_noise: float | None


_SCENES: dict = {}  # per worker process: shots under one camera share a built scene (only the light moves)


def run_render_job(job: RenderJob) -> RenderJobResult:
    """Render one job; pure up to the process-local scene cache, which changes no pixel."""
    from render_backend.render import render

    result = render(job.configuration, job.model, job.parameters, job.quality, resolution=tuple(job.resolution),
                    fabric=job.fabric, seed=job.seed, spp=job.spp, target_noise=job.target_noise,
                    max_spp=job.max_spp, max_seconds=job.max_seconds, scenes=_SCENES)  # fmt: skip
    if len(_SCENES) > 8:  # a worker serving many cameras keeps only the newest scenes
        for stale in list(_SCENES)[:-8]:
            del _SCENES[stale]
    fields = {name: getattr(result, name) for name in RenderJobResult.__dataclass_fields__ if name != "target_noise"}
    return RenderJobResult(**fields, target_noise=job.target_noise)
