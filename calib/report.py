"""The calibration report as a picture: the detected chart, and per patch the calibrated photo beside the render."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from calib.calibrate import CalibrationResult
from calib.chart_detection import PATCH_NAMES, linear_to_preview
from calib.constrained_solve import apply_matrix


def _encode_srgb(linear: np.ndarray) -> np.ndarray:
    linear = np.clip(linear, 0.0, 1.0)
    return np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * linear ** (1 / 2.4) - 0.055)


def write_report_png(path: str | os.PathLike, image: np.ndarray, result: CalibrationResult, *, title: str) -> Path:
    """Left: the photograph's preview with the patch quads (red where excluded). Right: each patch, its
    calibrated photo colour (upper half) against the rendered reference (lower half), with its ΔE00."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon, Rectangle

    figure, (left, right) = plt.subplots(1, 2, figsize=(13, 5), dpi=110, gridspec_kw={"width_ratios": [1.1, 1]})
    left.imshow(linear_to_preview(apply_matrix(image, result.matrix))[..., ::-1])
    for patch, quad in zip(result.patches, result.detection.quads, strict=True):
        left.add_patch(Polygon(quad, closed=True, fill=False, lw=1.2, edgecolor="red" if patch.excluded else "lime"))
    left.set_title(f"{title}: chart found by {result.detection.source} (matrix applied)", fontsize=10)
    left.axis("off")
    scale = result.rendered.mean[result.anchor_index].max() * 1.05
    for patch in result.patches:
        row, col = divmod(patch.index, 6)
        x, y = col, 3 - row
        photo = _encode_srgb(result.calibrated_rgb[patch.index] / scale)
        render = _encode_srgb(result.rendered.mean[patch.index] / scale)
        right.add_patch(Rectangle((x + 0.05, y + 0.5), 0.9, 0.45, color=photo))
        right.add_patch(Rectangle((x + 0.05, y + 0.05), 0.9, 0.45, color=render))
        label = f"ΔE {patch.delta_e:.2f}" if patch.delta_e is not None else f"excluded\n{patch.reason}"
        bad = patch.excluded or (patch.delta_e is not None and patch.delta_e > 3.4)
        right.text(x + 0.5, y + 0.5, label, ha="center", va="center", fontsize=7,
                   color="red" if bad else "black", bbox={"facecolor": "white", "alpha": 0.7, "lw": 0})  # fmt: skip
        right.text(x + 0.5, y + 0.93, PATCH_NAMES[patch.index], ha="center", va="top", fontsize=5.5, color="0.2")
    stats = result.delta_e
    right.set_title(
        f"calibrated photo (top) against render (bottom): {result.verdict}\nΔE00 mean {stats['mean']:.2f}, "
        f"median {stats['median']:.2f}, p90 {stats['p90']:.2f}, max {stats['max']:.2f}; white residual "
        f"{result.white_residual:.1e}",
        fontsize=9,
    )
    right.set_xlim(0, 6)
    right.set_ylim(0, 4)
    right.set_aspect("equal")
    right.axis("off")
    if result.anchor_warning:
        figure.text(0.5, 0.02, result.anchor_warning, ha="center", color="darkorange")
    figure.tight_layout()
    target = Path(path)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp.png")
    figure.savefig(tmp)
    plt.close(figure)
    tmp.replace(target)
    return target
