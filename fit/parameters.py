"""The fit's unknowns as a vector: a model's numbers (`fit.model_spaces`), rescaled (Khungurn et al. 2015,
supplementary Section 3, and `fit.rescaling`'s own curves for the microflake model) or raw, with their bounds
and the chain rule back to the parameters.

For the fiber model (the default space): C_R and C_TT per RGB channel, beta_R, beta_TT, gamma_TT. In the
rescaled parameterisation the optimiser moves u = r_p(value) in [0, 1] for every one of them, so one learning
rate suits them all; in the raw one it moves the values themselves (albedos in [0, 1], widths in degrees),
which is what the rescaling is measured against.
"""

from __future__ import annotations

import numpy as np

from fit import rescaling
from fit.model_spaces import FIT_SPACES, FitSpace

PARAMETERISATIONS = ("rescaled", "raw")
FIBER = FIT_SPACES["fiber"]

# (parameter, channel): the fiber model's unknowns, in this order everywhere (vectors, trajectories, plots).
SLOTS: tuple[tuple[str, int], ...] = FIBER.slots


def slot_label(slot: tuple[str, int], space: FitSpace = FIBER) -> str:
    return space.slot_label(slot)


def _channels(value) -> list[float]:
    return [float(value)] * 3 if isinstance(value, int | float) else [float(v) for v in value]


def to_vector(parameters: dict, parameterisation: str, space: FitSpace = FIBER) -> np.ndarray:
    """The fit's unknowns as a vector (the space's slot order): rescaled units or raw values."""
    values = []
    for name, channel in space.slots:
        value = parameters[name]
        raw = _channels(value)[channel] if space.unknown(name).rgb else float(value)
        values.append(float(rescaling.to_unit(name, raw)) if parameterisation == "rescaled" else raw)
    return np.array(values)


def from_vector(x: np.ndarray, parameterisation: str, space: FitSpace = FIBER) -> dict:
    """The vector back to parameters (manifest names; RGB ones as tuples)."""
    parameters: dict = {}
    for (name, channel), value in zip(space.slots, x, strict=True):
        raw = float(rescaling.from_unit(name, value)) if parameterisation == "rescaled" else float(value)
        if space.unknown(name).rgb:
            parameters.setdefault(name, [0.0, 0.0, 0.0])[channel] = raw
        else:
            parameters[name] = raw
    return {k: tuple(v) if isinstance(v, list) else v for k, v in parameters.items()}


def bounds(parameterisation: str, space: FitSpace = FIBER) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) per slot that the fit keeps x in: rescaled [0, 1] (beta_TT >= 10 deg, the paper's clamp),
    or raw, the parameters' domains."""
    pairs = [rescaling.fit_bounds_unit(name) if parameterisation == "rescaled" else space.unknown(name).domain
             for name, _ in space.slots]  # fmt: skip
    return np.array([p[0] for p in pairs], dtype=float), np.array([p[1] for p in pairs], dtype=float)


def project(x: np.ndarray, parameterisation: str, space: FitSpace = FIBER) -> np.ndarray:
    """x moved into the fit's bounds (`bounds`)."""
    low, high = bounds(parameterisation, space)
    return np.minimum(np.maximum(x, low), high)


def value_derivative(x: np.ndarray, parameterisation: str, space: FitSpace = FIBER) -> np.ndarray:
    """d value / d x per slot: r_p^-1's slope (rescaled), or 1 (raw)."""
    if parameterisation == "raw":
        return np.ones_like(x)
    return np.array(
        [float(rescaling.from_unit_derivative(name, u)) for (name, _), u in zip(space.slots, x, strict=True)]
    )


def parameter_error(fitted: dict, truth: dict, space: FitSpace = FIBER) -> np.ndarray:
    """|r_p(fitted) - r_p(truth)| per slot: error in rescaled units, i.e. as a share of each curve's range."""
    return np.abs(to_vector(fitted, "rescaled", space) - to_vector(truth, "rescaled", space))


def at_bounds(x: np.ndarray, parameterisation: str, space: FitSpace = FIBER) -> dict[str, str]:
    """{slot label: "lower" | "upper"} for each slot that ends on a bound of the fit's domain (within 1e-9)."""
    low, high = bounds(parameterisation, space)
    ends = {}
    for slot, value, lo, hi in zip(space.slots, x, low, high, strict=True):
        if value <= lo + 1e-9:
            ends[space.slot_label(slot)] = "lower"
        elif value >= hi - 1e-9:
            ends[space.slot_label(slot)] = "upper"
    return ends
