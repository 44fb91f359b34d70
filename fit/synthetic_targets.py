"""Fit targets rendered from known parameters: the recovery tests' and the convergence benchmark's photographs.

The configurations are those of a goniometric apparatus that identify every
fiber parameter: a camera at two elevations, the light in front (R lobe),
grazing, and under the unbacked sample (TT lobe: C_TT, beta_TT, gamma_TT are
invisible from above alone). The targets are rendered at many samples per
pixel with a Monte Carlo seed the fit never uses, on the same fabric geometry.
"""

from __future__ import annotations

import math

import numpy as np

from configuration import Camera, Configuration, Light, SamplePlacement, Spectrum
from fit.targets import FitTarget

# Fiber parameters the recovery tests and the convergence benchmark render their targets with: each
# parameter well away from the cotton preset the fits start from.
KNOWN_PARAMETERS = {"c_r": (0.15, 0.12, 0.1), "beta_r_deg": 4.0, "c_tt": (0.7, 0.5, 0.3), "beta_tt_deg": 25.0,
                    "gamma_tt_deg": 15.0}  # fmt: skip
# (camera elevation, light azimuth, light elevation) in degrees; the camera looks along +y.
APPARATUS = (
    (60, 90, 60),
    (60, 90, 20),
    (60, -90, 45),
    (60, 0, 30),
    (60, 90, -40),
    (60, 45, -60),
    (35, 90, -20),
    (35, -90, -50),
)


def apparatus_configuration(camera_elevation_deg: float, light_azimuth_deg: float, light_elevation_deg: float,
                            *, distance_m: float = 0.08, fov_deg: float = 6.0) -> Configuration:  # fmt: skip
    """A camera `distance_m` from a 5 cm sample's centre and a point light 10 cm from it (negative
    elevation: under the sample, seen through it)."""
    e = math.radians(camera_elevation_deg)
    camera = Camera((0.0, -distance_m * math.cos(e), distance_m * math.sin(e)), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0),
                    fov_deg)  # fmt: skip
    a, b = math.radians(light_azimuth_deg), math.radians(light_elevation_deg)
    light = Light((0.1 * math.cos(b) * math.cos(a), 0.1 * math.cos(b) * math.sin(a), 0.1 * math.sin(b)),
                  Spectrum("d65"), 0.01)  # fmt: skip
    return Configuration(camera=camera, light=light, sample=SamplePlacement(size_m=(0.05, 0.05)))


def synthetic_targets(
    truth: dict,
    fabric: str,
    *,
    apparatus=APPARATUS,
    resolution: tuple[int, int] = (32, 24),
    spp: int = 1024,
    quality: str = "preview",
    seed: int = 10_000,
    model: str = "fiber",
    geometry_seed: int = 0,
) -> list[FitTarget]:
    """One target per apparatus configuration, rendered by `model` with `truth` at `spp` (seed far from a
    fit's) on the fabric of `geometry_seed` (another than the fit's: a photograph's fibers lie elsewhere); the
    configurations share the camera's scene through a `SceneCache` of this call's. Each target carries its
    yarn period in pixels (the fabric preset's yarn spacing)."""
    from configuration.sample_region import sample_region_mask
    from render_backend.geometry.fabric_presets import preset
    from render_backend.render import render
    from render_backend.scene_cache import SceneCache
    from render_backend.settings import RenderSettings

    targets = []
    scenes = SceneCache()
    for index, angles in enumerate(apparatus):
        configuration = apparatus_configuration(*angles)
        settings = RenderSettings(quality, spp=spp, seed=seed + index, geometry_seed=geometry_seed)
        result = render(configuration, model, truth, settings, resolution=resolution, fabric=fabric, scenes=scenes)
        weight = sample_region_mask(configuration, resolution).astype(np.float64)
        period = configuration.yarn_period_px(resolution[0], preset(fabric).weave.yarn_spacing_m)
        targets.append(FitTarget(configuration, result.image.astype(np.float64), weight, name=f"config {angles}",
                                 yarn_period_px=period))  # fmt: skip
    return targets
