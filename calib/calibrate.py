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
from calib.objectives import delta_e_2000, unconstrained_optimum
from calib.reference_chart import WAVELENGTHS_NM, reference_reflectances, render_reference
from configuration.vocabulary import REC709_LUMINANCE

VERDICTS = ((1.2, "very good"), (2.3, "good"), (3.4, "passable"))
# What no 3x3 matrix fits to within this mean ΔE00, even without the white constraint, is not this chart's
# patches: measured, the unconstrained optimum is 18-20 on shuffled charts (false detections), about 1 on
# real linear ones and 6.5-7.8 on real ones through a camera JPEG's tone curve (kept, and warned about).
PLAUSIBLE_MEAN_DELTA_E = 10.0
# The objective `calibrate_chart` minimises unless told: benchmarks/calibration_vs_peers.py measured the mean
# ΔE00 of "ciede2000" below "lsq"'s on all 37 cases (0.841 against 0.979 mean) and its leave-one-out too.
DEFAULT_OBJECTIVE = "ciede2000"
# Mean ΔE00 the white constraint may cost before the report warns: measured, it costs 0.03-0.15 on linear
# raw data (the benchmark's 37 cases) and 5-12 on the same charts through sRGB's tone curve (a camera JPEG).
CONSTRAINT_COST_WARNING = 1.0


@dataclass(frozen=True)
class PatchReport:
    """One patch: its ΔE00 before and after the matrix (None when excluded), and its colours in linear
    Rec.709 (D65, the render's units): the calibrated photograph's and the rendered reference's."""

    index: int
    name: str
    delta_e_before: float | None
    delta_e: float | None
    excluded: bool
    reason: str | None
    calibrated_rgb: list[float] | None = None
    rendered_rgb: list[float] | None = None


