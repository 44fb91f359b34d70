"""Render a shot's configuration with an appearance model: `render(configuration, model, parameters, settings)`.

The scene holds the sensor, the point light and what of the sample the camera
sees (`visibility`), as the model represents it (curves, or a voxel grid);
models register in `models.registry.MODELS`, quality presets in
`quality.QUALITIES`. A plain render is two independent halves (their
difference is the noise estimate); a target-noise render adds rounds until the
estimate meets the target. How to render (quality, sample budget, seeds) is one
`settings.RenderSettings`; built scenes are reused through a `scene_cache.SceneCache`
the caller owns.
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
from render_backend.scene import build_scene, move_light
from render_backend.scene_cache import SceneCache, SceneKey, canonical_parameters, fabric_identity
from render_backend.settings import TARGET_NOISE_MAX_SPP, RenderSettings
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
    # Half the halves' difference (float32, H x W x 3): one draw of the image's Monte Carlo noise, with the
    # image's noise variance per value and uncorrelated with it; what a texture statistic subtracts.
    noise_image: np.ndarray | None = None

    def squared_error(self, reference: np.ndarray, usable: np.ndarray) -> float:
        """Mean over the usable pixels and channels of (h1 - T)(h2 - T): the squared error of the
        *expected* render against `reference`, without the render's own noise (which a plain
        (image - T)^2 adds). It can dip below zero by noise when the render is near exact."""
        first, second = self.halves
        weight = usable.astype(np.float64)[..., None]
        pixels = float(usable.sum())
        product = (first.astype(np.float64) - reference) * (second.astype(np.float64) - reference)
        return float((weight * product).sum() / (3 * pixels)) if pixels else float("nan")


def _round_seed(seed: int, round_index: int, half: int) -> int:
    """The sampler seed of one half of one round: round 0 is a plain render's (2 seed + half); later
    rounds draw fresh sequences."""
    return (2 * seed + half + 2 * round_index * 1_000_003) % 2**32


def render(
    configuration: Configuration,
    model: str,
    parameters: dict,
    settings: RenderSettings,
    *,
    resolution: tuple[int, int],
    fabric: str | Path | ScannedFabric,
    cull: bool = True,
    scenes: SceneCache | None = None,
) -> RenderResult:
    """Render `configuration` with `model` ('fiber'), fiber `parameters` (manifest names), at `resolution`
    (width, height), as `settings` says (quality, sample budget, seeds: `RenderSettings`). `fabric` is a
    preset name (str), a traced-fiber file (Path), or a CT scan (`ScannedFabric`: the volume models only,
    at the scan's own voxel size). `cull=False` builds the whole sample (for checking that culling changes
    nothing visible). `scenes`, a `SceneCache` the caller owns, lets shots that differ only in their light
    share one built scene (a hit changes no pixel).

    With `settings.target_noise` (relative RMS noise of the sample region, e.g. 0.02) it renders in rounds
    until the estimate from the two independent halves is at or below it, or `settings.max_spp` (default
    `render_backend.settings.TARGET_NOISE_MAX_SPP`) or `settings.max_seconds` is reached (the clock
    from the start, scene building included; each round is cut to what the last round's pace says fits in the
    time left); `settings.spp` is then the first round's. The result records the noise and spp it reached."""
    from render_backend.mitsuba_setup import load_mitsuba
    from render_backend.models.registry import MODELS, appearance_model

    spec = appearance_model(model)
    if configuration.sample is None:
        raise ValueError("render: the configuration has no sample placement (a chart shot?)")
    if isinstance(fabric, ScannedFabric) and spec.grid_shapes is None:
        able = ", ".join(name for name, m in MODELS.items() if m.grid_shapes is not None)
        raise ValueError(f"model {model!r} needs fiber curves; a scanned grid renders with {able}")
    mi = load_mitsuba()
    started = time.perf_counter()
    # Shots that share camera, sample, fabric and model differ only in their light: one scene serves them.
    key = SceneKey(model=model, fabric=fabric_identity(fabric), parameters=canonical_parameters(parameters),
                   resolution=tuple(resolution), quality=settings.preset, sampler_spp=settings.first_spp // 2,
                   camera=configuration.camera, sample=configuration.sample, geometry_seed=settings.geometry_seed,
                   cull=cull, variant=mi.variant())  # fmt: skip
    scene, fibers = _scene(mi, spec, key, configuration, parameters, fabric, scenes)
    region = sample_region_mask(configuration, resolution)
    halves, noise, spp = _rounds(mi, scene, settings, region, resolution, started)
    image = 0.5 * (halves[0] + halves[1])
    seconds = time.perf_counter() - started
    return RenderResult(
        image=np.ascontiguousarray(image),
        model=model,
        parameters=dict(parameters),
        quality=settings.quality_name,
        spp=spp,
        seed=settings.seed,
        seconds=seconds,
        noise=noise,
        fibers_kept=fibers.count if fibers else 0,
        control_points=len(fibers.points) if fibers else 0,
        variant=mi.variant(),
        halves=(halves[0], halves[1]),
        noise_image=np.ascontiguousarray(0.5 * (halves[0] - halves[1]), dtype=np.float32),
    )


