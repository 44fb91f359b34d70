"""The calibration report as a picture: the detected chart, and per patch the calibrated photo beside the render."""

from __future__ import annotations

import os
import textwrap
from pathlib import Path

import numpy as np

from calib.calibrate import CalibrationResult
from calib.chart_detection import PATCH_NAMES, linear_to_preview
from calib.constrained_solve import apply_matrix

BAD_PATCH_DELTA_E = 3.4  # a patch beyond the "passable" band is labelled in red


def _encode_srgb(linear: np.ndarray) -> np.ndarray:
    linear = np.clip(linear, 0.0, 1.0)
    return np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * linear ** (1 / 2.4) - 0.055)


def constraint_line(result: CalibrationResult) -> str:
    """One line on the white constraint: the objective, the unconstrained 3x3's mean and white ΔE00, the cost."""
    free = result.constraint
    return (f"objective {result.objective}, white exact (residual {result.white_residual:.1e}): mean ΔE00 "
            f"{result.delta_e['mean']:.2f}; the unconstrained ΔE00-optimal 3x3: mean {free.delta_e['mean']:.2f}, "
            f"white ΔE00 {free.white_delta_e:.2f}; the constraint costs {free.cost:.2f} mean ΔE00")  # fmt: skip


def _draw_chart(axes, image: np.ndarray, result: CalibrationResult, title: str) -> None:
    from matplotlib.patches import Polygon

    axes.imshow(linear_to_preview(apply_matrix(image, result.matrix))[..., ::-1])
    for patch, quad in zip(result.patches, result.detection.quads, strict=True):
        axes.add_patch(Polygon(quad, closed=True, fill=False, lw=1.2, edgecolor="red" if patch.excluded else "lime"))
    axes.set_title(f"{title}: chart found by {result.detection.source} (matrix applied)", fontsize=10)
    axes.axis("off")


def _draw_patches(axes, result: CalibrationResult) -> None:
    from matplotlib.patches import Rectangle

    scale = result.rendered.mean[result.anchor_index].max() * 1.05
    for patch in result.patches:
        row, col = divmod(patch.index, 6)
        x, y = col, 3 - row
        photo = _encode_srgb(result.calibrated_rgb[patch.index] / scale)
        render = _encode_srgb(result.rendered.mean[patch.index] / scale)
        axes.add_patch(Rectangle((x + 0.05, y + 0.5), 0.9, 0.45, color=photo))
        axes.add_patch(Rectangle((x + 0.05, y + 0.05), 0.9, 0.45, color=render))
        label = f"ΔE {patch.delta_e:.2f}" if patch.delta_e is not None else f"excluded\n{patch.reason}"
        bad = patch.excluded or (patch.delta_e is not None and patch.delta_e > BAD_PATCH_DELTA_E)
        axes.text(x + 0.5, y + 0.5, label, ha="center", va="center", fontsize=7,
                  color="red" if bad else "black", bbox={"facecolor": "white", "alpha": 0.7, "lw": 0})  # fmt: skip
        axes.text(x + 0.5, y + 0.93, PATCH_NAMES[patch.index], ha="center", va="top", fontsize=5.5, color="0.2")
    stats = result.delta_e
    axes.set_title(
        f"calibrated photo (top) against render (bottom): {result.verdict}\nΔE00 mean {stats['mean']:.2f}, "
        f"median {stats['median']:.2f}, p90 {stats['p90']:.2f}, max {stats['max']:.2f}",
        fontsize=9,
    )
    axes.set_xlim(0, 6)
    axes.set_ylim(0, 4)
    axes.set_aspect("equal")
    axes.axis("off")


def _notes(result: CalibrationResult) -> list[tuple[str, str]]:
    """The lines under the two panels, with their colours: the constraint's cost, then any warnings."""
    notes = [(line, "0.15") for line in textwrap.wrap(constraint_line(result), 200)]
    if result.anchor_warning:
        notes.append((f"warning: {result.anchor_warning}", "darkorange"))
    if result.constraint.warning:
        notes += [(line, "red") for line in textwrap.wrap(f"warning: {result.constraint.warning}", 200)]
    return notes


def write_report_png(path: str | os.PathLike, image: np.ndarray, result: CalibrationResult, *, title: str) -> Path:
    """Left: the photograph's preview with the patch quads (red where excluded). Right: each patch, its
    calibrated photo colour (upper half) against the rendered reference (lower half), with its ΔE00. Below:
    the objective, the unconstrained 3x3's ΔE00 and what the white constraint costs, and the warnings.
    Written atomically (a temporary file renamed), the folder made if missing; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    notes = _notes(result)
    line_height = 0.22  # inches per note line
    height = 5.0 + line_height * len(notes)
    figure, (left, right) = plt.subplots(1, 2, figsize=(13, height), dpi=110, gridspec_kw={"width_ratios": [1.1, 1]})
    _draw_chart(left, image, result, title)
    _draw_patches(right, result)
    for k, (text, colour) in enumerate(notes):
        figure.text(0.01, (line_height * (len(notes) - k) - 0.06) / height, text, ha="left", va="center",
                    fontsize=8.5, color=colour)  # fmt: skip
    figure.tight_layout(rect=(0, (line_height * len(notes) + 0.1) / height, 1, 1 - 0.15 / height))
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp.png")
    try:
        figure.savefig(tmp)
    finally:
        plt.close(figure)
    tmp.replace(target)
    return target
