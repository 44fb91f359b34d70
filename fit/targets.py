"""One photograph to fit: its configuration, calibrated linear RGB and per-pixel weights."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from configuration import Configuration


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
