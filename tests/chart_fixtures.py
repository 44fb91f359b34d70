"""A flat, synthetic ColorChecker image for detection tests (the classic chart's sRGB values, linearised)."""

import numpy as np

# The classic ColorChecker's 24 patches in 8-bit sRGB, row by row (dark skin ... black).
COLORCHECKER_SRGB8 = (
    (115, 82, 68),
    (194, 150, 130),
    (98, 122, 157),
    (87, 108, 67),
    (133, 128, 177),
    (103, 189, 170),
    (214, 126, 44),
    (80, 91, 166),
    (193, 90, 99),
    (94, 60, 108),
    (157, 188, 64),
    (224, 163, 46),
    (56, 61, 150),
    (70, 148, 73),
    (175, 54, 60),
    (231, 199, 31),
    (187, 86, 149),
    (8, 133, 161),
    (243, 243, 242),
    (200, 200, 200),
    (160, 160, 160),
    (122, 122, 121),
    (85, 85, 85),
    (52, 52, 52),
)


def srgb_to_linear(srgb8: np.ndarray) -> np.ndarray:
    """The sRGB transfer function inverted (IEC 61966-2-1)."""
    value = np.asarray(srgb8, dtype=np.float64) / 255.0
    return np.where(value <= 0.04045, value / 12.92, ((value + 0.055) / 1.055) ** 2.4)


def chart_scene(height: int, width: int) -> np.ndarray:
    """A ColorChecker filling most of the frame on a dark holder, linear RGB."""
    scene = np.full((height, width, 3), 0.02)
    colours = srgb_to_linear(np.array(COLORCHECKER_SRGB8)).reshape(4, 6, 3)
    chart_w, chart_h = int(width * 0.8), int(width * 0.8 * 4 / 6)
    x0, y0 = (width - chart_w) // 2, (height - chart_h) // 2
    scene[y0 : y0 + chart_h, x0 : x0 + chart_w] = 0.03  # the chart's black frame
    pitch = chart_w / 6
    gap = pitch * 0.12
    for row in range(4):
        for col in range(6):
            ya, xa = int(y0 + row * pitch + gap), int(x0 + col * pitch + gap)
            yb, xb = int(y0 + (row + 1) * pitch - gap), int(x0 + (col + 1) * pitch - gap)
            scene[ya:yb, xa:xb] = colours[row, col]
    return scene


def tone_curved(linear: np.ndarray, white: float = 0.8) -> np.ndarray:
    """Linear camera values through sRGB's tone curve, the brightest value at `white` first: what a camera
    JPEG stores instead of the raw file's linear values."""
    v = np.clip(white * linear / np.max(linear), 0.0, 1.0)
    return np.where(v <= 0.0031308, 12.92 * v, 1.055 * v ** (1 / 2.4) - 0.055)
