"""Find a ColorChecker in a linear photograph and sample its 24 patches.

OpenCV's MCC detector needs an 8-bit BGR image, so it runs on a tone-mapped
preview; the patches are then sampled from the *linear* image inside the
returned quads (their central part, clipped pixels rejected, a trimmed mean).
Where detection fails, the manifest's `chart.corners_px` (the patch area's four
outer corners, as one places them by hand in darktable) give the quads.
A detection is verified before it is trusted: the neutral row must darken from
white to black, so a false positive or a mis-ordered chart is refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from configuration.vocabulary import REC709_LUMINANCE

# The classic 24-patch chart, row by row from the dark-skin corner.
PATCH_NAMES = (
    "dark skin", "light skin", "blue sky", "foliage", "blue flower", "bluish green",
    "orange", "purplish blue", "moderate red", "purple", "yellow green", "orange yellow",
    "blue", "green", "red", "yellow", "magenta", "cyan",
    "white 9.5", "neutral 8", "neutral 6.5", "neutral 5", "neutral 3.5", "black 2",
)  # fmt: skip
WHITE_INDEX = 18
NEUTRAL_INDICES = tuple(range(18, 24))
MAX_CLIPPED_FRACTION = 0.05
_PATCH_MARGIN = 0.1  # of the patch pitch, on each side: the gap between patches


class ChartNotFound(ValueError):
    """No trustworthy chart in the image; the message says what was tried."""


@dataclass(frozen=True)
class ChartDetection:
    """The 24 patch quads (24 x 4 x 2 pixel coordinates x, y; patch order as PATCH_NAMES)."""

    quads: np.ndarray
    source: str  # "mcc" or "corners_px"
    cost: float = 0.0


@dataclass(frozen=True)
class PatchSamples:
    """Per patch: trimmed mean and std of the linear RGB, pixels used, and the clipped share."""

    mean: np.ndarray  # 24 x 3
    std: np.ndarray  # 24 x 3
    count: np.ndarray  # 24
    clipped_fraction: np.ndarray  # 24

    @property
    def excluded(self) -> np.ndarray:
        """Patches not to trust: more than 5% clipped, or no pixel left."""
        return (self.clipped_fraction > MAX_CLIPPED_FRACTION) | (self.count == 0)


def linear_to_preview(rgb: np.ndarray) -> np.ndarray:
    """An 8-bit BGR preview of a linear RGB image (99th percentile to white, gamma 2.2) for the detector."""
    scale = float(np.percentile(rgb, 99)) or 1.0
    preview = np.clip(rgb / scale, 0.0, 1.0) ** (1 / 2.2)
    return np.ascontiguousarray((preview * 255 + 0.5).astype(np.uint8)[..., ::-1])


def quads_from_corners(corners_px) -> np.ndarray:
    """Patch quads from the patch area's four outer corners (dark skin's, brown to the right; then clockwise)."""
    import cv2

    corners = np.asarray(corners_px, dtype=np.float32)
    if corners.shape != (4, 2):
        raise ValueError(f"corners_px: expected 4 [x, y] pairs, got shape {corners.shape}")
    unit = np.float32([[0, 0], [1, 0], [1, 1], [0, 1]])
    homography = cv2.getPerspectiveTransform(unit, corners)
    quads = []
    for row in range(4):
        for col in range(6):
            u0, u1 = (col + _PATCH_MARGIN) / 6, (col + 1 - _PATCH_MARGIN) / 6
            v0, v1 = (row + _PATCH_MARGIN) / 4, (row + 1 - _PATCH_MARGIN) / 4
            square = np.float32([[[u0, v0], [u1, v0], [u1, v1], [u0, v1]]])
            quads.append(cv2.perspectiveTransform(square, homography)[0])
    return np.array(quads)


def detect_chart(rgb: np.ndarray, *, corners_px=None) -> ChartDetection:
    """The chart's patch quads: from `corners_px` when given, else OpenCV's MCC detector on a preview."""
    if corners_px is not None:
        return ChartDetection(quads=quads_from_corners(corners_px), source="corners_px")
    import cv2

    detector = cv2.mcc.CCheckerDetector_create()
    detector.setColorChartType(cv2.mcc.MCC24)
    if not detector.process(linear_to_preview(rgb)):
        raise ChartNotFound(
            "no ColorChecker found by the MCC detector; give the patch area's corners as chart.corners_px"
        )
    checker = detector.getBestColorChecker()
    quads = np.asarray(checker.getColorCharts(), dtype=np.float64).reshape(24, 4, 2)
    return ChartDetection(quads=quads, source="mcc", cost=float(checker.getCost()))


def _quad_mask(shape: tuple[int, int], quad: np.ndarray, inner: float) -> np.ndarray:
    import cv2

    centre = quad.mean(axis=0)
    shrunk = centre + inner * (quad - centre)
    mask = np.zeros(shape, dtype=np.uint8)
    cv2.fillConvexPoly(mask, np.round(shrunk * 16).astype(np.int32), 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def sample_patches(rgb: np.ndarray, clipped: np.ndarray | None, detection: ChartDetection, *, inner: float = 0.5,
                   trim: float = 0.1) -> PatchSamples:  # fmt: skip
    """Sample the linear image in the central `inner` part of each quad; drop clipped pixels, then the
    `trim` share of darkest and brightest (by luminance) before averaging."""
    height, width = rgb.shape[:2]
    clipped = np.zeros((height, width), bool) if clipped is None else clipped
    means, stds, counts, clipped_share = [], [], [], []
    for quad in detection.quads:
        mask = _quad_mask((height, width), quad, inner)
        total = int(mask.sum())
        bad = int((mask & clipped).sum())
        pixels = rgb[mask & ~clipped].astype(np.float64)
        if len(pixels):
            luminance = pixels @ np.array(REC709_LUMINANCE)
            order = np.argsort(luminance)
            cut = int(len(pixels) * trim)
            kept = pixels[order[cut : len(pixels) - cut]] if len(pixels) - 2 * cut > 0 else pixels
        else:
            kept = np.zeros((0, 3))
        means.append(kept.mean(axis=0) if len(kept) else np.full(3, np.nan))
        stds.append(kept.std(axis=0) if len(kept) else np.full(3, np.nan))
        counts.append(len(kept))
        clipped_share.append(bad / total if total else 1.0)
    return PatchSamples(np.array(means), np.array(stds), np.array(counts), np.array(clipped_share))


def verify_chart(samples: PatchSamples) -> None:
    """Refuse a detection whose neutral row does not darken from white to black (a false positive,
    or a chart read in the wrong order). Clipped neutrals are skipped."""
    luminance = samples.mean @ np.array(REC709_LUMINANCE)
    neutrals = [i for i in NEUTRAL_INDICES if not samples.excluded[i]]
    values = luminance[neutrals]
    if len(neutrals) < 3 or not np.all(np.diff(values) < 0):
        shown = ", ".join(f"{PATCH_NAMES[i]} {luminance[i]:.4g}" for i in NEUTRAL_INDICES)
        raise ChartNotFound(f"the detected chart's neutral row does not darken from white to black ({shown})")
    chromatic = [i for i in range(18) if not samples.excluded[i]]
    white_seen = not samples.excluded[WHITE_INDEX]
    if white_seen and chromatic and not luminance[WHITE_INDEX] > np.max(luminance[chromatic]):
        raise ChartNotFound("the detected chart's white is not its brightest patch: not a ColorChecker in this order")