def _scene(mi, spec, key: SceneKey, configuration: Configuration, parameters: dict, fabric, scenes: SceneCache | None):
    """(scene, sampled fibers or None for a scan): `scenes`'s under `key`, its light moved to this
    configuration's, or built (and kept in `scenes`)."""
    found = scenes.get(key) if scenes is not None else None
    if found is not None:
        scene, fibers = found
        move_light(mi, scene, configuration.light)
        return scene, fibers
    quality, resolution = key.quality, key.resolution
    with tempfile.TemporaryDirectory(prefix="swatchlab-scene-") as folder:  # curve files live until loaded
        if isinstance(fabric, ScannedFabric):
            fibers = None
            grid = scanned_grid(configuration, fabric, resolution, cull=key.cull)
            shapes = spec.grid_shapes(mi, grid, parameters, quality)
        else:
            fibers = sample_fibers(configuration, fabric, resolution, quality, seed=key.geometry_seed, cull=key.cull)
            shapes = spec.build_shapes(mi, fibers, parameters, Path(folder), quality)
        scene = build_scene(mi, configuration, shapes, resolution, quality, key.sampler_spp, integrator=spec.integrator)
    if scenes is not None:
        scenes.put(key, (scene, fibers))
    return scene, fibers


def _rounds(mi, scene, settings: RenderSettings, region: np.ndarray, resolution: tuple[int, int], started: float):
    """(the two half images, their relative noise, the spp rendered): one round of two independent halves,
    then, with a target noise, more rounds until it is met or a cap is reached."""
    import drjit as dr

    cap = settings.max_spp or TARGET_NOISE_MAX_SPP
    target = settings.target_noise
    sums = [np.zeros((resolution[1], resolution[0], 3)), np.zeros((resolution[1], resolution[0], 3))]
    per_half, done, round_index = settings.first_spp // 2, 0, 0
    while True:
        round_started = time.perf_counter()
        for half in range(2):
            image = mi.render(scene, seed=_round_seed(settings.seed, round_index, half), spp=per_half)
            dr.sync_thread()
            sums[half] += per_half * np.array(image, dtype=np.float64)
        seconds_per_spp = (time.perf_counter() - round_started) / per_half  # of one spp in each half
        done += per_half
        halves = [(total / done).astype(np.float32) for total in sums]
        noise = relative_noise(halves[0], halves[1], region)
        if target is None or noise <= target or 2 * done >= cap:
            break
        # Noise falls as 1/sqrt(spp): aim 5% past the target's spp, at most 16 times this round's total.
        wanted = math.ceil(done * min((noise / target) ** 2 * 1.05, 16.0))
        per_half = max(1, min(wanted, cap // 2) - done)
        if settings.max_seconds is not None:
            # The time cap sizes the round too, at the last round's pace (the first's includes compiling its
            # kernels, so it errs short): a round that would end past the cap is cut to what fits, and none
            # is started when not one more sample per pixel fits.
            left = settings.max_seconds - (time.perf_counter() - started)
            fits = math.floor(left / seconds_per_spp) if seconds_per_spp > 0 else per_half
            if fits < 1:
                break
            per_half = min(per_half, fits)
        round_index += 1
    return halves, noise, 2 * done
