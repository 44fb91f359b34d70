"""Adam (Kingma and Ba 2015) in NumPy over the fit's parameter vector, with a warm-up and an exponential decay.

The learning rate ramps up linearly over `warmup_steps` (Adam's first steps
are full-size whatever the gradient's noise, and one noisy step can throw a
weakly seen parameter against its bound), then decays exponentially to
`final_fraction` of itself at the last step. Non-finite gradient entries count
as 0, so one bad pixel cannot poison the moments.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Adam:
    """One Adam state; `step(x, gradient)` returns the next x (unprojected: the caller keeps its bounds)."""

    learning_rate: float
    steps: int
    warmup_steps: int = 5
    final_fraction: float = 0.1
    beta1: float = 0.9
    beta2: float = 0.999
    epsilon: float = 1e-8
    taken: int = 0
    first: np.ndarray | None = field(default=None, repr=False)
    second: np.ndarray | None = field(default=None, repr=False)

    def rate(self, index: int) -> float:
        """The learning rate of step `index` (0-based): warm-up times exponential decay."""
        decay = self.final_fraction ** (1.0 / max(self.steps - 1, 1))
        warmup = min(1.0, (index + 1) / max(self.warmup_steps, 1))
        return self.learning_rate * warmup * decay**index

    def step(self, x: np.ndarray, gradient: np.ndarray) -> np.ndarray:
        gradient = np.where(np.isfinite(gradient), gradient, 0.0)
        if self.first is None:
            self.first, self.second = np.zeros_like(x), np.zeros_like(x)
        self.first = self.beta1 * self.first + (1 - self.beta1) * gradient
        self.second = self.beta2 * self.second + (1 - self.beta2) * gradient**2
        count = self.taken + 1
        move = self.first / (1 - self.beta1**count) / (np.sqrt(self.second / (1 - self.beta2**count)) + self.epsilon)
        x = x - self.rate(self.taken) * move
        self.taken = count
        return x
