"""One preset per material of Khungurn et al. 2015's evaluation (supplementary Section 5): its weave and yarn structure, and starting fiber parameters.

| preset    | weave            | yarn spacing | plies x fibers | fiber radius | ply / fiber twist (turns/mm) |
| --------- | ---------------- | ------------ | -------------- | ------------ | ---------------------------- |
| fleece    | felt over plain  | 0.60 mm      | 2 x 12         | 8 um         | 0.3 / 0.6, 1.2 mm loose layer |
| gabardine | 2/1 twill        | 0.22 mm      | 2 x 24         | 9 um (wool)  | 0.8 / 1.6                    |
| silk      | 5-harness satin  | 0.12 mm      | 1 x 20         | 5 um         | 0.1 / 0.2 (filament, low)    |
| velvet    | cut pile         | 0.30 mm      | 2 x 16         | 7 um         | 0.5 / 1.0, 1.5 mm pile       |
| twill     | 2/1 twill        | 0.35 mm      | 2 x 30         | 8 um         | 0.5 / 1.2                    |
| cotton    | plain            | 0.30 mm      | 2 x 30         | 7 um         | 0.6 / 1.4                    |

Real yarns hold more fibers than these; the counts are what renders in reasonable
time (`generate_fabric`'s `density` trades fibers for width, at a measured cost
in radiance: no quality preset uses it). The fiber parameters are starting
points for a fit, not measurements.
"""

from __future__ import annotations

from dataclasses import dataclass

from configuration import MATERIAL_PRESETS
from render_backend.geometry.fabric_geometry import WeaveSpec


@dataclass(frozen=True)
class FabricPreset:
    """A material's procedural geometry and its fiber model's starting parameters (manifest names)."""

    name: str
    weave: WeaveSpec
    parameters: dict


def _mm(value: float) -> float:
    return value * 1e-3


def _per_mm(value: float) -> float:
    return value * 1e3


PRESETS: dict[str, FabricPreset] = {
    preset.name: preset
    for preset in (
        FabricPreset(
            "fleece",
            WeaveSpec(
                "felt",
                _mm(0.6),
                _mm(0.25),
                2,
                12,
                8e-6,
                _per_mm(0.3),
                _per_mm(0.6),
                _mm(0.08),
                pile_height_m=_mm(1.2),
                felt_fibers_per_mm2=6.0,
            ),
            {
                "c_r": (0.08, 0.08, 0.08),
                "beta_r_deg": 8.0,
                "c_tt": (0.85, 0.85, 0.85),
                "beta_tt_deg": 30.0,
                "gamma_tt_deg": 35.0,
            },
        ),
        FabricPreset(
            "gabardine",
            WeaveSpec("twill", _mm(0.22), _mm(0.1), 2, 24, 9e-6, _per_mm(0.8), _per_mm(1.6), _mm(0.05)),
            {
                "c_r": (0.06, 0.05, 0.05),
                "beta_r_deg": 7.0,
                "c_tt": (0.55, 0.35, 0.25),
                "beta_tt_deg": 25.0,
                "gamma_tt_deg": 30.0,
            },
        ),
        FabricPreset(
            "silk",
            WeaveSpec(
                "satin",
                _mm(0.12),
                _mm(0.05),
                1,
                20,
                5e-6,
                _per_mm(0.1),
                _per_mm(0.2),
                _mm(0.02),
                migration=0.1,
                flyaway_fraction=0.0,
            ),
            {
                "c_r": (0.2, 0.2, 0.2),
                "beta_r_deg": 3.0,
                "c_tt": (0.8, 0.65, 0.3),
                "beta_tt_deg": 15.0,
                "gamma_tt_deg": 12.0,
            },
        ),
        FabricPreset(
            "velvet",
            WeaveSpec(
                "pile", _mm(0.3), _mm(0.12), 2, 16, 7e-6, _per_mm(0.5), _per_mm(1.0), _mm(0.05), pile_height_m=_mm(1.5)
            ),
            {
                "c_r": (0.1, 0.04, 0.05),
                "beta_r_deg": 6.0,
                "c_tt": (0.6, 0.1, 0.15),
                "beta_tt_deg": 20.0,
                "gamma_tt_deg": 25.0,
            },
        ),
        FabricPreset(
            "twill",
            WeaveSpec("twill", _mm(0.35), _mm(0.15), 2, 30, 8e-6, _per_mm(0.5), _per_mm(1.2), _mm(0.06)),
            {
                "c_r": (0.05, 0.05, 0.06),
                "beta_r_deg": 8.0,
                "c_tt": (0.2, 0.3, 0.55),
                "beta_tt_deg": 30.0,
                "gamma_tt_deg": 30.0,
            },
        ),
        FabricPreset(
            "cotton",
            WeaveSpec("plain", _mm(0.3), _mm(0.12), 2, 30, 7e-6, _per_mm(0.6), _per_mm(1.4), _mm(0.06)),
            {
                "c_r": (0.05, 0.05, 0.05),
                "beta_r_deg": 9.0,
                "c_tt": (0.7, 0.7, 0.65),
                "beta_tt_deg": 35.0,
                "gamma_tt_deg": 35.0,
            },
        ),
    )
}

assert tuple(PRESETS) == MATERIAL_PRESETS, "the manifest's preset names and the presets must agree"


def preset(name: str) -> FabricPreset:
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown material preset {name!r}; expected one of {', '.join(PRESETS)}") from None
