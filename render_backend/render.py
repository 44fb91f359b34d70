"""Render a shot's configuration with an appearance model: `render(configuration, model, parameters, quality)`.

A scene holds only what the configuration needs: the sensor, the point light,
and the fibers of the part of the sample that the camera sees (plus a margin
for shadows and multiple scattering), as the model represents them (curves, or
a voxel grid). Models register in `appearance_models.MODELS`, quality presets
in QUALITIES.
"""

from __future__ import annotations

import math
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from configuration import Configuration, Light, Spectrum
from configuration.sample_region import sample_region_mask
from render_backend.fabric_geometry import Fibers, Region, generate_fabric, load_fibers
from render_backend.fabric_presets import preset
from render_backend.light_spectrum import VISIBLE_NM, spectral_power
from render_backend.scene_units import intensity_to_scene, to_scene
from render_backend.voxel_grid import ScannedFabric, VoxelGrid


@dataclass(frozen=True)
class Quality:
    """A point on the speed/accuracy curve: samples per pixel, path depth, share of fibers kept, and the
    volume models' voxel size and densest voxel (optical depth across one voxel; denser ones are capped:
    they are opaque either way, and Mitsuba's media take one majorant, the densest voxel's, for the
    whole grid)."""

    name: str
    spp: int
    max_depth: int
    fiber_density: float
    voxel_size_m: float
    max_voxel_optical_depth: float | None


QUALITIES: dict[str, Quality] = {
    q.name: q
    for q in (
        Quality("preview", spp=16, max_depth=6, fiber_density=0.25, voxel_size_m=100e-6, max_voxel_optical_depth=2.0),
        Quality("standard", spp=64, max_depth=12, fiber_density=0.5, voxel_size_m=50e-6, max_voxel_optical_depth=4.0),
        Quality("final", spp=256, max_depth=24, fiber_density=1.0, voxel_size_m=25e-6, max_voxel_optical_depth=8.0),
    )
}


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


def relative_noise(first: np.ndarray, second: np.ndarray, region: np.ndarray | None = None) -> float:
    """The relative RMS noise of the mean of two independent renders, from their difference: the image's
    per-value variance is E[(first - second)^2] / 4. Over `region` (the sample region) where it holds
    lit pixels, else over all lit pixels; 0 for a black image."""
    image = 0.5 * (first + second)
    lit = image.mean(axis=2) > 0
    pixels = lit & region if region is not None and (lit & region).any() else lit
    mean = float(image[pixels].mean()) if pixels.any() else 0.0
    if mean <= 0:
        return 0.0
    difference = first[pixels].astype(np.float64) - second[pixels]
    return float(np.sqrt(np.mean(difference**2)) / 2 / mean)


def quality_preset(name: str) -> Quality:
    try:
        return QUALITIES[name]
    except KeyError:
        raise ValueError(f"quality {name!r}: expected one of {', '.join(QUALITIES)}") from None


def _camera_rays(configuration: Configuration, resolution: tuple[int, int], samples: int = 9):
    """World-space rays through a grid of points spanning the image (corners and edges included)."""
    camera = configuration.camera
    position, forward, right, true_up = camera.basis()
    width, height = resolution
    half_w = math.tan(math.radians(camera.fov_deg) / 2)
    half_h = half_w * height / width
    u, v = np.meshgrid(np.linspace(-1, 1, samples), np.linspace(-1, 1, samples))
    directions = forward + (u.ravel()[:, None] * half_w) * right + (v.ravel()[:, None] * half_h) * true_up
    return position, directions / np.linalg.norm(directions, axis=1, keepdims=True)


def visible_region(configuration: Configuration, resolution: tuple[int, int]) -> Region:
    """The part of the z = 0 plane the camera sees, in the sample's own (rotated) frame, clipped to the sample."""
    sample = configuration.sample
    half_w, half_h = sample.size_m[0] / 2, sample.size_m[1] / 2
    whole = Region(-half_w, half_w, -half_h, half_h)
    origin, directions = _camera_rays(configuration, resolution)
    down = directions[:, 2] < -1e-9
    if not down.all():
        return whole  # the view reaches the horizon: anything may be seen
    t = -origin[2] / directions[:, 2]
    hits = origin[:2] + t[:, None] * directions[:, :2]
    angle = -math.radians(sample.rotation_deg)
    c, s = math.cos(angle), math.sin(angle)
    local = hits @ np.array([[c, -s], [s, c]]).T
    seen = Region(local[:, 0].min(), local[:, 0].max(), local[:, 1].min(), local[:, 1].max())
    return seen.intersection(whole)


