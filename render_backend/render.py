"""Render a shot's configuration with an appearance model: `render(configuration, model, parameters, quality)`.

The scene holds the sensor, the point light and what of the sample the camera
sees (`visibility`), as the model represents it (curves, or a voxel grid);
models register in `models.registry.MODELS`, quality presets in
`quality.QUALITIES`. A plain render is two independent halves (their
difference is the noise estimate); a target-noise render adds rounds until the
estimate meets the target.
"""

from __future__ import annotations

import math
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from configuration import Configuration
from configuration.sample_region import sample_region_mask
from render_backend.geometry.voxel_grid import ScannedFabric
from render_backend.noise import relative_noise
from render_backend.quality import Quality, quality_preset
from render_backend.scene import build_scene, move_light
from render_backend.visibility import sample_fibers, scanned_grid


@dataclass(frozen=True)
class RenderResult:
    """A linear RGB render (float32, H x W x 3) and how it was made."""

    image: np.ndarray
    model: str
    parameters: dict
    quality: str
    spp: int
    seed: int
    seconds: float
    noise: float  # relative RMS noise of the sample region (`relative_noise`), from the two halves
    fibers_kept: int
    control_points: int  # the scene's size: total fiber length over the control-point spacing
    variant: str
    halves: tuple[np.ndarray, np.ndarray] | None = None  # the two independent half-sample renders

    def squared_error(self, reference: np.ndarray, usable: np.ndarray) -> float:
        """Mean over the usable pixels and channels of (h1 - T)(h2 - T): the squared error of the
        *expected* render against `reference`, without the render's own noise (which a plain
        (image - T)^2 adds). It can dip below zero by noise when the render is near exact."""
        first, second = self.halves
        weight = usable.astype(np.float64)[..., None]
        pixels = float(usable.sum())
        product = (first.astype(np.float64) - reference) * (second.astype(np.float64) - reference)
        return float((weight * product).sum() / (3 * pixels)) if pixels else float("nan")


TARGET_NOISE_MAX_SPP = 4096  # a target-noise render's default cap


def _round_seed(seed: int, round_index: int, half: int) -> int:
    """The sampler seed of one half of one round: round 0 is a plain render's (2 seed + half); later
    rounds draw fresh sequences."""
    return (2 * seed + half + 2 * round_index * 1_000_003) % 2**32






















def render(
    configuration: Configuration,
    model: str,
    parameters: dict,
    quality: str | Quality,
    *,
    resolution: tuple[int, int],
    fabric: str | Path | ScannedFabric,
    seed: int = 0,
    spp: int | None = None,
    geometry_seed: int = 0,
    cull: bool = True,
    scenes: dict | None = None,
    target_noise: float | None = None,
    max_spp: int | None = None,
    max_seconds: float | None = None,
) -> RenderResult:
    """Render `configuration` with `model` ('fiber'), fiber `parameters` (manifest names), at `resolution`
    (width, height). `fabric` is a preset name (str), a traced-fiber file (Path), or a CT scan
    (`ScannedFabric`: the volume models only, at the scan's own voxel size). `seed` drives the
    Monte Carlo samples, `geometry_seed` the procedural fabric (one fabric, whatever is rendered of it).
    `cull=False` builds the whole sample (for checking that culling changes nothing visible). `scenes`, a
    dict the caller keeps across calls, lets shots that differ only in their light share one built scene.

    With `target_noise` (relative RMS noise of the sample region, e.g. 0.02) it renders in rounds until
    the estimate from the two independent halves is at or below it, or `max_spp` (default
    TARGET_NOISE_MAX_SPP) or `max_seconds` is reached; `spp` is then the first round's. The result
    records the noise and spp it reached."""
    from render_backend.mitsuba_setup import load_mitsuba
    from render_backend.models.registry import MODELS, appearance_model

    spec = appearance_model(model)
    if configuration.sample is None:
        raise ValueError("render: the configuration has no sample placement (a chart shot?)")
    quality = quality if isinstance(quality, Quality) else quality_preset(quality)
    scanned = isinstance(fabric, ScannedFabric)
    if scanned and spec.grid_shapes is None:
        able = ", ".join(name for name, m in MODELS.items() if m.grid_shapes is not None)
        raise ValueError(f"model {model!r} needs fiber curves; a scanned grid renders with {able}")
    spp = spp or quality.spp
    if spp < 2:
        raise ValueError(f"spp {spp}: expected at least 2 (the noise estimate needs two half renders)")
    mi = load_mitsuba()
    import drjit as dr

    started = time.perf_counter()
    # Shots that share camera, sample, fabric and model differ only in their light: one scene serves them.
    key = (model, str(fabric), repr(sorted(parameters.items())), resolution, quality, spp // 2,
           configuration.camera, configuration.sample, geometry_seed, cull, mi.variant())  # fmt: skip
    if scenes is not None and key in scenes:
        scene, fibers = scenes[key]
        move_light(mi, scene, configuration.light)
    else:
        with tempfile.TemporaryDirectory(prefix="swatchlab-scene-") as folder:  # curve files live until loaded
            if scanned:
                fibers = None
                grid = scanned_grid(configuration, fabric, resolution, cull=cull)
                shapes = spec.grid_shapes(mi, grid, parameters, quality)
            else:
                fibers = sample_fibers(configuration, fabric, resolution, quality, seed=geometry_seed, cull=cull)
                shapes = spec.build_shapes(mi, fibers, parameters, Path(folder), quality)
            scene = build_scene(mi, configuration, shapes, resolution, quality, spp // 2, integrator=spec.integrator)
        if scenes is not None:
            scenes[key] = (scene, fibers)
    region = sample_region_mask(configuration, resolution)
    cap = max_spp or TARGET_NOISE_MAX_SPP
    sums = [np.zeros((resolution[1], resolution[0], 3)), np.zeros((resolution[1], resolution[0], 3))]
    per_half, done, round_index = spp // 2, 0, 0
    while True:
        for half in range(2):
            image = mi.render(scene, seed=_round_seed(seed, round_index, half), spp=per_half)
            dr.sync_thread()
            sums[half] += per_half * np.array(image, dtype=np.float64)
        done += per_half
        halves = [(total / done).astype(np.float32) for total in sums]
        noise = relative_noise(halves[0], halves[1], region)
        if target_noise is None or noise <= target_noise or 2 * done >= cap:
            break
        if max_seconds is not None and time.perf_counter() - started >= max_seconds:
            break
        # Noise falls as 1/sqrt(spp): aim 5% past the target's spp, at most 16 times this round's total.
        wanted = math.ceil(done * min((noise / target_noise) ** 2 * 1.05, 16.0))
        per_half = max(1, min(wanted, cap // 2) - done)
        round_index += 1
    image = 0.5 * (halves[0] + halves[1])
    seconds = time.perf_counter() - started
    return RenderResult(
        image=np.ascontiguousarray(image),
        model=model,
        parameters=dict(parameters),
        quality=quality.name,
        spp=2 * done,
        seed=seed,
        seconds=seconds,
        noise=noise,
        fibers_kept=fibers.count if fibers else 0,
        control_points=len(fibers.points) if fibers else 0,
        variant=mi.variant(),
        halves=(halves[0], halves[1]),
    )
