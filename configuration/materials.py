"""How a session names a material: a preset of the fiber model, or traced geometry, with parameter overrides.

The parameter domain is Khungurn et al. 2015, supplementary Section 3 (the ranges of the rescaling
curves), with beta_TT narrowed to [10 deg, 45 deg] as the paper states.
"""

from __future__ import annotations

from dataclasses import dataclass, field

MATERIAL_PRESETS = ("fleece", "gabardine", "silk", "velvet", "twill", "cotton")

# name -> (low, high, is_rgb): C_* are RGB albedos, the widths scalar angles in degrees.
FIBER_PARAMETER_DOMAIN: dict[str, tuple[float, float, bool]] = {
    "c_r": (0.001, 0.999, True),
    "beta_r_deg": (1.0, 10.0, False),
    "c_tt": (0.001, 0.999, True),
    "beta_tt_deg": (10.0, 45.0, False),
    "gamma_tt_deg": (1.0, 45.0, False),
}


def fiber_domain_corner(upper: bool = True) -> dict:
    """Every fiber parameter at its domain's upper (or lower) end, RGB ones as triples: the brightest (or
    darkest) fiber a fit can reach, where path depth and sampling are tested hardest."""
    return {name: ((high if upper else low,) * 3 if rgb else (high if upper else low))
            for name, (low, high, rgb) in FIBER_PARAMETER_DOMAIN.items()}  # fmt: skip


@dataclass(frozen=True)
class MaterialSpec:
    """A material of a session: a preset name, a traced-fiber geometry file, or a CT scan (density and
    orientation grids, for fibers of `fiber_radius_m`), and fiber parameter overrides. Paths are relative
    to the session folder."""

    name: str
    preset: str | None = None
    geometry_file: str | None = None
    parameters: dict = field(default_factory=dict)
    density_grid: str | None = None
    orientation_grid: str | None = None  # None with a .npz density_grid: the orientation is in it
    fiber_radius_m: float | None = None

    @property
    def scanned(self) -> bool:
        return self.density_grid is not None


def parameters_as_lists(parameters: dict) -> dict:
    """Fiber parameters with RGB tuples as lists: the form JSON and Mitsuba's plugin dicts take."""
    return {k: list(v) if isinstance(v, tuple | list) else v for k, v in parameters.items()}
