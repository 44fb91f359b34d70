"""Quality presets: the speed/accuracy dials of a render (samples, path depth, fiber density, voxels), by name.

A preset may trade noise for time, not the answer: its sample region's mean
radiance within 3% of final quality's at equal samples per pixel (measured in
`benchmarks/trade_curves.py --dials presets`, asserted for the fiber model in
`tests/test_quality_bias.py`; README, "Speed against accuracy"). Measured
(cotton, front-lit, equal spp, common random numbers):

- fiber density is 1 in every preset: keeping a quarter of the fibers and
  widening them by 4 (the old preview) rendered cotton x1.46 as bright as
  all of them, widening by 2 x1.12, not widening x0.90;
- path depth 12 keeps the fiber model within 1% of depth 24 (depth 6: x0.90),
  Volume/BCSDF within 1.1%, Volume/microflake within 0.2%;
- the volume models' voxel size and optical-depth cap still move their answer
  (100 um voxels: microflake x1.22 of 25 um; a cap of 4 instead of 8 at
  25 um: Volume/BCSDF x0.96). Sharing final's (25 um, 8) would hold the bound
  at about 16 times the old preview's majorant, so every volume ray's cost; not
  done here, see the README.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Quality:
    """A point on the speed/accuracy curve: samples per pixel, path depth, share of fibers kept, and the
    volume models' voxel size and densest voxel (optical depth across one voxel; denser ones are capped:
    they are opaque either way, and Mitsuba's media take one majorant, the densest voxel's, for the
    whole grid). Benchmarks move single dials with `dataclasses.replace`."""

    name: str
    spp: int
    max_depth: int
    fiber_density: float
    voxel_size_m: float
    max_voxel_optical_depth: float | None


QUALITIES: dict[str, Quality] = {
    q.name: q
    for q in (
        Quality("preview", spp=16, max_depth=12, fiber_density=1.0, voxel_size_m=100e-6, max_voxel_optical_depth=2.0),
        Quality("standard", spp=64, max_depth=12, fiber_density=1.0, voxel_size_m=50e-6, max_voxel_optical_depth=4.0),
        Quality("final", spp=256, max_depth=24, fiber_density=1.0, voxel_size_m=25e-6, max_voxel_optical_depth=8.0),
    )
}


def quality_preset(name: str) -> Quality:
    try:
        return QUALITIES[name]
    except KeyError:
        raise ValueError(f"quality {name!r}: expected one of {', '.join(QUALITIES)}") from None
