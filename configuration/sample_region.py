"""Which pixels of a configuration's image see the sample: the region a fit and a comparison use."""

from __future__ import annotations

import math

import numpy as np

from configuration.configuration import Configuration


def sample_region_mask(configuration: Configuration, resolution: tuple[int, int]) -> np.ndarray:
    """H x W booleans: the pixels whose centre ray meets the sample rectangle (the region a fit and a
    comparison use). Row 0 is the image's top, as in Mitsuba's film."""
    camera, sample = configuration.camera, configuration.sample
    width, height = resolution
    position = np.asarray(camera.position, float)
    centres = np.stack(np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5), axis=-1)
    directions = camera.ray_directions(resolution, centres)  # the pinhole renders use (principal point too)
    dz = directions[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(np.abs(dz) > 1e-12, -position[2] / dz, -1.0)
    hits = position[:2] + t[..., None] * directions[..., :2]
    angle = -math.radians(sample.rotation_deg)
    c, s = math.cos(angle), math.sin(angle)
    x, y = c * hits[..., 0] - s * hits[..., 1], s * hits[..., 0] + c * hits[..., 1]
    inside = (np.abs(x) <= sample.size_m[0] / 2) & (np.abs(y) <= sample.size_m[1] / 2)
    return inside & (t > 0)
