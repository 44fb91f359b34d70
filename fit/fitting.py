"""Fit the fiber model's parameters to photographs: Adam over the rescaled parameters, prb gradients.

The unknowns and their rescaling are `fit.parameters` (Khungurn et al. 2015,
supplementary Section 3), the loss and its gradient per target
`fit.gradient`, the optimiser `fit.optimiser`. The chain rule through
r_p^-1 is applied here (r_p is piecewise linear, its derivative is exact);
Mitsuba only supplies dLoss/dvalue. The loss of a step is the mean over the
targets.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fit.gradient import PrbScenes, loss_and_gradient
from fit.optimiser import Adam
from fit.parameters import from_vector, project, to_vector, value_derivative
from fit.settings import FitSettings
from fit.targets import FitTarget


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


def fit(
    targets: list[FitTarget],
    fabric: str | Path,
    initial: dict,
    settings: FitSettings,
    *,
    on_step: Callable[[FitStep], None] | None = None,
) -> FitResult:
    """Fit the fiber parameters to `targets` from `initial` (manifest names); `fabric` is a preset name or
    a traced-fiber file. Returns the parameters of the last step and the loss and parameter history."""
    from render_backend.mitsuba_setup import load_mitsuba

    if not targets:
        raise ValueError("fit: no targets (the material has no fit shots?)")
    mi = load_mitsuba()
    quality = settings.preset
    kind = settings.parameterisation
    x = project(to_vector(initial, kind), kind)
    started = time.perf_counter()
    scenes = PrbScenes(mi, targets, from_vector(x, kind), quality, settings.spp, settings.geometry_seed, fabric)
    result = FitResult(parameters=from_vector(x, kind), initial=dict(initial), settings=settings, variant=mi.variant())
    adam = Adam(settings.learning_rate, settings.iterations, warmup_steps=settings.warmup_iterations,
                final_fraction=settings.final_lr_fraction)
    for iteration in range(settings.iterations):
        parameters = from_vector(x, kind)
        total, gradient = 0.0, np.zeros_like(x)
        for index, target in enumerate(targets):
            seed = settings.seed * 1_000_003 + iteration * len(targets) + index
            loss, grad = loss_and_gradient(mi, scenes.scene(index), target, parameters, spp=settings.spp, seed=seed,
                                           tensors=scenes.tensors[index])  # fmt: skip
            total += loss / len(targets)
            gradient += grad / len(targets)
        x = project(adam.step(x, gradient * value_derivative(x, kind)), kind)
        record = FitStep(iteration, total, parameters, time.perf_counter() - started)
        result.steps.append(record)
        if on_step:
            on_step(record)
    result.parameters = from_vector(x, kind)
    result.seconds = time.perf_counter() - started
    return result
