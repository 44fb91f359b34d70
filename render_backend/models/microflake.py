"""Volume/microflake: the fibers voxelised into a heterogeneous medium with a fiber-like SGGX phase function.

Per voxel, the SGGX matrix is the fiber-like S = (I - t t^T) + sigma^2 t t^T
(t the voxel's fiber direction): flake normals lie across the fiber, so light
reflects into the fiber's specular cone, and the projected area
sqrt(w^T S w) is sin(w, t) up to sigma, the fibers' own cross-section. Its
eigenvalues are 1, 1 and sigma^2 <= 1, so the medium's majorant holds. A voxel
without a direction (empty, or a scan's zero vector) gets S = I: isotropic.
The phase function is `render_backend.plugins.sggx_phase` (`fiber_sggx`), not
Mitsuba's built-in `sggx`, whose sampling in Mitsuba 3.9.1 does not match its
pdf for oblique incidence (see that module).

Its own parameters, `sggx_sigma` and `albedo` (RGB), are what a microflake fit
fits (`fit.model_spaces`); a parameter set without them takes them from the
fiber parameters (so that a fiber fit carries over, and a preset renders as it
always has): sigma = sin(beta_R), the flakes spreading out of the fiber's
normal plane by the R lobe's width; the single-scattering albedo per channel
is C_R + (1 - C_R) C_TT, the fiber model's total albedo. The medium itself (extinction, the cap, the grid's
filtering) is the volume models' shared one, `models.medium`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from render_backend.geometry.fabric_geometry import Fibers
from render_backend.geometry.voxel_grid import VoxelGrid, voxelise
from render_backend.models.medium import medium_shape

INTEGRATOR = "volpath"


# The microflake model's own parameters (a fit's), each used in place of its fiber-derived value when given.
MICROFLAKE_PARAMETERS = ("sggx_sigma", "albedo")


def single_scattering_albedo(parameters: dict) -> list[float]:
    """The medium's albedo per channel: `albedo` when given, else the fiber model's C_R + (1 - C_R) C_TT."""
    if "albedo" in parameters:
        return [float(v) for v in np.broadcast_to(np.asarray(parameters["albedo"], dtype=np.float64), 3)]
    c_r = np.broadcast_to(np.asarray(parameters["c_r"], dtype=np.float64), 3)
    c_tt = np.broadcast_to(np.asarray(parameters["c_tt"], dtype=np.float64), 3)
    return [float(v) for v in c_r + (1.0 - c_r) * c_tt]


def sggx_sigma(parameters: dict) -> float:
    """The flakes' SGGX sigma: `sggx_sigma` when given, else sin(beta_R)."""
    if "sggx_sigma" in parameters:
        return float(parameters["sggx_sigma"])
    return float(np.sin(np.radians(parameters["beta_r_deg"])))


def microflake_shapes(mi, fibers: Fibers, parameters: dict, folder: Path, quality) -> dict:
    """The scene's shapes: the fibers' voxel grid at the quality's voxel size as an SGGX medium."""
    if fibers.count == 0:
        return {}
    return microflake_grid_shapes(mi, voxelise(fibers, quality.voxel_size_m), parameters, quality)


def microflake_grid_shapes(mi, grid: VoxelGrid, parameters: dict, quality) -> dict:
    """The scene's shapes for a grid (voxelised or scanned): the SGGX medium, capped as the quality says."""
    return {"fabric_volume": microflake_medium(mi, grid, parameters, max_optical_depth=quality.max_voxel_optical_depth)}


def microflake_medium(mi, grid: VoxelGrid, parameters: dict, *, max_optical_depth: float | None = None) -> dict:
    """The medium shape of a grid (voxelised fibers or a scan) with these fiber parameters."""
    from render_backend.plugins import sggx_phase
    from render_backend.plugins.registration import register_plugin

    phase = {"type": register_plugin(mi, sggx_phase.PLUGIN), "sigma": sggx_sigma(parameters)}
    return medium_shape(mi, grid, phase, single_scattering_albedo(parameters), max_optical_depth=max_optical_depth,
                        model="microflake")  # fmt: skip
