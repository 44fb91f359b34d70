"""The parameter rescaling curves of Khungurn et al. 2015 (supplementary Section 3): each fiber parameter p through r_p into [0, 1].

r_p passes through (c_i, (i - 1) / 8) for the increasing sequence c_1 .. c_9,
with c_i = a + b m^(i-1) for i = 2 .. 8 (C_R uses 1 - (a + b m^(i-1))) and c_1,
c_9 the domain's bounds. One learning rate then suits every parameter.

Between the c_i, r_p is piecewise linear. Why: its inverse is exact and
closed-form (round trips hold to rounding), it is monotone by construction,
and its kinks sit at the paper's own evaluation points, the only shape the paper
specifies; a monotone cubic would add smoothness the table does not claim, and
need a root-finder to invert.

Angles are in degrees here (the table's unit).

The microflake model's own unknowns have no curve in the paper; theirs follow
the same idea (equal steps of u, equal steps of what the image responds to):
`sggx_sigma` on [0.01, 1] with geometric knots (c_i = 0.01 * 100^((i-1)/8): a
flake lobe's width matters by ratio), `albedo` (the medium's single-scattering
albedo) on [0.001, 0.999] with sqrt(1 - albedo) evenly spaced (similarity
theory: a dense medium's multiple-scattering reflectance is a function of
sqrt(1 - albedo) to first order, so equal steps of u are equal steps of
brightness, and most knots sit near 1, where bright fabrics live).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_POINTS = 9


@dataclass(frozen=True)
class Curve:
    """One parameter's rescaling: the paper's constants, the knots c_1..c_9, and the fit's clamp."""

    name: str
    a: float
    b: float
    m: float
    low: float
    high: float
    complement: bool = False  # C_R: c_i = 1 - (a + b m^(i-1))
    fit_low: float | None = None  # a tighter lower bound during optimisation (beta_TT: 10 deg)
    similarity: bool = False  # albedo: sqrt(1 - c_i) evenly spaced from sqrt(1 - low) to sqrt(1 - high)

    @property
    def knots(self) -> np.ndarray:
        if self.similarity:
            root = np.linspace(np.sqrt(1.0 - self.low), np.sqrt(1.0 - self.high), _POINTS)
            return np.concatenate([[self.low], 1.0 - root[1:-1] ** 2, [self.high]])
        i = np.arange(2, _POINTS)
        inner = self.a + self.b * self.m ** (i - 1.0)
        if self.complement:
            inner = 1.0 - inner
        return np.concatenate([[self.low], inner, [self.high]])


CURVES: dict[str, Curve] = {
    curve.name: curve
    for curve in (
        Curve("c_r", a=1.02296, b=-0.032255, m=1.5403, low=0.001, high=0.999, complement=True),
        Curve("beta_r_deg", a=-7.0, b=8.0, m=1.1, low=1.0, high=10.0),
        # The paper prints b = -1.02197, m = 0.64922: C_R's b m^8 and 1/m rounded to five digits. Its
        # table follows the unrounded values (C_TT's c_i = 1 - C_R's c_(10-i)); the rounded ones miss
        # the printed c_i by up to 7e-6, so the unrounded ones are used.
        Curve("c_tt", a=1.02296, b=-0.032255 * 1.5403**8, m=1 / 1.5403, low=0.001, high=0.999),
        # The paper: the curve uses 1..45 deg, but the optimisation clamps beta_TT to >= 10 deg.
        Curve("beta_tt_deg", a=-0.91, b=1.9, m=1.5, low=1.0, high=45.0, fit_low=10.0),
        Curve("gamma_tt_deg", a=-0.91, b=1.9, m=1.5, low=1.0, high=45.0),
        # The microflake model's unknowns (see the module docstring): not the paper's.
        Curve("sggx_sigma", a=0.0, b=0.01, m=100.0 ** (1 / 8), low=0.01, high=1.0),
        Curve("albedo", a=0.0, b=0.0, m=1.0, low=0.001, high=0.999, similarity=True),
    )
}
_UNIT = np.linspace(0.0, 1.0, _POINTS)


def _curve(name: str) -> Curve:
    try:
        return CURVES[name]
    except KeyError:
        raise ValueError(f"rescaling: unknown parameter {name!r}; expected one of {', '.join(CURVES)}") from None


def curve(name: str) -> np.ndarray:
    """The knots c_1 .. c_9 of parameter `name` (c_r, beta_r_deg, c_tt, beta_tt_deg, gamma_tt_deg)."""
    return _curve(name).knots


def to_unit(name: str, value):
    """r_p(value) in [0, 1]; a value outside [c_1, c_9] is an error naming the parameter and its domain."""
    spec = _curve(name)
    value = np.asarray(value, dtype=float)
    if np.any(~np.isfinite(value)) or np.any(value < spec.low) or np.any(value > spec.high):
        raise ValueError(f"rescaling: {name} = {value.tolist()} is outside its domain [{spec.low}, {spec.high}]")
    return np.interp(value, spec.knots, _UNIT)


def from_unit(name: str, u):
    """r_p^-1(u): u is clamped to [0, 1] first, so an optimiser's overshoot lands on the bound."""
    return np.interp(np.clip(np.asarray(u, dtype=float), 0.0, 1.0), _UNIT, _curve(name).knots)


def from_unit_derivative(name: str, u):
    """d r_p^-1 / du: the slope of the segment u lies in (the right one at a knot), 0 outside [0, 1]."""
    knots = _curve(name).knots
    u = np.asarray(u, dtype=float)
    segment = np.clip(np.floor(u * (_POINTS - 1)).astype(int), 0, _POINTS - 2)
    slope = (knots[segment + 1] - knots[segment]) * (_POINTS - 1)
    return np.where((u >= 0.0) & (u <= 1.0), slope, 0.0)


def fit_bounds_unit(name: str) -> tuple[float, float]:
    """The [low, high] an optimiser must keep u in: [0, 1], or tighter where the fit clamps (beta_TT)."""
    spec = _curve(name)
    low = 0.0 if spec.fit_low is None else float(to_unit(name, spec.fit_low))
    return low, 1.0


def clamp_for_fit(name: str, u):
    """u projected onto the fit's bounds (the paper's beta_TT >= 10 deg; otherwise [0, 1])."""
    low, high = fit_bounds_unit(name)
    return np.clip(np.asarray(u, dtype=float), low, high)
