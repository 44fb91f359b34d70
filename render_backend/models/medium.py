"""The volume models' shared medium: a voxel grid as a null-surfaced cube holding a heterogeneous medium.

Extinction is the grid's sigma_t (1/m at normal incidence, capped per voxel
by the quality's optical-depth dial), the phase function a plugin dict given
the grid's fiber directions as its `orientation` volume. Grids use nearest
filtering: trilinear interpolation of orientations would mix unrelated
fibers' directions at every voxel face.
"""

from __future__ import annotations

import numpy as np

from render_backend.geometry.voxel_grid import VoxelGrid
from render_backend.scene_units import to_scene


def grid_transforms(mi, grid: VoxelGrid):
    """(the unit-cube-to-world transform of the grid volumes, the [-1, 1]^3 cube's to_world)."""
    lo, size = to_scene(grid.origin), to_scene(grid.extent_m)
    turn = mi.ScalarTransform4f().rotate([0.0, 0.0, 1.0], grid.rotation_deg)
    unit = turn @ mi.ScalarTransform4f().translate(lo.tolist()).scale(size.tolist())
    cube = turn @ mi.ScalarTransform4f().translate((lo + size / 2).tolist()).scale((size / 2).tolist())
    return unit, cube


def medium_shape(mi, grid: VoxelGrid, phase: dict, albedo: list[float], *, max_optical_depth: float | None,
                 model: str) -> dict:  # fmt: skip
    """A null-surfaced cube holding the grid as a heterogeneous medium: sigma_t (capped, see
    `capped_sigma_t`) and the phase function `phase` (a plugin dict), given the grid's fiber directions
    as its `orientation` volume. Both volume models build their media here."""
    if grid.occupied == 0:
        raise ValueError(f"{model}: the voxel grid is empty (no fiber crosses it)")
    unit, cube = grid_transforms(mi, grid)
    sigma_t = capped_sigma_t(grid, max_optical_depth) / np.float32(to_scene(1.0))  # 1/m to 1/mm

    def volume(data: np.ndarray) -> dict:
        return {"type": "gridvolume", "grid": mi.VolumeGrid(np.ascontiguousarray(data)), "filter_type": "nearest",
                "to_world": unit}  # fmt: skip

    medium = {
        "type": "heterogeneous",
        "sigma_t": volume(sigma_t[..., None]),
        "albedo": {"type": "rgb", "value": albedo},
        "phase": {**phase, "orientation": volume(grid.orientation)},
        "scale": 1.0,
    }
    return {"type": "cube", "to_world": cube, "bsdf": {"type": "null"}, "interior": medium}


def capped_sigma_t(grid: VoxelGrid, max_optical_depth: float | None) -> np.ndarray:
    """sigma_t with no voxel's optical depth across it above `max_optical_depth` (None: as it is).

    Mitsuba's heterogeneous medium steps with one majorant, the densest voxel's, everywhere; the
    few densest voxels (preview cotton: 90% of occupied voxels below optical depth 5.2, the densest
    10) then set the cost of every ray. Measured on the demo's cotton (160 x 120, 64 spp): uncapped
    76 s; capped at 6: 48 s, mean radiance +0.4%; at 4: 32 s, +1.0%; at 2: 15 s, +4.6%."""
    if max_optical_depth is None:
        return grid.sigma_t
    return np.minimum(grid.sigma_t, np.float32(max_optical_depth / grid.voxel_size_m))
