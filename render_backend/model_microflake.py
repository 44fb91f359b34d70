"""Volume/microflake: the fibers voxelised into a heterogeneous medium with a fiber-like SGGX phase function.

Per voxel, the SGGX matrix is the fiber-like S = (I - t t^T) + sigma^2 t t^T
(t the voxel's fiber direction): flake normals lie across the fiber, so light
reflects into the fiber's specular cone, and the projected area
sqrt(w^T S w) is sin(w, t) up to sigma, the fibers' own cross-section. Its
eigenvalues are 1, 1 and sigma^2 <= 1, so the medium's majorant holds. A voxel
without a direction (empty, or a scan's zero vector) gets S = I: isotropic.
The phase function is `render_backend.sggx_phase` (`fiber_sggx`), not
Mitsuba's built-in `sggx`, whose sampling in Mitsuba 3.9.1 does not match its
pdf for oblique incidence (see that module).

From the fiber parameters (so that a fit carries over): sigma = sin(beta_R),
the flakes spreading out of the fiber's normal plane by the R lobe's width;
the single-scattering albedo per channel is C_R + (1 - C_R) C_TT, the fiber
model's total albedo. Extinction is the voxel grid's sigma_t (1/m at normal
incidence). Grids use nearest filtering: trilinear interpolation of
orientations would mix unrelated fibers' directions at every voxel face.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from render_backend.fabric_geometry import Fibers
from render_backend.scene_units import to_scene
from render_backend.voxel_grid import VoxelGrid, voxelise

INTEGRATOR = "volpath"


def single_scattering_albedo(parameters: dict) -> list[float]:
    c_r = np.broadcast_to(np.asarray(parameters["c_r"], dtype=np.float64), 3)
    c_tt = np.broadcast_to(np.asarray(parameters["c_tt"], dtype=np.float64), 3)
    return [float(v) for v in c_r + (1.0 - c_r) * c_tt]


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


def microflake_shapes(mi, fibers: Fibers, parameters: dict, folder: Path, quality) -> dict:
    """The scene's shapes: the fibers' voxel grid at the quality's voxel size as an SGGX medium."""
    if fibers.count == 0:
        return {}
    return microflake_grid_shapes(mi, voxelise(fibers, quality.voxel_size_m), parameters, quality)


def microflake_grid_shapes(mi, grid: VoxelGrid, parameters: dict, quality) -> dict:
    """The scene's shapes for a grid (voxelised or scanned): the SGGX medium, capped as the quality says."""
    return {"fabric_volume": microflake_medium(mi, grid, parameters, max_optical_depth=quality.max_voxel_optical_depth)}


def capped_sigma_t(grid: VoxelGrid, max_optical_depth: float | None) -> np.ndarray:
    """sigma_t with no voxel's optical depth across it above `max_optical_depth` (None: as it is).

    Mitsuba's heterogeneous medium steps with one majorant, the densest voxel's, everywhere; the
    few densest voxels (preview cotton: 90% of occupied voxels below optical depth 5.2, the densest
    10) then set the cost of every ray. Measured on the demo's cotton (160 x 120, 64 spp): uncapped
    76 s; capped at 6: 48 s, mean radiance +0.4%; at 4: 32 s, +1.0%; at 2: 15 s, +4.6%."""
    if max_optical_depth is None:
        return grid.sigma_t
    return np.minimum(grid.sigma_t, np.float32(max_optical_depth / grid.voxel_size_m))


def microflake_medium(mi, grid: VoxelGrid, parameters: dict, *, max_optical_depth: float | None = None) -> dict:
    """The medium shape of a grid (voxelised fibers or a scan) with these fiber parameters."""
    from render_backend.sggx_phase import PLUGIN_NAME, register

    register(mi)
    phase = {"type": PLUGIN_NAME, "sigma": float(np.sin(np.radians(parameters["beta_r_deg"])))}
    return medium_shape(mi, grid, phase, single_scattering_albedo(parameters), max_optical_depth=max_optical_depth,
                        model="microflake")  # fmt: skip
