"""Images as the browser gets them: linear half-float buffers for the viewer, tone-mapped PNG thumbnails."""

from __future__ import annotations

import io

import numpy as np

from configuration.vocabulary import REC709_LUMINANCE

THUMBNAIL_MAX_WIDTH = 320
CHART_MAX_WIDTH = 960  # the calibration page's chart photograph


def rgb_of(channels: dict[str, np.ndarray]) -> np.ndarray:
    """The H x W x 3 RGB of a stored image (a one-channel image is shown grey)."""
    if "RGB" in channels:
        return channels["RGB"]
    first = next(iter(channels.values()))
    return np.repeat(first[..., None], 3, axis=2)


def half_float_buffer(rgb: np.ndarray) -> bytes:
    """Row-major, top row first, R G B interleaved, IEEE half floats little-endian. Values beyond
    half's range are clamped to its largest finite value; NaN becomes 0."""
    clean = np.nan_to_num(np.asarray(rgb, dtype=np.float32), nan=0.0, posinf=65504.0, neginf=-65504.0)
    return np.clip(clean, -65504.0, 65504.0).astype("<f2").tobytes()


def thumbnail_png(rgb: np.ndarray, width: int, *, display_referred: bool = False,
                  max_width: int = THUMBNAIL_MAX_WIDTH, white: float | None = None) -> bytes:  # fmt: skip
    """A PNG `width` pixels wide (at most `max_width`, never upscaled): box-downsampled, exposed so the
    linear value `white` is white (None: the 99th percentile of luminance), sRGB-encoded (display-referred
    images as they are)."""
    from PIL import Image

    rgb = np.nan_to_num(np.asarray(rgb, dtype=np.float64))
    factor = max(1, int(np.ceil(rgb.shape[1] / max(1, min(width, max_width)))))
    h, w = rgb.shape[0] // factor, rgb.shape[1] // factor
    if factor > 1 and h > 0 and w > 0:
        rgb = rgb[: h * factor, : w * factor].reshape(h, factor, w, factor, 3).mean(axis=(1, 3))
    if not display_referred:
        level = float(np.percentile(rgb @ np.array(REC709_LUMINANCE), 99)) if white is None else white
        v = np.clip(rgb / level if level > 0 else rgb, 0.0, 1.0)
        rgb = np.where(v <= 0.0031308, 12.92 * v, 1.055 * np.power(v, 1 / 2.4) - 0.055)
    pixels = (np.clip(rgb, 0.0, 1.0) * 255 + 0.5).astype(np.uint8)
    buffer = io.BytesIO()
    Image.fromarray(pixels, "RGB").save(buffer, format="PNG")
    return buffer.getvalue()


def calibrated_chart_png(rgb: np.ndarray, matrix, width: int, white: float | None = None) -> bytes:
    """A chart photograph (H x W x 3 camera RGB) with its colour matrix applied (render RGB = M @ camera
    RGB, 3x3), as a thumbnail `width` pixels wide, at most CHART_MAX_WIDTH; the linear render RGB `white`
    shown as white (None: the 99th percentile of luminance)."""
    calibrated = np.asarray(rgb, dtype=np.float64) @ np.asarray(matrix, dtype=np.float64).T
    return thumbnail_png(calibrated, width, max_width=CHART_MAX_WIDTH, white=white)
