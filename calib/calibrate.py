"""Calibrate a chart shot: detect and sample the chart, render its reference, solve the matrix, report ΔE.

The render colour space is linear Rec.709 (sRGB primaries), D65 white. CIEDE2000
is computed per patch between the calibrated photograph and the render, both in
CIE Lab with D65 as white and the rendered white patch at its reference
luminance (its Y under D65), so the numbers read as for a chart under D65.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calib.chart_detection import (
    NEUTRAL_INDICES,
    PATCH_NAMES,
    WHITE_INDEX,
    ChartDetection,
    ChartNotFound,
    PatchSamples,
    detect_chart,
    sample_patches,
    verify_chart,
)
from calib.constrained_solve import CalibrationError, solve_white_constrained, white_residual
from calib.reference_chart import WAVELENGTHS_NM, reference_reflectances, render_reference
from configuration.vocabulary import REC709_LUMINANCE

VERDICTS = ((1.2, "very good"), (2.3, "good"), (3.4, "passable"))
# A 3x3 matrix fits a real chart to a few ΔE00; far beyond, the detection has found something else.
PLAUSIBLE_MEAN_DELTA_E = 8.0


@dataclass(frozen=True)
class PatchReport:
    index: int
    name: str
    delta_e_before: float | None
    delta_e: float | None
    excluded: bool
    reason: str | None


@dataclass(frozen=True)
class CalibrationResult:
    """A solved calibration and everything its report shows."""

    matrix: np.ndarray
    anchor_index: int
    anchor_warning: str | None
    white_residual: float
    delta_e: dict
    delta_e_before: dict
    patches: list[PatchReport]
    verdict: str
    detection: ChartDetection
    photo: PatchSamples
    rendered: PatchSamples
    render_seconds: float
    calibrated_rgb: np.ndarray = field(repr=False)  # 24 x 3, render colour space
    objective: str = "lsq"  # what the matrix minimised (solve_white_constrained's objective)

    def to_dict(self, shot: str) -> dict:
        return {
            "shot": shot,
            "matrix": self.matrix.tolist(),
            "objective": self.objective,
            "anchor_index": self.anchor_index,
            "anchor_warning": self.anchor_warning,
            "white_residual": self.white_residual,
            "delta_e": self.delta_e,
            "delta_e_before": self.delta_e_before,
            "patches": [p.__dict__ for p in self.patches],
            "verdict": self.verdict,
            "detection": self.detection.source,
        }


def verdict_for(mean_delta_e: float) -> str:
    """The report's verdict band for a mean CIEDE2000."""
    return next((label for limit, label in VERDICTS if mean_delta_e <= limit), "bad")


def rec709_to_lab(rgb: np.ndarray, white_y: float) -> np.ndarray:
    """Linear Rec.709 RGB to CIE Lab (D65), scaled so that luminance `white_y` becomes Y = 1."""
    import colour

    xyz = colour.RGB_to_XYZ(np.asarray(rgb) / white_y, colour.RGB_COLOURSPACES["sRGB"], apply_cctf_decoding=False)
    d65 = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    return colour.XYZ_to_Lab(xyz, d65)


def _luminance(rgb: np.ndarray) -> np.ndarray:
    return np.asarray(rgb) @ np.array(REC709_LUMINANCE)


def _white_reference_y(reference: str) -> float:
    """The white patch's luminance factor under D65 (about 0.9)."""
    import colour

    reflectance = reference_reflectances(reference)[WHITE_INDEX]
    sd = colour.SpectralDistribution(dict(zip(WAVELENGTHS_NM, reflectance, strict=True)))
    shape = colour.SpectralShape(WAVELENGTHS_NM[0], WAVELENGTHS_NM[-1], 5)
    d65 = colour.SDS_ILLUMINANTS["D65"].copy().align(shape)
    return float(colour.sd_to_XYZ(sd.align(shape), illuminant=d65)[1] / 100.0)


def _stats(values: np.ndarray) -> dict:
    return {
        "mean": float(np.mean(values)),
        "median": float(np.median(values)),
        "p90": float(np.percentile(values, 90)),
        "max": float(np.max(values)),
    }


