"""Each appearance model's fit: its unknowns, their domains and rescaling curves, where a differentiable scene
holds them, and the integrator whose gradients move them.

The fiber and volume-bcsdf models share the BCSDF's five parameters (C_R and C_TT per RGB channel, beta_R,
beta_TT, gamma_TT: nine unknowns through the paper's curves, Khungurn et al. 2015, supplementary Section 3);
the fiber model holds them in its curves' BSDF (`prb`), the volume-bcsdf model in its medium's phase function
(`prbvolpath`: path replay through a heterogeneous medium, which differentiates the Python phase function's
parameters in llvm_ad). The microflake model's unknowns are its own: the SGGX flakes' sigma and the medium's
single-scattering albedo per channel (four unknowns, curves in `fit.rescaling`), started from the values the
fiber parameters give them (`render_backend.models.microflake`). Adding a model is one `FitSpace` here.
"""

from __future__ import annotations

from dataclasses import dataclass

from configuration import FIBER_PARAMETER_DOMAIN
from fit import rescaling


@dataclass(frozen=True)
class Unknown:
    """One fitted parameter (a manifest name): scalar or RGB, where a scene's `mi.traverse` holds it."""

    name: str
    rgb: bool
    scene_key: str

    @property
    def domain(self) -> tuple[float, float]:
        """The values a render accepts: the manifest's domain for the BCSDF's, the curve's for the others."""
        if self.name in FIBER_PARAMETER_DOMAIN:
            return FIBER_PARAMETER_DOMAIN[self.name][:2]
        curve = rescaling.CURVES[self.name]
        return curve.low, curve.high


@dataclass(frozen=True)
class FitSpace:
    """What a fit of `model` moves, and how its gradients are rendered."""

    model: str
    integrator: str
    unknowns: tuple[Unknown, ...]

    @property
    def slots(self) -> tuple[tuple[str, int], ...]:
        """(parameter, channel): the fit's unknowns as a vector, in this order everywhere."""
        return tuple((u.name, c) for u in self.unknowns for c in (range(3) if u.rgb else range(1)))

    def unknown(self, name: str) -> Unknown:
        return next(u for u in self.unknowns if u.name == name)

    def slot_label(self, slot: tuple[str, int]) -> str:
        name, channel = slot
        return f"{name}[{'rgb'[channel]}]" if self.unknown(name).rgb else name

    def start(self, fiber_parameters: dict) -> dict:
        """The fit's starting values (manifest names) from a material's fiber parameters."""
        if self.model != "microflake":
            return {u.name: fiber_parameters[u.name] for u in self.unknowns}
        from render_backend.models.microflake import sggx_sigma, single_scattering_albedo

        clamp = rescaling.CURVES["sggx_sigma"]
        albedo = rescaling.CURVES["albedo"]
        return {"sggx_sigma": min(max(sggx_sigma(fiber_parameters), clamp.low), clamp.high),
                "albedo": tuple(min(max(a, albedo.low), albedo.high)
                                for a in single_scattering_albedo(fiber_parameters))}  # fmt: skip


def _bcsdf_unknowns(prefix: str) -> tuple[Unknown, ...]:
    return tuple(Unknown(name, is_rgb, f"{prefix}.{name}") for name, (_, _, is_rgb) in FIBER_PARAMETER_DOMAIN.items())


_MEDIUM = "fabric_volume.interior_medium"
FIT_SPACES: dict[str, FitSpace] = {
    space.model: space
    for space in (
        FitSpace("fiber", "prb", _bcsdf_unknowns("fabric.bsdf")),
        FitSpace("volume-bcsdf", "prbvolpath", _bcsdf_unknowns(f"{_MEDIUM}.phase_function")),
        FitSpace("microflake", "prbvolpath", (Unknown("sggx_sigma", False, f"{_MEDIUM}.phase_function.sigma"),
                                              Unknown("albedo", True, f"{_MEDIUM}.albedo.value.value"))),
    )
}  # fmt: skip


def fit_space(model: str) -> FitSpace:
    try:
        return FIT_SPACES[model]
    except KeyError:
        raise ValueError(f"fit: model {model!r}: expected one of {', '.join(FIT_SPACES)}") from None
