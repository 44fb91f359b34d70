"""Fit the fiber model's parameters to photographs: Adam over the seed's rescaled parameters, prb gradients.

The unknowns are the nine numbers of the fiber model (C_R and C_TT per RGB
channel, beta_R, beta_TT, gamma_TT). In the rescaled parameterisation (the
seed's Section 3) the optimiser moves u = r_p(value) in [0, 1] for every one of
them, so one learning rate suits them all; in the raw one it moves the values
themselves (albedos in [0, 1], widths in degrees), which is what the rescaling
is measured against.

Each step renders every target with `prb` (path replay backpropagation); its
gradient pass uses another seed than its primal image, so the gradient is
unbiased. A second, plain render gives the loss without the render's own noise
(see `loss_and_gradient`). The chain rule through r_p^-1 is applied here (r_p is piecewise
linear, its derivative is exact), and Adam runs in NumPy: Mitsuba only supplies
dLoss/dvalue.

Loss: per target, the weighted squared error over the target's own mean
squared (so a dim configuration counts as much as a bright one), averaged over
the targets; the render's own noise is not in it (it may dip below zero by
noise when the fit is near exact). Weights are 0 outside the sample region and on clipped pixels.
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from configuration import FIBER_PARAMETER_DOMAIN, Configuration
from render_backend import rescaling
from render_backend.model_fiber import fiber_shapes
from render_backend.render import Quality, build_scene, move_light, quality_preset, sample_fibers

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


@dataclass(frozen=True)
class FitTarget:
    """One photograph to fit: its configuration, its calibrated linear RGB, and per-pixel weights (H x W)."""

    configuration: Configuration
    image: np.ndarray
    weight: np.ndarray
    name: str = ""

    def __post_init__(self) -> None:
        if self.image.ndim != 3 or self.image.shape[2] != 3:
            raise ValueError(f"fit target {self.name!r}: expected an H x W x 3 image, got {self.image.shape}")
        if self.weight.shape != self.image.shape[:2]:
            raise ValueError(f"fit target {self.name!r}: weight {self.weight.shape} != image {self.image.shape[:2]}")
        if not np.isfinite(self.image).all():
            raise ValueError(f"fit target {self.name!r}: the image has non-finite pixels")
        if not (self.weight > 0).any():
            raise ValueError(f"fit target {self.name!r}: no pixel has weight (sample region empty or all clipped)")

    @property
    def resolution(self) -> tuple[int, int]:
        return self.image.shape[1], self.image.shape[0]

    def box_averaged(self, factor: int) -> FitTarget:
        """The target at 1/`factor` of its resolution: `factor` x `factor` blocks averaged, a block's weight
        its smallest pixel weight (a clipped or off-sample pixel must not leak into its block's average);
        rows and columns that do not fill a block are dropped."""
        if factor == 1:
            return self
        h, w = self.image.shape[0] // factor, self.image.shape[1] // factor
        image = self.image[: h * factor, : w * factor].reshape(h, factor, w, factor, 3).mean(axis=(1, 3))
        weight = self.weight[: h * factor, : w * factor].reshape(h, factor, w, factor).min(axis=(1, 3))
        return FitTarget(self.configuration, image, weight, name=self.name)

    def tensors(self, mi):
        """(reference, per-channel weight, normaliser) for the loss, as Dr.Jit tensors made once per fit."""
        reference = mi.TensorXf(np.ascontiguousarray(self.image, dtype=np.float32))
        weight = mi.TensorXf(np.ascontiguousarray(np.repeat(self.weight[..., None], 3, axis=2), dtype=np.float32))
        mean = float((self.image * self.weight[..., None]).sum() / (3 * self.weight.sum()))
        return reference, weight, 3.0 * float(self.weight.sum()) * max(mean, 1e-12) ** 2


@dataclass(frozen=True)
class FitSettings:
    """The dials of a fit. The learning rate ramps up linearly over `warmup_iterations` (Adam's first
    steps are full-size whatever the gradient's noise, and one noisy step can throw a weakly seen
    parameter against its bound), then decays exponentially to `final_lr_fraction` of itself."""

    iterations: int = 40
    learning_rate: float = 0.05
    final_lr_fraction: float = 0.1
    warmup_iterations: int = 5
    parameterisation: str = "rescaled"
    quality: str | Quality = "preview"
    spp: int = 8
    seed: int = 0
    geometry_seed: int = 0

    def __post_init__(self) -> None:
        if self.parameterisation not in PARAMETERISATIONS:
            raise ValueError(f"parameterisation {self.parameterisation!r}: expected one of {PARAMETERISATIONS}")
        if self.iterations < 1:
            raise ValueError(f"iterations {self.iterations}: expected at least 1")
        if self.spp < 1:
            raise ValueError(f"spp {self.spp}: expected at least 1")
        if not (self.learning_rate > 0 and math.isfinite(self.learning_rate)):
            raise ValueError(f"learning rate {self.learning_rate}: expected a positive number")


@dataclass
class FitStep:
    iteration: int
    loss: float
    parameters: dict
    seconds: float


@dataclass
class FitResult:
    """The fitted parameters (manifest names), and how the fit got there."""

    parameters: dict
    initial: dict
    settings: FitSettings
    steps: list[FitStep] = field(default_factory=list)
    seconds: float = 0.0
    variant: str = ""

    @property
    def losses(self) -> list[float]:
        return [step.loss for step in self.steps]

    @property
    def final_loss(self) -> float:
        return self.steps[-1].loss if self.steps else math.nan


# -- parameter vectors ------------------------------------------------------------------------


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


# -- rendering with gradients ---------------------------------------------------------------


class _Scenes:
    """prb scenes of the targets; targets under one camera (and resolution) share a scene, only the light moves."""

    def __init__(self, mi, targets: list[FitTarget], initial: dict, quality: Quality, spp: int, geometry_seed: int,
                 fabric: str | Path) -> None:  # fmt: skip
        self.mi = mi
        self.by_key: dict = {}
        self.keys = []
        for target in targets:
            key = (target.configuration.camera, target.configuration.sample, target.resolution)
            if key not in self.by_key:
                fibers = sample_fibers(target.configuration, fabric, target.resolution, quality, seed=geometry_seed)
                if fibers.count == 0:
                    raise ValueError(f"fit target {target.name!r}: the camera sees no fibers of the sample")
                with tempfile.TemporaryDirectory(prefix="swatchlab-fit-") as folder:
                    shapes = fiber_shapes(mi, fibers, initial, Path(folder))
                    scene = build_scene(mi, target.configuration, shapes, target.resolution, quality, spp,
                                        integrator="prb")  # fmt: skip
                self.by_key[key] = scene
            self.keys.append(key)
        self.tensors = [target.tensors(mi) for target in targets]

    def scene(self, index: int):
        return self.by_key[self.keys[index]]


def _set_parameters(mi, scene, parameters: dict):
    """The scene's fiber parameters set to `parameters`, each a fresh leaf with gradients on."""
    import drjit as dr

    values = mi.traverse(scene)
    for name, (_, _, is_rgb) in FIBER_PARAMETER_DOMAIN.items():
        leaf = mi.Color3f(_channels(parameters[name])) if is_rgb else mi.Float(float(parameters[name]))
        dr.enable_grad(leaf)
        values[f"fabric.bsdf.{name}"] = leaf
    values.update()
    return values


def loss_and_gradient(mi, scene, target: FitTarget, parameters: dict, *, spp: int, seed: int, tensors=None):
    """(loss, dLoss/dvalue per slot) of one target at `parameters`.

    The gradient: a prb render A at `seed` and its gradient pass at another seed,
    so 2 (A - T) dA multiplies two independent estimates and is unbiased.
    The loss reported: sum w (A - T)(B - T) with B an independent plain render;
    its expectation is the squared error of the *expected* render exactly. A
    plain (A - T)^2 would add the render's variance, which grows with some
    parameters (wide TT lobes): the reported loss would rise while the fit improves. `tensors`:
    the target's `tensors(mi)`, made once by a fit rather than uploaded again every step."""
    import drjit as dr

    move_light(mi, scene, target.configuration.light)
    values = _set_parameters(mi, scene, parameters)
    reference, weight, norm = tensors if tensors is not None else target.tensors(mi)
    with dr.suspend_grad():
        independent = mi.render(scene, seed=3 * seed + 2, spp=spp) - reference
    rendered = mi.render(scene, values, seed=3 * seed, seed_grad=3 * seed + 1, spp=spp)
    residual = rendered - reference
    unbiased = dr.sum(weight * dr.detach(residual) * independent, axis=None) / norm
    dr.backward(dr.sum(weight * dr.square(residual), axis=None) / norm)
    gradient = []
    for name, channel in SLOTS:
        grad = dr.grad(values[f"fabric.bsdf.{name}"])
        gradient.append(float(grad[channel][0] if FIBER_PARAMETER_DOMAIN[name][2] else grad[0]))
    return float(unbiased.array[0]), np.array(gradient)


def fit(
    targets: list[FitTarget],
    fabric: str | Path,
    initial: dict,
    settings: FitSettings = FitSettings(),
    *,
    on_step: Callable[[FitStep], None] | None = None,
) -> FitResult:
    """Fit the fiber parameters to `targets` from `initial` (manifest names); `fabric` is a preset name or
    a traced-fiber file. Returns the parameters of the last step and the loss and parameter history."""
    from render_backend.mitsuba_setup import load_mitsuba

    if not targets:
        raise ValueError("fit: no targets (the material has no fit shots?)")
    mi = load_mitsuba()
    quality = settings.quality if isinstance(settings.quality, Quality) else quality_preset(settings.quality)
    kind = settings.parameterisation
    x = project(to_vector(initial, kind), kind)
    started = time.perf_counter()
    scenes = _Scenes(mi, targets, from_vector(x, kind), quality, settings.spp, settings.geometry_seed, fabric)
    result = FitResult(parameters=from_vector(x, kind), initial=dict(initial), settings=settings, variant=mi.variant())
    first, second = np.zeros_like(x), np.zeros_like(x)
    beta1, beta2, eps = 0.9, 0.999, 1e-8
    decay = settings.final_lr_fraction ** (1.0 / max(settings.iterations - 1, 1))
    for iteration in range(settings.iterations):
        parameters = from_vector(x, kind)
        total, gradient = 0.0, np.zeros_like(x)
        for index, target in enumerate(targets):
            seed = settings.seed * 1_000_003 + iteration * len(targets) + index
            loss, grad = loss_and_gradient(mi, scenes.scene(index), target, parameters, spp=settings.spp, seed=seed,
                                           tensors=scenes.tensors[index])  # fmt: skip
            total += loss / len(targets)
            gradient += grad / len(targets)
        gradient = gradient * value_derivative(x, kind)
        gradient = np.where(np.isfinite(gradient), gradient, 0.0)
        first = beta1 * first + (1 - beta1) * gradient
        second = beta2 * second + (1 - beta2) * gradient**2
        step = first / (1 - beta1 ** (iteration + 1)) / (np.sqrt(second / (1 - beta2 ** (iteration + 1))) + eps)
        warmup = min(1.0, (iteration + 1) / max(settings.warmup_iterations, 1))
        x = project(x - settings.learning_rate * warmup * decay**iteration * step, kind)
        record = FitStep(iteration, total, parameters, time.perf_counter() - started)
        result.steps.append(record)
        if on_step:
            on_step(record)
    result.parameters = from_vector(x, kind)
    result.seconds = time.perf_counter() - started
    return result
