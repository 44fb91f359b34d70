"""The fit's objective for one target, in NumPy: the squared error of the render against the photograph after
a linear operator L, over the target's own energy.

    loss = sum_usable (L(A) - L(T))^2 / sum_usable L(T)^2

with L either the yarn-scale low-pass (`loss="yarn-scale"`, the default) or the identity (`"pixel"`). The
yarn-scale L is `compare.texture.yarn_scale_lowpass`'s operator (a Gaussian of standard deviation one yarn
period, by normalised convolution over the usable pixels: L = diag(u / D) G diag(u), D = G u), so the loss is
the square of the comparison's `yarn_scale_error` (tested against it; the fit cannot import `compare`, a stage
above it). Why not the pixels: a procedural fabric's fibers never lie where the photographed sample's do, and
against an independent texture of the same statistics the pixel-wise optimum of an albedo scale k is
E[XY] / E[X^2] = mean^2 / (mean^2 + variance), darker than the truth; the low-pass averages that variance away.

L is linear, so the gradient of the loss with respect to the render is 2 L^T(u (L(A) - L(T))) / norm, an
adjoint image handed to the renderer's backward pass (`fit.gradient`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LOSSES = ("yarn-scale", "pixel")


@dataclass(frozen=True)
class TargetLoss:
    """The objective of one target: its usable pixels, the low-pass's scale (None: pixel-wise), L(T), the norm."""

    usable: np.ndarray  # H x W bool
    scale_px: float | None
    reference: np.ndarray  # L(T), H x W x 3, 0 outside the usable pixels
    norm: float
    coverage: np.ndarray | None  # D = G u (None: pixel-wise)

    @classmethod
    def of(cls, image: np.ndarray, weight: np.ndarray, scale_px: float | None, *, name: str = "") -> TargetLoss:
        usable = np.asarray(weight) > 0
        coverage = None
        if scale_px is not None:
            from scipy.ndimage import gaussian_filter

            if not (np.isfinite(scale_px) and scale_px > 0):
                raise ValueError(f"fit target {name!r}: yarn period {scale_px!r} px, expected a number > 0")
            coverage = gaussian_filter(usable.astype(np.float64), scale_px, mode="constant", cval=0.0)
        partial = cls(usable, scale_px, np.zeros(image.shape), 1.0, coverage)
        reference = partial.lowpass(image)
        norm = float(np.sum(reference**2))
        if not norm > 0:
            raise ValueError(f"fit target {name!r}: black over its usable pixels, nothing to fit to")
        return cls(usable, scale_px, reference, norm, coverage)

    def lowpass(self, image: np.ndarray) -> np.ndarray:
        """L(image): the usable pixels low-passed at the yarn scale (or as they are), 0 elsewhere."""
        mask = self.usable[..., None]
        image = np.where(mask, np.asarray(image, dtype=np.float64), 0.0)
        if self.scale_px is None:
            return image
        from scipy.ndimage import gaussian_filter

        blurred = gaussian_filter(image, (self.scale_px, self.scale_px, 0), mode="constant", cval=0.0)
        return np.where(mask, blurred / np.maximum(self.coverage, 1e-300)[..., None], 0.0)

    def adjoint(self, residual: np.ndarray) -> np.ndarray:
        """L^T(residual) (residual 0 outside the usable pixels): u G (u residual / D)."""
        mask = self.usable[..., None]
        residual = np.where(mask, residual, 0.0)
        if self.scale_px is None:
            return residual
        from scipy.ndimage import gaussian_filter

        scaled = residual / np.maximum(self.coverage, 1e-300)[..., None]
        return np.where(
            mask, gaussian_filter(scaled, (self.scale_px, self.scale_px, 0), mode="constant", cval=0.0), 0.0
        )

    def value(self, render: np.ndarray, independent: np.ndarray | None = None) -> float:
        """The loss of `render`; with `independent` (a render of its own seed), sum (L(A) - L(T))(L(B) - L(T))
        / norm, whose expectation is the loss of the expected render: the renders' own noise left out."""
        first = self.lowpass(render) - self.reference
        second = first if independent is None else self.lowpass(independent) - self.reference
        return float(np.sum(first * second)) / self.norm

    def render_gradient(self, render: np.ndarray) -> np.ndarray:
        """d loss / d render (H x W x 3) at `render`."""
        return 2.0 * self.adjoint(self.lowpass(render) - self.reference) / self.norm
