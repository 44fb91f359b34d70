"""Colour calibration: finding and sampling the chart, and the white-constrained colour matrix (Khungurn et al. 2015, supplementary Section 4)."""

from calib.chart_detection import (
    PATCH_NAMES,
    WHITE_INDEX,
    ChartDetection,
    ChartNotFound,
    PatchSamples,
    detect_chart,
    quads_from_corners,
    sample_patches,
    verify_chart,
)
from calib.constrained_solve import CalibrationError, apply_matrix, solve_white_constrained, white_residual

__all__ = [
    "PATCH_NAMES",
    "WHITE_INDEX",
    "CalibrationError",
    "ChartDetection",
    "ChartNotFound",
    "PatchSamples",
    "apply_matrix",
    "detect_chart",
    "quads_from_corners",
    "sample_patches",
    "solve_white_constrained",
    "verify_chart",
    "white_residual",
]
