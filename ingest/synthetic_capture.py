"""A simple simulated camera: linear scene RGB -> Bayer mosaic at an exposure, with black level and noise.

Used by the test fixtures and the demo session to write DNGs whose expected
decoding is known: digital number = black_c + gain * exposure_factor * scene_c,
exposure_factor = (ISO / 100) * t / N^2, plus optional shot and read noise.
"""

from __future__ import annotations

import math

import numpy as np

from ingest.dng_writer import cfa_channel_map


def exposure_factor(iso: float, exposure_s: float, f_number: float) -> float:
    """Relative sensor signal of an exposure: ISO gain x shutter time x aperture area."""
    return (iso / 100.0) * exposure_s / f_number**2


def mosaic_from_linear(
    scene_rgb: np.ndarray,
    *,
    cfa_pattern: str = "RGGB",
    black_levels: tuple[int, int, int, int] = (512, 512, 512, 512),
    white_level: int = 16383,
    gain: float = 1.0,
    read_noise_dn: float = 0.0,
    shot_noise: bool = False,
    electrons_per_dn: float = 1.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Sample `scene_rgb` (H x W x 3, linear, even sizes) through a CFA into a uint16 mosaic.

    `gain` maps scene values to digital numbers above black (include the
    exposure factor in it). Values clip at `white_level`, as a sensor does.
    Shot noise is Poisson in electrons, `electrons_per_dn` of them per digital number.
    """
    height, width, _ = scene_rgb.shape
    channel = np.tile(cfa_channel_map(cfa_pattern), (height // 2, width // 2))
    black = np.tile(np.asarray(black_levels, dtype=np.float64).reshape(2, 2), (height // 2, width // 2))
    signal = np.take_along_axis(scene_rgb.astype(np.float64), channel[..., None], axis=2)[..., 0] * gain
    if shot_noise or read_noise_dn:
        rng = rng or np.random.default_rng(0)
        if shot_noise:  # Poisson in electrons; a real 14-bit sensor holds about 4 electrons per DN at base ISO
            signal = rng.poisson(np.maximum(signal, 0) * electrons_per_dn) / electrons_per_dn
        if read_noise_dn:
            signal = signal + rng.normal(0.0, read_noise_dn, signal.shape)
    return np.clip(np.rint(black + signal), 0, white_level).astype(np.uint16)


def weave_scene(height: int, width: int, albedo: tuple[float, float, float], light_azimuth_deg: float) -> np.ndarray:
    """A shaded plain-weave texture (not a render): yarns along x and y alternating over/under, lit from an
    azimuth. A photograph-like test scene without a chart in it."""
    y, x = np.mgrid[0:height, 0:width] / 24.0
    warp_on_top = (np.floor(x) + np.floor(y)) % 2 == 0
    across = np.where(warp_on_top, x % 1.0, y % 1.0)
    profile = np.sin(np.pi * across)
    azimuth = math.radians(light_azimuth_deg)
    facing = np.where(warp_on_top, math.cos(azimuth), math.sin(azimuth))
    shade = 0.35 + 0.55 * profile * (0.6 + 0.4 * np.abs(facing))
    highlight = 0.25 * profile**8 * np.abs(facing)
    return shade[..., None] * np.asarray(albedo) + highlight[..., None]
