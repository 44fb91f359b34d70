"""Quality presets: the speed/accuracy dials of a render by name; today they differ only in samples per pixel.

A preset may trade noise for time, not the answer: its sample region's mean
radiance within 3% of final quality's at equal samples per pixel (measured in
`benchmarks/trade_curves.py --dials presets`, asserted for every model in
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
- the volume models' grid (100 um voxels, optical depth capped at 2 across one) is the same in every
  preset: it is part of those models, not a speed dial. Finer grids moved the answer (25 um voxels: the
  microflake medium x0.83 as bright as 100 um's; a cap of 4 instead of 8 at 25 um: Volume/BCSDF x0.96),
  and no per-voxel correction removed it (`benchmarks/voxel_bias.py`). Sharing final's old grid (25 um,
  cap 8) would have cost about 15 times a volume ray (Mitsuba's media take one majorant, the densest
  voxel's), so every preset has the old preview's. A fit of a volume model is then a fit at this grid
  whatever the preset, and its parameters render the same at any preset. Benchmarks move the grid with
  `dataclasses.replace` (`trade_curves.py --dials voxel`).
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


VOLUME_VOXEL_SIZE_M = 100e-6  # the volume models' grid, the same at every preset (above)
VOLUME_MAX_VOXEL_OPTICAL_DEPTH = 2.0

QUALITIES: dict[str, Quality] = {
    name: Quality(
        name,
        spp=spp,
        max_depth=-1,
        fiber_density=1.0,
        voxel_size_m=VOLUME_VOXEL_SIZE_M,
        max_voxel_optical_depth=VOLUME_MAX_VOXEL_OPTICAL_DEPTH,
    )
    for name, spp in (("preview", 16), ("standard", 64), ("final", 256))
}


def quality_preset(name: str) -> Quality:
    try:
        return QUALITIES[name]
    except KeyError:
        raise ValueError(f"quality {name!r}: expected one of {', '.join(QUALITIES)}") from None
