"""Fiber/BCSDF: the fibers as Mitsuba B-spline curves with the R + TT fiber scattering function."""

from __future__ import annotations

from pathlib import Path

from configuration import parameters_as_lists
from render_backend.geometry.fabric_geometry import Fibers
from render_backend.scene_units import to_scene

INTEGRATOR = "path"


def fiber_shapes(mi, fibers: Fibers, parameters: dict, folder: Path, quality=None) -> dict:
    """The scene's shapes: one `bsplinecurve` of all fibers with the `fiber_bcsdf` plugin."""
    from render_backend.plugins import fiber_bcsdf
    from render_backend.plugins.registration import register_plugin

    bsdf = {"type": register_plugin(mi, fiber_bcsdf.PLUGIN), **parameters_as_lists(parameters)}
    return curve_shapes(fibers, bsdf, folder)


def curve_shapes(fibers: Fibers, bsdf: dict, folder: Path) -> dict:
    """All fibers as one `bsplinecurve` (in scene units, its file written into `folder`) with `bsdf`."""
    if fibers.count == 0:
        return {}
    scaled = Fibers(to_scene(fibers.points), to_scene(fibers.radii), fibers.offsets)
    path = scaled.write(folder / "fibers.txt", mitsuba_padding=True)
    return {"fabric": {"type": "bsplinecurve", "filename": str(path), "bsdf": bsdf}}
