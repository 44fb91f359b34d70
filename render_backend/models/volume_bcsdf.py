"""Volume/BCSDF: the fibers voxelised into a heterogeneous medium whose phase function is the fiber BCSDF.

The grid is the microflake model's (`voxel_grid.voxelise` at the quality's
voxel size, the same optical-depth cap); the phase function is
`bcsdf_phase.fiber_bcsdf_phase` with the material's fiber parameters, which
carries the directional albedo itself, so the medium's albedo is 1.
"""

from __future__ import annotations

from pathlib import Path

from configuration import parameters_as_lists
from render_backend.geometry.fabric_geometry import Fibers
from render_backend.geometry.voxel_grid import VoxelGrid, voxelise
from render_backend.models.medium import medium_shape

INTEGRATOR = "volpath"


def volume_bcsdf_shapes(mi, fibers: Fibers, parameters: dict, folder: Path, quality) -> dict:
    """The scene's shapes: the fibers' voxel grid as a medium with the BCSDF phase function."""
    if fibers.count == 0:
        return {}
    return volume_bcsdf_grid_shapes(mi, voxelise(fibers, quality.voxel_size_m), parameters, quality)


def volume_bcsdf_grid_shapes(mi, grid: VoxelGrid, parameters: dict, quality) -> dict:
    """The scene's shapes for a grid (voxelised or scanned): the BCSDF medium, capped as the quality says."""
    medium = volume_bcsdf_medium(mi, grid, parameters, max_optical_depth=quality.max_voxel_optical_depth)
    return {"fabric_volume": medium}


def volume_bcsdf_medium(mi, grid: VoxelGrid, parameters: dict, *, max_optical_depth: float | None = None) -> dict:
    """The medium shape of a grid (voxelised fibers or a scan) with these fiber parameters."""
    from render_backend.plugins import bcsdf_phase
    from render_backend.plugins.registration import register_plugin

    phase = {"type": register_plugin(mi, bcsdf_phase.PLUGIN), **parameters_as_lists(parameters)}
    return medium_shape(mi, grid, phase, [1.0, 1.0, 1.0], max_optical_depth=max_optical_depth, model="volume-bcsdf")
