"""One photograph to fit: its configuration, calibrated linear RGB and per-pixel weights."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from configuration import Configuration


@dataclass(frozen=True)
class FitTarget:
    """One photograph to fit: its configuration, its calibrated linear RGB, and per-pixel weights (H x W, 0:
    outside the sample region or clipped); `yarn_period_px`, one yarn period in this image's pixels (the
    yarn-scale loss's low-pass, `fit.target_loss`)."""

    configuration: Configuration
    image: np.ndarray
    weight: np.ndarray
    name: str = ""
    yarn_period_px: float | None = None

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
        period = None if self.yarn_period_px is None else self.yarn_period_px / factor
        return FitTarget(self.configuration, image, weight, name=self.name, yarn_period_px=period)

    def loss(self, kind: str):
        """The objective of this target (`fit.target_loss`): `kind` "yarn-scale" (needs `yarn_period_px`) or
        "pixel"."""
        from fit.target_loss import LOSSES, TargetLoss

        if kind not in LOSSES:
            raise ValueError(f"loss {kind!r}: expected one of {', '.join(LOSSES)}")
        if kind == "yarn-scale" and self.yarn_period_px is None:
            raise ValueError(f"fit target {self.name!r}: the yarn-scale loss needs its yarn period in pixels")
        scale = self.yarn_period_px if kind == "yarn-scale" else None
        return TargetLoss.of(self.image, self.weight, scale, name=self.name)

