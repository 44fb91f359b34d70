"""Is the manifest's geometry right? The chart's patch centres in the photograph against their projection
through the shot's configuration, and the camera pose the chart itself gives (OpenCV's `solvePnP`).

The detector's quads (MCC fits a chart model; measured 0.4-1.9 px RMS off the true centres on renders at
320 x 240 and 640 x 480) are only a start: each patch's centre is refined to the centroid of its own pixels,
weighted by how much of each pixel the patch covers (its luminance between the gap's and the patch's own), in
a window laid out by the chart's homography. The projection's counterpart is the area centroid of the
projected patch quad, so the two agree exactly for a photograph rendered from the manifest's geometry.
Pixel coordinates here are swatchlab's (a pixel's corner at 0, its centre at +0.5), as `project_points`'.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from calib.chart_detection import PATCH_NAMES, ChartDetection
from configuration import Camera, Configuration
from configuration.vocabulary import REC709_LUMINANCE

# Reprojection error (RMS over the patches, pixels) above which `calibrate` warns that the geometry is wrong.
GEOMETRY_WARNING_PX = 2.0
# A pose needs patches at least this far apart (pixels) and a chart seen at most this far from face-on.
MIN_PATCH_PITCH_PX = 8.0
MAX_OBLIQUITY_DEG = 70.0
MIN_PATCHES = 6
# The refinement's window and the patch's core, half-widths in patch pitches: a patch spans +-0.4 (its
# margin is 0.1 of the pitch on each side), the next patch begins at 0.6.
_WINDOW = 0.55
_CORE = 0.25
_GAP = (0.45, 0.55)
_MIN_CONTRAST = 0.2  # |patch - gap| luminance as a share of the brighter: below it a patch's edge is not seen


class PoseError(ValueError):
    """No trustworthy pose from this chart shot; the message says why and what to do."""


@dataclass(frozen=True)
class PatchCentres:
    """Refined patch centres (24 x 2, swatchlab pixels) and which of them could be measured (24, bool)."""

    centres: np.ndarray
    usable: np.ndarray
    pitch_px: float


@dataclass(frozen=True)
class GeometryCheck:
    """The chart's measured patch centres against the projected ones: per patch and RMS / max in pixels."""

    detected_px: np.ndarray  # 24 x 2
    projected_px: np.ndarray  # 24 x 2
    usable: np.ndarray  # 24 bool
    rms_px: float
    max_px: float
    warning: str | None

    def to_dict(self) -> dict:
        """The JSON the calibration stores (`report["geometry"]`): what the gallery draws over the photograph."""
        errors = np.linalg.norm(self.detected_px - self.projected_px, axis=1)
        return {
            "rms_px": self.rms_px, "max_px": self.max_px, "threshold_px": GEOMETRY_WARNING_PX,
            "warning": self.warning, "patches_used": int(self.usable.sum()),
            "patches": [{"index": i, "name": PATCH_NAMES[i], "detected_px": self.detected_px[i].round(3).tolist(),
                         "projected_px": self.projected_px[i].round(3).tolist(),
                         "error_px": float(errors[i]) if self.usable[i] else None} for i in range(24)],
        }  # fmt: skip


@dataclass(frozen=True)
class PoseSolution:
    """The camera pose the chart gives, the reprojection error before (the manifest's) and after (solved)."""

    camera: Camera
    before: GeometryCheck
    after: GeometryCheck

    def manifest_lines(self) -> list[str]:
        """The `[camera]` lines that put the manifest's camera where the chart says it is."""
        camera = self.camera

        def vector(v):
            return "[" + ", ".join(f"{x:.5f}" for x in v) + "]"

        return ["[camera]", f"position = {vector(camera.position)}", f"target = {vector(camera.target)}",
                f"up = {vector(camera.up)}"]  # fmt: skip

    def to_dict(self) -> dict:
        return {"position": list(self.camera.position), "target": list(self.camera.target),
                "up": list(self.camera.up), "manifest_lines": self.manifest_lines(),
                "before": self.before.to_dict(), "after": self.after.to_dict()}  # fmt: skip


def polygon_centroid(polygon: np.ndarray) -> np.ndarray:
    """The area centroid of a simple polygon (N x 2), by the shoelace formula.

    >>> polygon_centroid(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]])).tolist()
    [1.0, 0.5]
    """
    x, y = np.asarray(polygon, float).T
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    area = cross.sum() / 2
    return np.array([((x + x1) * cross).sum(), ((y + y1) * cross).sum()]) / (6 * area)


def _layout_centres() -> np.ndarray:
    """The patch centres in chart layout units (column, row), patch order."""
    return np.array([[col, row] for row in range(4) for col in range(6)], dtype=np.float64)


