"""Quality presets: the speed/accuracy dials of a render (samples, path depth, fiber density, voxels), by name."""

from __future__ import annotations

from dataclasses import dataclass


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


def quality_preset(name: str) -> Quality:
    try:
        return QUALITIES[name]
    except KeyError:
        raise ValueError(f"quality {name!r}: expected one of {', '.join(QUALITIES)}") from None