def light_rgb(spectrum: Spectrum) -> tuple[float, float, float]:
    """A light spectrum as linear Rec.709 RGB, scaled so that D65 is (1, 1, 1)."""
    from render_backend.mitsuba_setup import load_mitsuba

    mi = load_mitsuba()
    if spectrum.kind == "d65":
        return (1.0, 1.0, 1.0)
    values = spectral_power(mi, spectrum, VISIBLE_NM)
    rgb = np.array(mi.spectrum_list_to_srgb(list(VISIBLE_NM), list(values), bounded=False))
    d65_values = spectral_power(mi, Spectrum("d65"), VISIBLE_NM)
    d65 = np.array(mi.spectrum_list_to_srgb(list(VISIBLE_NM), list(d65_values), bounded=False))
    rgb = rgb / d65
    luminance = 0.2126 * rgb[0] + 0.7152 * rgb[1] + 0.0722 * rgb[2]
    return tuple(float(v) for v in rgb / luminance)


def light_intensity(light: Light) -> list[float]:
    """The point light's RGB intensity (W/sr per channel, D65 = equal)."""
    return [v * light.intensity_w_sr for v in light_rgb(light.spectrum)]


def move_light(mi, scene, light: Light) -> None:
    """Put a built scene's point light where (and as bright as) `light` says; the kernels stay compiled."""
    values = mi.traverse(scene)
    values["light.position"] = mi.Point3f([to_scene(v) for v in light.position])
    values["light.intensity.value"] = mi.Color3f([intensity_to_scene(v) for v in light_intensity(light)])
    values.update()


def sample_fibers(
    configuration: Configuration,
    fabric: str | Path,
    resolution: tuple[int, int],
    quality: Quality,
    *,
    seed: int = 0,
    cull: bool = True,
) -> Fibers:
    """The fibers a configuration needs: those in the visible region plus a margin, in world space.
    `fabric` is a preset name (str) or a traced-fiber file (Path)."""
    sample = configuration.sample
    whole = Region(-sample.size_m[0] / 2, sample.size_m[0] / 2, -sample.size_m[1] / 2, sample.size_m[1] / 2)
    region = visible_region(configuration, resolution) if cull else whole
    if isinstance(fabric, str):
        weave = preset(fabric).weave
        margin = 3 * weave.yarn_spacing_m + 4 * weave.thickness_m
        fibers = generate_fabric(
            weave, region.grown(margin).intersection(whole), seed=seed, density=quality.fiber_density
        )
    else:
        traced = load_fibers(fabric)
        margin = 4 * float(np.ptp(traced.points[:, 2])) + 1e-3
        fibers = traced.clipped(region.grown(margin).intersection(whole))
    return fibers.rotated(sample.rotation_deg)


def scanned_grid(configuration: Configuration, scan: ScannedFabric, resolution: tuple[int, int], *,
                 cull: bool = True) -> VoxelGrid:  # fmt: skip
    """The part of a scanned grid a configuration needs (the visible region plus a margin of four times the
    scan's thickness, as for traced fibers), turned with the sample."""
    grid = scan.load()
    if cull:
        margin = 4 * float(grid.extent_m[2]) + 1e-3
        grid = grid.cropped(visible_region(configuration, resolution).grown(margin))
    return grid.rotated(configuration.sample.rotation_deg)


def build_scene(
    mi,
    configuration: Configuration,
    shapes: dict,
    resolution: tuple[int, int],
    quality: Quality,
    spp: int,
    *,
    integrator: str = "path",
    film: dict | None = None,
    intensity: dict | None = None,
):
    """The Mitsuba scene of a configuration: its camera, its point light, `shapes` (already in scene
    units, millimetres: `scene_units`). A fit passes `integrator="prb"` (path replay backpropagation:
    the same estimator, with gradients). `film` and `intensity` (plugin dicts, intensity in scene units)
    replace the linear-RGB film and the light's RGB intensity, e.g. for a spectral camera."""
    camera, light = configuration.camera, configuration.light
    origin, target = [to_scene(v) for v in camera.position], [to_scene(v) for v in camera.target]
    scene = {
        "type": "scene",
        "integrator": {"type": integrator, "max_depth": quality.max_depth},
        "sensor": {
            "type": "perspective",
            "fov": camera.fov_deg,
            "fov_axis": "x",
            "to_world": mi.ScalarTransform4f().look_at(origin=origin, target=target, up=camera.up),
            "film": film
            or {
                "type": "hdrfilm",
                "width": resolution[0],
                "height": resolution[1],
                "pixel_format": "rgb",
                "rfilter": {"type": "box"},
            },
            "sampler": {"type": "independent", "sample_count": spp},
        },
        "light": {
            "type": "point",
            "position": [to_scene(v) for v in light.position],
            "intensity": intensity or {"type": "rgb", "value": [intensity_to_scene(v) for v in light_intensity(light)]},
        },
        **shapes,
    }
    return mi.load_dict(scene)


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
    from render_backend.appearance_models import MODELS, appearance_model
    from render_backend.mitsuba_setup import load_mitsuba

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