def projected_patch_centres(configuration: Configuration, resolution: tuple[int, int]) -> np.ndarray:
    """Each patch's projected quad's area centroid (24 x 2, swatchlab pixels): where its pixels' centroid lies."""
    from render_backend.chart_scene import patch_corners_world, project_points

    quads = project_points(configuration, resolution, patch_corners_world(configuration).reshape(-1, 3))
    return np.array([polygon_centroid(quad) for quad in quads.reshape(24, 4, 2)])


def _square(homography: np.ndarray, centre: np.ndarray, half: float) -> np.ndarray:
    import cv2

    square = centre + half * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64)
    return cv2.perspectiveTransform(square[None], homography)[0]


def _polygon_mask(shape, polygon: np.ndarray) -> np.ndarray:
    import cv2

    mask = np.zeros(shape, np.uint8)
    # fillConvexPoly puts pixel centres on integers: shift swatchlab's coordinates by -0.5.
    cv2.fillConvexPoly(mask, np.round((polygon - 0.5) * 16).astype(np.int32), 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def refine_patch_centres(image: np.ndarray, clipped: np.ndarray | None, detection: ChartDetection, *,
                         iterations: int = 2) -> PatchCentres:  # fmt: skip
    """Each patch's centroid in the linear photograph (H x W x 3), starting from `detection`'s quads.

    The chart's homography (layout units to pixels, fitted to the current centres) lays out a window of
    +-0.55 pitch per patch; a pixel's weight is its luminance between the gap's (the window's rim, 0.45-0.55)
    and the patch core's (+-0.25) medians, clipped to [0, 1]: its share covered by the patch. A patch with
    too little contrast against the gap (under 20% of the brighter), or a clipped pixel in its window, is not
    measured."""
    import cv2

    detected = np.asarray(detection.quads, float).mean(axis=1)
    # OpenCV's detector puts pixel centres on integers; a hand-placed corners_px is in image coordinates too.
    centres = detected + 0.5
    luminance = np.asarray(image, np.float64) @ np.array(REC709_LUMINANCE)
    height, width = luminance.shape
    ys, xs = np.mgrid[0:height, 0:width]
    layout = _layout_centres()
    usable = np.ones(24, bool)
    for _ in range(iterations):
        homography, _ = cv2.findHomography(layout[usable], centres[usable])
        if homography is None:
            break
        refined, measured = centres.copy(), np.zeros(24, bool)
        for index in range(24):
            window = _polygon_mask((height, width), _square(homography, layout[index], _WINDOW))
            core = _polygon_mask((height, width), _square(homography, layout[index], _CORE))
            rim = window & ~_polygon_mask((height, width), _square(homography, layout[index], _GAP[0]))
            if not core.any() or not rim.any() or (clipped is not None and clipped[window].any()):
                continue
            patch, gap = float(np.median(luminance[core])), float(np.median(luminance[rim]))
            if abs(patch - gap) < _MIN_CONTRAST * max(abs(patch), abs(gap), 1e-30):
                continue
            weight = np.clip((luminance[window] - gap) / (patch - gap), 0.0, 1.0)
            refined[index] = [np.sum(weight * (xs[window] + 0.5)), np.sum(weight * (ys[window] + 0.5))]
            refined[index] /= weight.sum()
            measured[index] = True
        centres, usable = refined, measured
        if usable.sum() < 4:
            break
    pitch = np.median(np.concatenate([
        np.linalg.norm(np.diff(centres.reshape(4, 6, 2), axis=1), axis=2).ravel(),
        np.linalg.norm(np.diff(centres.reshape(4, 6, 2), axis=0), axis=2).ravel()]))  # fmt: skip
    return PatchCentres(centres=centres, usable=usable, pitch_px=float(pitch))


def geometry_warning(rms_px: float) -> str | None:
    """The report's warning when the chart lands more than GEOMETRY_WARNING_PX from where the manifest puts it."""
    if not rms_px > GEOMETRY_WARNING_PX:
        return None
    return (f"the chart lies {rms_px:.1f} px (RMS) from where the manifest's camera and chart placement project"
            f" it (more than {GEOMETRY_WARNING_PX:g} px): the session's geometry is probably wrong, and so is"
            " every render of it. Check [camera] position/target/up/fov and the chart's center_m/rotation_deg;"
            " `swatchlab calibrate SESSION --solve-pose` prints the camera lines the chart implies")  # fmt: skip


def compare_centres(measured: PatchCentres, configuration: Configuration, resolution: tuple[int, int]) -> GeometryCheck:
    """The measured centres against the configuration's projection: RMS and max over the usable patches."""
    projected = projected_patch_centres(configuration, resolution)
    usable = measured.usable.copy()
    if not usable.any():
        raise PoseError("no patch of the chart could be measured (too little contrast or clipped)")
    errors = np.linalg.norm(measured.centres - projected, axis=1)[usable]
    rms = float(np.sqrt(np.mean(errors**2)))
    return GeometryCheck(detected_px=measured.centres, projected_px=projected, usable=usable, rms_px=rms,
                         max_px=float(errors.max()), warning=geometry_warning(rms))  # fmt: skip


def check_geometry(image: np.ndarray, clipped: np.ndarray | None, detection: ChartDetection,
                   configuration: Configuration) -> GeometryCheck:  # fmt: skip
    """The geometry check of one chart shot: its patches' centroids against the configuration's projection."""
    height, width = image.shape[:2]
    return compare_centres(refine_patch_centres(image, clipped, detection), configuration, (width, height))


def _patch_centres_world(configuration: Configuration) -> np.ndarray:
    from render_backend.chart_scene import patch_corners_world

    return patch_corners_world(configuration).mean(axis=1)


def _camera_from_pose(rotation_vector, translation, like: Camera) -> Camera:
    """The Camera whose OpenCV pose is (rvec, tvec), keeping `like`'s lens; the target where its axis meets
    the apparatus plane z = 0 (else at the old target's distance)."""
    import cv2

    rotation, _ = cv2.Rodrigues(rotation_vector)
    position = -rotation.T @ np.ravel(translation)
    forward, up = rotation.T @ np.array([0.0, 0.0, 1.0]), -(rotation.T @ np.array([0.0, 1.0, 0.0]))
    if forward[2] < -1e-6 and position[2] > 0:
        distance = -position[2] / forward[2]
    else:
        distance = float(np.linalg.norm(np.subtract(like.target, like.position)))
    target = position + distance * forward
    return Camera(position=tuple(float(v) for v in position), target=tuple(float(v) for v in target),
                  up=tuple(float(v) for v in up), fov_deg=like.fov_deg, intrinsics=like.intrinsics)  # fmt: skip


def solve_camera_pose(image: np.ndarray, clipped: np.ndarray | None, detection: ChartDetection,
                      configuration: Configuration) -> PoseSolution:  # fmt: skip
    """The camera pose (position, target, up) that the chart's patches give, by `cv2.solvePnP` on their
    refined centres and the chart's known size, layout and placement, with the camera's lens as it is; the
    reprojection error before (the manifest's pose) and after. Refuses a chart too small or too oblique.

    Centroids are not projected centres under perspective: once solved, each observation is corrected by the
    difference the solved pose predicts (area centroid minus projected centre) and the pose solved again."""
    import cv2

    from render_backend.chart_scene import project_points

    height, width = image.shape[:2]
    resolution = (width, height)
    measured = refine_patch_centres(image, clipped, detection)
    if measured.pitch_px < MIN_PATCH_PITCH_PX:
        raise PoseError(f"the chart is too small for a pose: its patches are {measured.pitch_px:.1f} px apart"
                        f" (need {MIN_PATCH_PITCH_PX:g}); shoot the chart larger in the frame")  # fmt: skip
    if measured.usable.sum() < MIN_PATCHES:
        raise PoseError(f"only {int(measured.usable.sum())} patches could be measured (need {MIN_PATCHES}):"
                        " the chart is too dark, clipped or out of focus")  # fmt: skip
    before = compare_centres(measured, configuration, resolution)
    world = _patch_centres_world(configuration)[measured.usable]
    matrix = configuration.camera.pinhole_matrix(resolution)
    observed = measured.centres[measured.usable] - 0.5  # to OpenCV's pixel convention
    camera = configuration.camera
    for _ in range(2):
        ok, rvec, tvec = cv2.solvePnP(world, observed.astype(np.float64), matrix, None, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            raise PoseError("OpenCV's solvePnP found no pose for the chart's patches")
        camera = _camera_from_pose(rvec, tvec, configuration.camera)
        solved = Configuration(camera=camera, light=configuration.light, chart=configuration.chart)
        bias = (projected_patch_centres(solved, resolution)
                - project_points(solved, resolution, _patch_centres_world(configuration)))  # fmt: skip
        observed = measured.centres[measured.usable] - bias[measured.usable] - 0.5
    view = np.subtract(camera.position, configuration.chart.center_m)
    obliquity = math.degrees(math.acos(abs(view[2]) / np.linalg.norm(view)))
    if obliquity > MAX_OBLIQUITY_DEG:
        raise PoseError(f"the chart is seen {obliquity:.0f} degrees from face-on (at most {MAX_OBLIQUITY_DEG:g} for"
                        " a pose): shoot it more squarely")  # fmt: skip
    after = compare_centres(measured, solved, resolution)
    return PoseSolution(camera=camera, before=before, after=after)
