"""A lens's intrinsics and distortion from checkerboard shots: OpenCV's `findChessboardCorners` (refined by
`cornerSubPix`) and `calibrateCamera`, in OpenCV's model (fx fy cx cy, k1 k2 p1 p2 k3) and pixel convention.

Shots may be what a lab has: 8- or 16-bit PNG/TIFF/JPEG, or raw files (DNG, CR2, NEF, ...: decoded linearly
by LibRaw at full resolution in the sensor's orientation, as ingest decodes them, so the intrinsics are
stated at the resolution and orientation of the ingested photographs). `swatchlab intrinsics` prints the
`[camera.intrinsics]` lines for session.toml.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from configuration import CameraIntrinsics

RAW_SUFFIXES = (".dng", ".cr2", ".cr3", ".nef", ".arw", ".orf", ".rw2", ".raf", ".pef", ".srw")
MIN_VIEWS = 3


class IntrinsicsError(ValueError):
    """The shots give no calibration; the message names the file and what to do."""


@dataclass(frozen=True)
class IntrinsicsCalibration:
    """The calibrated lens, the RMS reprojection error over every corner (pixels), each used shot's RMS, and
    the shots in which no checkerboard was found."""

    intrinsics: CameraIntrinsics
    rms_px: float
    per_shot_rms_px: dict[str, float]
    skipped: dict[str, str]

    def manifest_lines(self) -> list[str]:
        """The `[camera.intrinsics]` table for session.toml (it replaces fov_deg / focal_length_mm)."""
        lens = self.intrinsics
        lines = ["[camera.intrinsics]"]
        lines += [f"{key} = {getattr(lens, key):.4f}" for key in ("fx", "fy", "cx", "cy")]
        lines += [f"width_px = {lens.width_px}", f"height_px = {lens.height_px}"]
        lines += [f"{key} = {getattr(lens, key):.6g}" for key in ("k1", "k2", "p1", "p2", "k3")]
        return lines

    def to_dict(self) -> dict:
        lens = self.intrinsics
        return {"intrinsics": {key: getattr(lens, key) for key in lens.__dataclass_fields__}, "rms_px": self.rms_px,
                "per_shot_rms_px": self.per_shot_rms_px, "skipped": self.skipped,
                "manifest_lines": self.manifest_lines()}  # fmt: skip


def parse_pattern(text: str) -> tuple[int, int]:
    """'9x6' (inner corners per row x per column) as (9, 6)."""
    try:
        columns, rows = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise IntrinsicsError(f"pattern {text!r}: expected inner corners as COLUMNSxROWS, e.g. 9x6") from None
    if columns < 3 or rows < 3:
        raise IntrinsicsError(f"pattern {text!r}: a checkerboard needs at least 3 x 3 inner corners")
    return columns, rows


def _to_8bit(gray: np.ndarray) -> np.ndarray:
    """A linear or display-referred grey image as 8 bits, its 99.5th percentile at white."""
    gray = gray.astype(np.float64)
    top = float(np.percentile(gray, 99.5)) or 1.0
    return np.clip(gray / top * 255.0 + 0.5, 0, 255).astype(np.uint8)


def read_checkerboard_shot(path: Path) -> np.ndarray:
    """One shot as an 8-bit grey image: raw files decoded linearly (gamma 1/2.2 for the detector), other
    images as stored (8 or 16 bits, colour to grey)."""
    import cv2

    if path.suffix.lower() in RAW_SUFFIXES:
        import rawpy

        try:
            with rawpy.imread(str(path)) as raw:
                rgb = raw.postprocess(gamma=(1, 1), no_auto_bright=True, output_bps=16, user_flip=0,
                                      user_wb=[1.0, 1.0, 1.0, 1.0], output_color=rawpy.ColorSpace.raw)  # fmt: skip
        except (rawpy.LibRawError, OSError) as error:
            raise IntrinsicsError(f"{path}: cannot decode the raw file ({error})") from None
        linear = rgb.astype(np.float64).mean(axis=2)
        return _to_8bit(np.clip(linear / (np.percentile(linear, 99.5) or 1.0), 0, 1) ** (1 / 2.2))
    try:
        data = np.frombuffer(path.read_bytes(), np.uint8)
    except OSError as error:
        raise IntrinsicsError(f"{path}: {'not found' if not path.exists() else error.strerror or error}") from None
    image = cv2.imdecode(data, cv2.IMREAD_ANYDEPTH | cv2.IMREAD_GRAYSCALE) if data.size else None
    if image is None:
        raise IntrinsicsError(f"{path}: not an image OpenCV reads (PNG, TIFF, JPEG) nor a raw file")
    return image if image.dtype == np.uint8 else _to_8bit(image)


def find_checkerboard(gray: np.ndarray, pattern: tuple[int, int]) -> np.ndarray | None:
    """The checkerboard's inner corners (N x 1 x 2 float32, OpenCV's order and pixels), refined to subpixel;
    None when the whole pattern is not found."""
    import cv2

    found, corners = cv2.findChessboardCorners(gray, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH
                                               | cv2.CALIB_CB_NORMALIZE_IMAGE)  # fmt: skip
    if not found:
        return None
    spacing = float(np.median(np.linalg.norm(np.diff(corners.reshape(-1, 2), axis=0), axis=1)))
    half = max(2, min(11, int(spacing / 3)))  # the search window stays inside one square
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
    return cv2.cornerSubPix(gray, corners, (half, half), (-1, -1), criteria)


def calibrate_intrinsics(
    shots: dict[str, np.ndarray], pattern: tuple[int, int], square_m: float
) -> IntrinsicsCalibration:
    """OpenCV's camera calibration of checkerboard shots (name -> 8-bit grey image, all one size): the
    pattern's inner corners (`pattern`: per row, per column) `square_m` apart, in every shot where the whole
    pattern is found; at least MIN_VIEWS of them."""
    import cv2

    if square_m <= 0:
        raise IntrinsicsError(f"square size {square_m}: expected > 0")
    sizes = {name: image.shape[:2] for name, image in shots.items()}
    if len(set(sizes.values())) > 1:
        shown = ", ".join(f"{name} {w} x {h}" for name, (h, w) in sizes.items())
        raise IntrinsicsError(f"the shots differ in size ({shown}): calibrate one camera setting at a time")
    grid = np.zeros((pattern[0] * pattern[1], 3), np.float32)
    grid[:, :2] = np.mgrid[0 : pattern[0], 0 : pattern[1]].T.reshape(-1, 2) * square_m
    found, skipped = {}, {}
    for name, image in shots.items():
        corners = find_checkerboard(image, pattern)
        if corners is None:
            skipped[name] = f"no {pattern[0]}x{pattern[1]} checkerboard found (whole board in view, sharp?)"
        else:
            found[name] = corners
    if len(found) < MIN_VIEWS:
        raise IntrinsicsError(f"a checkerboard was found in {len(found)} of {len(shots)} shots; calibration needs"
                              f" at least {MIN_VIEWS}, the board turned differently in each (check --pattern:"
                              f" inner corners, {pattern[0]}x{pattern[1]} now)")  # fmt: skip
    height, width = next(iter(sizes.values()))
    rms, matrix, distortion, rvecs, tvecs = cv2.calibrateCamera(
        [grid] * len(found), list(found.values()), (width, height), None, None)  # fmt: skip
    per_shot = {}
    for (name, corners), rvec, tvec in zip(found.items(), rvecs, tvecs, strict=True):
        projected, _ = cv2.projectPoints(grid, rvec, tvec, matrix, distortion)
        per_shot[name] = float(
            np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - corners.reshape(-1, 2)) ** 2, axis=1)))
        )
    k1, k2, p1, p2, k3 = (float(v) for v in np.ravel(distortion)[:5])
    try:
        intrinsics = CameraIntrinsics(fx=float(matrix[0, 0]), fy=float(matrix[1, 1]), cx=float(matrix[0, 2]),
                                      cy=float(matrix[1, 2]), width_px=width, height_px=height, k1=k1, k2=k2,
                                      p1=p1, p2=p2, k3=k3)  # fmt: skip
    except ValueError as error:
        raise IntrinsicsError(f"the calibration makes no sense ({error}): shoot the board in more poses, filling"
                              " more of the frame") from None  # fmt: skip
    return IntrinsicsCalibration(intrinsics=intrinsics, rms_px=float(rms), per_shot_rms_px=per_shot, skipped=skipped)


def calibrate_intrinsics_from_files(
    paths: list[Path], pattern: tuple[int, int], square_m: float
) -> IntrinsicsCalibration:
    """`swatchlab intrinsics`: read each shot (`read_checkerboard_shot`) and calibrate."""
    names = [str(path) for path in paths]
    if len(set(names)) != len(names):
        raise IntrinsicsError("a shot is named twice")
    return calibrate_intrinsics({str(path): read_checkerboard_shot(Path(path)) for path in paths}, pattern, square_m)
