"""Images as the browser gets them: linear half-float buffers for the viewer, tone-mapped PNG thumbnails exposed
as the viewer exposes the same image, and the colour scales of the error images' legends."""

from __future__ import annotations

import io

import numpy as np

from configuration.vocabulary import ERROR_IMAGE_SCALES, REC709_LUMINANCE

THUMBNAIL_MAX_WIDTH = 320
CHART_MAX_WIDTH = 960  # the calibration page's chart photograph
AUTO_EXPOSURE_PERCENTILE = 99  # the viewer's "auto": this percentile of the photograph's luminance is white
EV_STEP = 0.1  # the viewer's exposure is a whole number of tenths of a stop,
EV_RANGE = 16.0  # within +-16 stops
LEGEND_SAMPLES = 256  # colours of a legend's colour bar, low to high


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


def auto_exposure_ev(rgb: np.ndarray) -> float:
    """The exposure (stops, a multiple of EV_STEP) at which the AUTO_EXPOSURE_PERCENTILE of the image's Rec. 709
    luminance is white: what the viewer opens a shot at, and what its thumbnail is exposed at. 0 for a black
    image."""
    luminance = np.nan_to_num(np.asarray(rgb, dtype=np.float64)).reshape(-1, 3) @ np.array(REC709_LUMINANCE)
    level = float(np.percentile(luminance, AUTO_EXPOSURE_PERCENTILE, method="lower")) if luminance.size else 0.0
    if not level > 0:
        return 0.0
    return round(float(np.clip(round(-np.log2(level) / EV_STEP) * EV_STEP, -EV_RANGE, EV_RANGE)), 1)


def thumbnail_png(rgb: np.ndarray, width: int, *, display_referred: bool = False,
                  max_width: int = THUMBNAIL_MAX_WIDTH, white: float | None = None) -> bytes:  # fmt: skip
    """A PNG `width` pixels wide (at most `max_width`, never upscaled) of the image as the viewer shows it:
    exposed so the linear value `white` is white (None: as the viewer opens the image, `auto_exposure_ev`),
    clipped per pixel as the viewer clips, box-downsampled in that displayed linear light, sRGB-encoded
    (display-referred images: box-downsampled as they are)."""
    from PIL import Image

    rgb = np.nan_to_num(np.asarray(rgb, dtype=np.float64))
    if not display_referred:
        white = 2.0 ** -auto_exposure_ev(rgb) if white is None else white
        rgb = np.clip(rgb / white if white > 0 else rgb, 0.0, 1.0)
    factor = max(1, int(np.ceil(rgb.shape[1] / max(1, min(width, max_width)))))
    h, w = rgb.shape[0] // factor, rgb.shape[1] // factor
    if factor > 1 and h > 0 and w > 0:
        rgb = rgb[: h * factor, : w * factor].reshape(h, factor, w, factor, 3).mean(axis=(1, 3))
    if not display_referred:
        rgb = np.where(rgb <= 0.0031308, 12.92 * rgb, 1.055 * np.power(rgb, 1 / 2.4) - 0.055)
    pixels = (np.clip(rgb, 0.0, 1.0) * 255 + 0.5).astype(np.uint8)
    buffer = io.BytesIO()
    Image.fromarray(pixels, "RGB").save(buffer, format="PNG")
    return buffer.getvalue()


def calibrated_chart_png(rgb: np.ndarray, matrix, width: int, white: float | None = None) -> bytes:
    """A chart photograph (H x W x 3 camera RGB) with its colour matrix applied (render RGB = M @ camera
    RGB, 3x3), as a thumbnail `width` pixels wide, at most CHART_MAX_WIDTH; the linear render RGB `white`
    shown as white (None: `auto_exposure_ev`)."""
    calibrated = np.asarray(rgb, dtype=np.float64) @ np.asarray(matrix, dtype=np.float64).T
    return thumbnail_png(calibrated, width, max_width=CHART_MAX_WIDTH, white=white)


def legend_colours(name: str) -> list[list[int]] | None:
    """The colour bar of error image `name`'s legend: LEGEND_SAMPLES 8-bit sRGB colours from its scale's low
    to its high end, as the viewer shows the error image (its colormap's values, stored display-referred, times
    255); None for a linear error image, which the viewer draws through its exposure."""
    scale = ERROR_IMAGE_SCALES[name]
    if scale.colormap is None:
        return None
    import matplotlib

    colours = matplotlib.colormaps[scale.colormap](np.linspace(0.0, 1.0, LEGEND_SAMPLES))[:, :3]
    return np.round(np.asarray(colours, dtype=np.float32) * 255).astype(int).tolist()
