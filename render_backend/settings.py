"""How to render: the quality preset, the sample budget and the seeds, in one object that is the only source of
their defaults. The command line, the render jobs, the fit's evaluation renders and the demo all build one.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from render_backend.quality import Quality, quality_preset

TARGET_NOISE_MAX_SPP = 4096  # a target-noise render's default cap
MAX_SEED = 2**32 - 1  # Mitsuba's sampler seeds are 32-bit


@dataclass(frozen=True)
class RenderSettings:
    """`quality` names a preset (or is a `Quality`, for benchmarks that move one dial); `spp` overrides its
    samples per pixel (at least 2: the noise estimate needs two half renders). With `target_noise` (the
    sample region's relative RMS noise, e.g. 0.02) a render goes on in rounds until it is met, or until
    `max_spp` or `max_seconds`; `spp` is then the first round's. `seed` drives the Monte Carlo samples,
    `geometry_seed` the procedural fabric (one fabric, whatever is rendered of it)."""

    quality: str | Quality = "standard"
    spp: int | None = None
    seed: int = 0
    target_noise: float | None = None
    max_spp: int | None = None
    max_seconds: float | None = None
    geometry_seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.quality, Quality):
            quality_preset(self.quality)  # an unknown name fails here, before anything renders
        if self.spp is not None and self.spp < 2:
            raise ValueError(f"spp {self.spp}: expected at least 2 (the noise estimate needs two half renders)")
        for name in ("seed", "geometry_seed"):
            value = getattr(self, name)
            if not 0 <= value <= MAX_SEED:
                raise ValueError(f"{name} {value}: expected a whole number in [0, {MAX_SEED}]")
        if self.target_noise is not None and not (self.target_noise > 0 and math.isfinite(self.target_noise)):
            raise ValueError(f"target noise {self.target_noise}: expected a number > 0")
        if self.max_spp is not None and self.max_spp < 2:
            raise ValueError(f"max spp {self.max_spp}: expected at least 2")
        if self.max_seconds is not None and not (self.max_seconds > 0 and math.isfinite(self.max_seconds)):
            raise ValueError(f"max seconds {self.max_seconds}: expected a number > 0")

    @property
    def preset(self) -> Quality:
        """The quality preset itself."""
        return self.quality if isinstance(self.quality, Quality) else quality_preset(self.quality)

    @property
    def quality_name(self) -> str:
        return self.preset.name

    @property
    def first_spp(self) -> int:
        """The samples per pixel of a plain render (or of a target-noise render's first round)."""
        return self.spp or self.preset.spp

    def to_dict(self) -> dict:
        """JSON-ready (the quality by name when it is a preset, else its dials)."""
        values = asdict(self)
        values["quality"] = self.quality if isinstance(self.quality, str) else asdict(self.quality)
        return values
