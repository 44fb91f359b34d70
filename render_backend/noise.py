"""A render's own Monte Carlo noise, estimated from two independent half-sample renders."""

from __future__ import annotations

import numpy as np


def relative_noise(first: np.ndarray, second: np.ndarray, region: np.ndarray | None = None) -> float:
    """The relative RMS noise of the mean of two independent renders, from their difference: the image's
    per-value variance is E[(first - second)^2] / 4. Over `region` (the sample region) where it holds
    lit pixels, else over all lit pixels; 0 for a black image."""
    image = 0.5 * (first + second)
    lit = image.mean(axis=2) > 0
    pixels = lit & region if region is not None and (lit & region).any() else lit
    mean = float(image[pixels].mean()) if pixels.any() else 0.0
    if mean <= 0:
        return 0.0
    difference = first[pixels].astype(np.float64) - second[pixels]
    return float(np.sqrt(np.mean(difference**2)) / 2 / mean)
