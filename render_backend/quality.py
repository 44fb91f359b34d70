"""Quality presets: the speed/accuracy dials of a render (samples, path depth, fiber density, voxels), by name.

A preset may trade noise for time, not the answer: its sample region's mean
radiance within 3% of final quality's at equal samples per pixel (measured in
`benchmarks/trade_curves.py --dials presets`, asserted for the fiber model in
`tests/test_quality_bias.py`; README, "Speed against accuracy"). Measured
(cotton, front-lit, equal spp, common random numbers):

- fiber density is 1 in every preset: keeping a quarter of the fibers and
  widening them by 4 (the old preview) rendered cotton x1.46 as bright as
  all of them, widening by 2 x1.12, not widening x0.90;
- path depth is unbounded in every preset (-1: Mitsuba's Russian roulette,
  from depth 5, ends paths without bias). A fixed depth is a bias that grows
  with the albedo: depth 12 kept the known parameters within 0.6% of depth 24,
  but rendered the fiber model at a fitted cotton's parameters (c_tt 0.85-0.94)
  x0.88 of unbounded front-lit and at the domain's bright corner (every u = 1)
  x0.66 back-lit; depth 24 x0.99 and x0.87; the volume models alike (x0.76 at
  12 for Volume/microflake's corner). Unbounded paths cost what depth 12 did,
  within the machine's noise (`benchmarks/trade_curves.py --dials depth`);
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
    whole grid). `max_depth` -1 is unbounded (Russian roulette ends paths). Benchmarks move single dials
    with `dataclasses.replace`."""

    name: str
    spp: int
    max_depth: int
    fiber_density: float
    voxel_size_m: float
    max_voxel_optical_depth: float | None

    def __post_init__(self) -> None:
        if self.max_depth != -1 and self.max_depth < 1:
            raise ValueError(f"quality {self.name!r}: max_depth {self.max_depth}: expected -1 (unbounded) or at least 1")


QUALITIES: dict[str, Quality] = {
    q.name: q
    for q in (
        Quality("preview", spp=16, max_depth=-1, fiber_density=1.0, voxel_size_m=100e-6, max_voxel_optical_depth=2.0),
        Quality("standard", spp=64, max_depth=-1, fiber_density=1.0, voxel_size_m=50e-6, max_voxel_optical_depth=4.0),
        Quality("final", spp=256, max_depth=-1, fiber_density=1.0, voxel_size_m=25e-6, max_voxel_optical_depth=8.0),
    )
}


def quality_preset(name: str) -> Quality:
    try:
        return QUALITIES[name]
    except KeyError:
        raise ValueError(f"quality {name!r}: expected one of {', '.join(QUALITIES)}") from None