def calibrate_chart(image: np.ndarray, clipped: np.ndarray | None, configuration, *, spp: int = 64,
                    seed: int = 0, objective: str = "lsq") -> CalibrationResult:  # fmt: skip
    """The whole of Khungurn et al. 2015, supplementary Section 4, for one linear chart photograph (H x W x 3) and its configuration.

    `objective`: what the white-exact matrix minimises over the other patches (`solve_white_constrained`):
    "lsq" the squared error in linear RGB, "ciede2000" the mean ΔE00 in this report's own Lab."""
    import colour

    detection = detect_chart(image, corners_px=configuration.chart.corners_px)
    # MCC's quads already sit inside the patches (about 55% of the pitch); hand-placed ones are whole.
    photo = sample_patches(image, clipped, detection, inner=0.8 if detection.source == "mcc" else 0.5)
    verify_chart(photo)
    height, width = image.shape[:2]
    reference = render_reference(configuration, (width, height), spp=spp, seed=seed)
    rendered = sample_patches(reference.image, None, ChartDetection(reference.quads, "projected"))

    reasons = {}
    for i in range(24):
        if photo.clipped_fraction[i] > 0.05:
            reasons[i] = f"{100 * photo.clipped_fraction[i]:.0f}% of its pixels clipped"
        elif photo.count[i] == 0:
            reasons[i] = "no pixels in the patch"
        elif rendered.excluded[i] or not np.all(np.isfinite(rendered.mean[i])):
            reasons[i] = "outside the rendered view"
    valid = np.array([i not in reasons for i in range(24)])
    anchor, warning = WHITE_INDEX, None
    if not valid[WHITE_INDEX]:
        candidates = [i for i in NEUTRAL_INDICES if valid[i]]
        if not candidates:
            raise CalibrationError("no neutral patch is usable as the white anchor (all clipped or unseen)")
        anchor = max(candidates, key=lambda i: _luminance(rendered.mean[i]))
        warning = f"the white patch is excluded ({reasons[WHITE_INDEX]}); anchored on {PATCH_NAMES[anchor]}"
    indices = np.flatnonzero(valid)
    # Lab scale: the rendered white (or the anchor, scaled by the reference's ratio) at its reference Y.
    white_y = _luminance(rendered.mean[WHITE_INDEX]) / _white_reference_y(configuration.chart.reference)
    matrix = solve_white_constrained(
        photo.mean[indices], rendered.mean[indices], int(np.flatnonzero(indices == anchor)[0]),
        objective=objective, reference_white=white_y,
    )  # fmt: skip
    calibrated = photo.mean @ matrix.T

    lab_render = rec709_to_lab(rendered.mean, white_y)
    delta_after = colour.delta_E(rec709_to_lab(calibrated, white_y), lab_render, method="CIE 2000")
    # Before: the camera's raw RGB read as Rec.709, brought to the render's white luminance.
    raw_scale = _luminance(rendered.mean[anchor]) / _luminance(photo.mean[anchor])
    delta_before = colour.delta_E(rec709_to_lab(photo.mean * raw_scale, white_y), lab_render, method="CIE 2000")
    patches = [
        PatchReport(i, PATCH_NAMES[i], float(delta_before[i]) if valid[i] else None,
                    float(delta_after[i]) if valid[i] else None, not valid[i], reasons.get(i))
        for i in range(24)
    ]  # fmt: skip
    stats = _stats(delta_after[valid])
    if stats["mean"] > PLAUSIBLE_MEAN_DELTA_E:
        raise ChartNotFound(
            f"the fit is implausible (mean ΔE00 {stats['mean']:.1f} after the matrix): the detected patches are"
            " probably not this chart's; give the patch area's corners as chart.corners_px"
        )
    return CalibrationResult(
        matrix=matrix,
        anchor_index=anchor,
        anchor_warning=warning,
        white_residual=white_residual(matrix, photo.mean[anchor], rendered.mean[anchor]),
        delta_e=stats,
        delta_e_before=_stats(delta_before[valid]),
        patches=patches,
        verdict=verdict_for(stats["mean"]),
        detection=detection,
        photo=photo,
        rendered=rendered,
        render_seconds=reference.seconds,
        calibrated_rgb=calibrated,
        objective=objective,
    )
