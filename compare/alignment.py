"""Optional sub-pixel alignment of a render to its photograph by phase correlation (off by default)."""

from __future__ import annotations

import numpy as np

from configuration.vocabulary import REC709_LUMINANCE

_LUMINANCE = np.array(REC709_LUMINANCE)


def phase_correlation_shift(photo: np.ndarray, render: np.ndarray, *, upsample: int = 10) -> tuple[float, float]:
    """(dy, dx) that moves `render` onto `photo`, to 1/`upsample` of a pixel: the peak of the normalised
    cross-power spectrum, refined on an upsampled grid around it (parabolic fits on each axis)."""
    a = photo @ _LUMINANCE
    b = render @ _LUMINANCE
    window = np.outer(np.hanning(a.shape[0]), np.hanning(a.shape[1]))
    fa, fb = np.fft.fft2((a - a.mean()) * window), np.fft.fft2((b - b.mean()) * window)
    cross = fa * np.conj(fb)
    cross /= np.maximum(np.abs(cross), 1e-30)
    correlation = np.real(np.fft.ifft2(cross))
    peak = np.unravel_index(int(np.argmax(correlation)), correlation.shape)
    shift = []
    for axis, size in enumerate(correlation.shape):
        index = list(peak)
        around = []
        for offset in (-1, 0, 1):
            index[axis] = (peak[axis] + offset) % size
            around.append(correlation[tuple(index)])
        left, centre, right = around
        denominator = left - 2 * centre + right
        fraction = 0.5 * (left - right) / denominator if abs(denominator) > 1e-12 else 0.0
        value = peak[axis] + float(np.clip(fraction, -0.5, 0.5))
        if value > size / 2:
            value -= size
        shift.append(round(value * upsample) / upsample)
    return shift[0], shift[1]


def shifted(image: np.ndarray, shift: tuple[float, float]) -> np.ndarray:
    """`image` moved by (dy, dx) pixels (cubic spline; edges repeat)."""
    from scipy.ndimage import shift as ndimage_shift

    return np.stack([ndimage_shift(image[..., c], shift, order=3, mode="nearest") for c in range(3)], axis=-1)