@dataclass(frozen=True)
class ConstraintCost:
    """What matching the white exactly costs: the unconstrained ΔE00-optimal 3x3 on the same patches.

    `matrix`: that 3x3 (target = M @ camera); `delta_e`: its ΔE00 statistics over the valid patches (mean,
    median, p90, max); `white_delta_e`: its ΔE00 on the anchor patch (the white-exact matrix's is 0);
    `cost`: the white-exact matrix's mean ΔE00 minus its (>= 0); `warning`: why a cost above
    CONSTRAINT_COST_WARNING matters and what to do, else None."""

    matrix: np.ndarray
    delta_e: dict
    white_delta_e: float
    cost: float
    warning: str | None

    def to_dict(self) -> dict:
        return {"objective": "ciede2000", "matrix": self.matrix.tolist(), "delta_e": self.delta_e,
                "white_delta_e": self.white_delta_e}  # fmt: skip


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
    objective: str  # what the matrix minimised (solve_white_constrained's objective)
    constraint: ConstraintCost
    reference: dict  # the rendered reference: chart data set, light spectrum, spp, seed
    image_size: tuple[int, int]  # the photograph's width, height in pixels (the quads' frame)

    def to_dict(self, shot: str) -> dict:
        """The JSON report (`swatchlab calibrate --json`, the catalogue's copy)."""
        return {
            "shot": shot,
            "matrix": self.matrix.tolist(),
            "objective": self.objective,
            "anchor_index": self.anchor_index,
            "anchor_name": PATCH_NAMES[self.anchor_index],
            "anchor_warning": self.anchor_warning,
            "white_residual": self.white_residual,
            "delta_e": self.delta_e,
            "delta_e_before": self.delta_e_before,
            "unconstrained": self.constraint.to_dict(),
            "constraint_cost": self.constraint.cost,
            "constraint_warning": self.constraint.warning,
            "patches": [p.__dict__ for p in self.patches],
            "verdict": self.verdict,
            "detection": self.detection.source,
            "quads": np.asarray(self.detection.quads, dtype=float).round(2).tolist(),
            "image_size": list(self.image_size),
            "reference": self.reference,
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


def constraint_warning(cost: float, white_exact_mean: float, unconstrained_mean: float) -> str | None:
    """The report's warning when matching the white exactly costs more than CONSTRAINT_COST_WARNING mean ΔE00."""
    if not cost > CONSTRAINT_COST_WARNING:
        return None
    return (
        f"the white constraint costs {cost:.2f} mean ΔE00 (white exact {white_exact_mean:.2f}, the best"
        f" unconstrained 3x3 {unconstrained_mean:.2f}): no 3x3 matrix maps this photograph's white and its other"
        " patches together, so the camera's response is probably not linear. Likely causes: a camera JPEG (its"
        " tone curve) instead of the raw file, flare or veiling glare, clipped or underexposed patches. Calibrate"
        " from the raw file, shade the lens and the chart, or re-expose the chart shot"
    )


def constraint_cost(camera_rgb, target_rgb, white_exact, anchor: int, reference_white: float) -> ConstraintCost:
    """The white-exact matrix `white_exact` (3x3) against the unconstrained ΔE00-optimal 3x3 on the same N
    valid patches (`camera_rgb`, `target_rgb`: N x 3, linear; the target in Rec.709), the anchor being row
    `anchor`; Lab white at `reference_white` (Rec.709 Y in the target's units). Costs about 0.15 s."""
    camera = np.asarray(camera_rgb, dtype=float)
    target = np.asarray(target_rgb, dtype=float)
    matrix = unconstrained_optimum(camera, target, reference_white, starts=(white_exact,))
    delta = delta_e_2000(camera @ matrix.T, target, reference_white)
    white_exact_mean = float(np.mean(delta_e_2000(camera @ np.asarray(white_exact).T, target, reference_white)))
    stats = _stats(delta)
    cost = max(0.0, white_exact_mean - stats["mean"])  # >= 0 up to rounding: the white-exact one is a start
    return ConstraintCost(matrix=matrix, delta_e=stats, white_delta_e=float(delta[anchor]), cost=cost,
                          warning=constraint_warning(cost, white_exact_mean, stats["mean"]))  # fmt: skip


def _exclusions(photo: PatchSamples, rendered: PatchSamples) -> dict[int, str]:
    """Why a patch is left out of the fit, by index: clipped, empty, or outside the rendered view."""
    reasons = {}
    for i in range(24):
        if photo.clipped_fraction[i] > 0.05:
            reasons[i] = f"{100 * photo.clipped_fraction[i]:.0f}% of its pixels clipped"
        elif photo.count[i] == 0:
            reasons[i] = "no pixels in the patch"
        elif rendered.excluded[i] or not np.all(np.isfinite(rendered.mean[i])):
            reasons[i] = "outside the rendered view"
    return reasons


def _anchor(reasons: dict[int, str], rendered: PatchSamples) -> tuple[int, str | None]:
    """The patch the matrix matches exactly: the white, else the brightest valid neutral (with a warning)."""
    if WHITE_INDEX not in reasons:
        return WHITE_INDEX, None
    candidates = [i for i in NEUTRAL_INDICES if i not in reasons]
    if not candidates:
        raise CalibrationError("no neutral patch is usable as the white anchor (all clipped or unseen); re-expose"
                               " the chart shot so that a neutral patch is below clipping")  # fmt: skip
    anchor = max(candidates, key=lambda i: _luminance(rendered.mean[i]))
    return anchor, f"the white patch is excluded ({reasons[WHITE_INDEX]}); anchored on {PATCH_NAMES[anchor]}"


def _spectrum_label(spectrum) -> str:
    """A light spectrum in words: "D65", "blackbody 3200 K", "tabulated (81 samples)"."""
    if spectrum.kind == "blackbody":
        return f"blackbody {spectrum.kelvin:g} K"
    if spectrum.kind == "tabulated":
        return f"tabulated ({len(spectrum.values)} samples)"
    return spectrum.kind.upper() if spectrum.kind == "d65" else spectrum.kind


def calibrate_chart(image: np.ndarray, clipped: np.ndarray | None, configuration, *, spp: int = 64,
                    seed: int = 0, objective: str = DEFAULT_OBJECTIVE) -> CalibrationResult:  # fmt: skip
    """The whole of Khungurn et al. 2015, supplementary Section 4, for one linear chart photograph (H x W x 3) and its configuration.

    `spp`, `seed`: the reference render's samples per pixel and Monte Carlo seed. `objective`: what the
    white-exact matrix minimises over the other patches (`solve_white_constrained`): "ciede2000" the mean
    ΔE00 in this report's own Lab (the default, DEFAULT_OBJECTIVE), "lsq" the squared error in linear RGB.
    The unconstrained ΔE00-optimal 3x3 on the same patches is fitted beside it (`ConstraintCost`)."""
    detection = detect_chart(image, corners_px=configuration.chart.corners_px)
    # MCC's quads already sit inside the patches (about 55% of the pitch); hand-placed ones are whole.
    photo = sample_patches(image, clipped, detection, inner=0.8 if detection.source == "mcc" else 0.5)
    verify_chart(photo)
    height, width = image.shape[:2]
    reference = render_reference(configuration, (width, height), spp=spp, seed=seed)
    rendered = sample_patches(reference.image, None, ChartDetection(reference.quads, "projected"))

    reasons = _exclusions(photo, rendered)
    valid = np.array([i not in reasons for i in range(24)])
    anchor, warning = _anchor(reasons, rendered)
    indices = np.flatnonzero(valid)
    anchor_row = int(np.flatnonzero(indices == anchor)[0])
    # Lab scale: the rendered white (or the anchor, scaled by the reference's ratio) at its reference Y.
    white_y = _luminance(rendered.mean[WHITE_INDEX]) / _white_reference_y(configuration.chart.reference)
    matrix = solve_white_constrained(photo.mean[indices], rendered.mean[indices], anchor_row, objective=objective,
                                     reference_white=white_y)  # fmt: skip
    calibrated = photo.mean @ matrix.T
    delta_after = delta_e_2000(calibrated, rendered.mean, white_y)
    # Before: the camera's raw RGB read as Rec.709, brought to the render's white luminance.
    raw_scale = _luminance(rendered.mean[anchor]) / _luminance(photo.mean[anchor])
    delta_before = delta_e_2000(photo.mean * raw_scale, rendered.mean, white_y)
    constraint = constraint_cost(photo.mean[indices], rendered.mean[indices], matrix, anchor_row, white_y)
    if constraint.delta_e["mean"] > PLAUSIBLE_MEAN_DELTA_E:
        raise ChartNotFound(
            f"the fit is implausible (mean ΔE00 {delta_after[valid].mean():.1f} after the matrix, and no 3x3 matrix"
            f" does better than {constraint.delta_e['mean']:.1f}): the detected patches are probably not this"
            " chart's (give the patch area's corners as chart.corners_px), or the photograph is far from linear"
            " (calibrate from the raw file, not a camera JPEG)"
        )
    patches = [
        PatchReport(i, PATCH_NAMES[i], float(delta_before[i]) if valid[i] else None,
                    float(delta_after[i]) if valid[i] else None, not valid[i], reasons.get(i),
                    calibrated[i].tolist() if valid[i] else None,
                    rendered.mean[i].tolist() if np.all(np.isfinite(rendered.mean[i])) else None)
        for i in range(24)
    ]  # fmt: skip
    stats = _stats(delta_after[valid])
    return CalibrationResult(
        matrix=matrix, anchor_index=anchor, anchor_warning=warning,
        white_residual=white_residual(matrix, photo.mean[anchor], rendered.mean[anchor]),
        delta_e=stats, delta_e_before=_stats(delta_before[valid]), patches=patches, verdict=verdict_for(stats["mean"]),
        detection=detection, photo=photo, rendered=rendered, render_seconds=reference.seconds,
        calibrated_rgb=calibrated, objective=objective, constraint=constraint,
        reference={"chart": configuration.chart.reference, "spp": spp, "seed": seed,
                   "light_spectrum": _spectrum_label(configuration.light.spectrum),
                   "render_seconds": reference.seconds},
        image_size=(width, height),
    )  # fmt: skip
