"""What of the sample a configuration needs: the part of it the camera sees, and the fibers or scan voxels there.

A scene holds only what its configuration requires: the fibers (or the part of
a scanned grid) in the visible region plus a margin for shadows and multiple
scattering, turned with the sample.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from configuration import Configuration
from render_backend.geometry.fabric_geometry import Fibers, Region, generate_fabric, load_fibers
from render_backend.geometry.fabric_presets import preset
from render_backend.geometry.voxel_grid import ScannedFabric, VoxelGrid
from render_backend.quality import Quality


def _camera_rays(configuration: Configuration, resolution: tuple[int, int], samples: int = 9):
    """World-space rays through a grid of points spanning the image (corners and edges included)."""
    camera = configuration.camera
    width, height = resolution
    u, v = np.meshgrid(np.linspace(0, width, samples), np.linspace(0, height, samples))
    # The pinhole renders use: an off-centre principal point widens the view on one side.
    directions = camera.ray_directions(resolution, np.column_stack([u.ravel(), v.ravel()]))
    return np.asarray(camera.position, float), directions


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
