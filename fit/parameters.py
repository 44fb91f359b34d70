"""The fit's unknowns as a vector: the fiber model's nine numbers, rescaled (Khungurn et al. 2015, supplementary
Section 3) or raw, with their bounds and the chain rule back to the parameters.

C_R and C_TT per RGB channel, beta_R, beta_TT, gamma_TT: in the rescaled
parameterisation the optimiser moves u = r_p(value) in [0, 1] for every one of
them, so one learning rate suits them all; in the raw one it moves the values
themselves (albedos in [0, 1], widths in degrees), which is what the rescaling
is measured against.
"""

from __future__ import annotations

import numpy as np

from configuration import FIBER_PARAMETER_DOMAIN
from fit import rescaling

PARAMETERISATIONS = ("rescaled", "raw")


# (parameter, channel): the fit's unknowns, in this order everywhere (vectors, trajectories, plots).
SLOTS: tuple[tuple[str, int], ...] = tuple(
    (name, channel)
    for name, (_, _, is_rgb) in FIBER_PARAMETER_DOMAIN.items()
    for channel in (range(3) if is_rgb else range(1))
)


def slot_label(slot: tuple[str, int]) -> str:
    name, channel = slot
    return f"{name}[{'rgb'[channel]}]" if FIBER_PARAMETER_DOMAIN[name][2] else name


def _channels(value) -> list[float]:
    return [float(value)] * 3 if isinstance(value, int | float) else [float(v) for v in value]


def to_vector(parameters: dict, parameterisation: str) -> np.ndarray:
    """The fit's unknowns as a vector (SLOTS order): rescaled units or raw values."""
    values = []
    for name, channel in SLOTS:
        value = parameters[name]
        raw = _channels(value)[channel] if FIBER_PARAMETER_DOMAIN[name][2] else float(value)
        values.append(float(rescaling.to_unit(name, raw)) if parameterisation == "rescaled" else raw)
    return np.array(values)


def from_vector(x: np.ndarray, parameterisation: str) -> dict:
    """The vector back to parameters (manifest names; C_R and C_TT as RGB tuples)."""
    parameters: dict = {}
    for (name, channel), value in zip(SLOTS, x, strict=True):
        raw = float(rescaling.from_unit(name, value)) if parameterisation == "rescaled" else float(value)
        if FIBER_PARAMETER_DOMAIN[name][2]:
            parameters.setdefault(name, [0.0, 0.0, 0.0])[channel] = raw
        else:
            parameters[name] = raw
    return {k: tuple(v) if isinstance(v, list) else v for k, v in parameters.items()}


def project(x: np.ndarray, parameterisation: str) -> np.ndarray:
    """x moved into the fit's bounds (rescaled: [0, 1], beta_TT >= 10 deg; raw: the parameter domain)."""
    out = np.empty_like(x)
    for k, (name, _) in enumerate(SLOTS):
        if parameterisation == "rescaled":
            out[k] = rescaling.clamp_for_fit(name, x[k])
        else:
            low, high, _ = FIBER_PARAMETER_DOMAIN[name]
            out[k] = min(max(x[k], low), high)
    return out


def value_derivative(x: np.ndarray, parameterisation: str) -> np.ndarray:
    """d value / d x per slot: r_p^-1's slope (rescaled), or 1 (raw)."""
    if parameterisation == "raw":
        return np.ones_like(x)
    return np.array([float(rescaling.from_unit_derivative(name, u)) for (name, _), u in zip(SLOTS, x, strict=True)])


def parameter_error(fitted: dict, truth: dict) -> np.ndarray:
    """|r_p(fitted) - r_p(truth)| per slot: error in rescaled units, i.e. as a share of each curve's range."""
    return np.abs(to_vector(fitted, "rescaled") - to_vector(truth, "rescaled"))
