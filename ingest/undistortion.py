"""Undistort a linear photograph at ingest: OpenCV's lens model removed, into the pinhole that renders use.

The photograph is resampled once, with linear interpolation on the *linear* image (a convex combination of
at most four neighbours: linearity and the exposure scale are kept; nothing is done in a tone-mapped space),
into `CameraIntrinsics.undistorted_matrix`: the lens's principal point, square pixels of focal length fx,
no distortion. The clip mask is remapped conservatively: an output pixel is clipped when any of the pixels
it interpolates is, or when it draws on anything outside the sensor. Why photographs are undistorted rather
than renders distorted: docs/design.md (Ingest: lens distortion).
"""

from __future__ import annotations

import numpy as np

from configuration import CameraIntrinsics
from ingest.raw_decode import LinearImage


def undistortion_maps(intrinsics: CameraIntrinsics, resolution: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """For each pixel of the undistorted image (`resolution`: width, height), where it lies in the photograph
    (two H x W float32 maps, OpenCV's pixel convention): `cv2.initUndistortRectifyMap`."""
    import cv2

    return cv2.initUndistortRectifyMap(intrinsics.lens_matrix(resolution), intrinsics.distortion, None,
                                       intrinsics.undistorted_matrix(resolution), resolution, cv2.CV_32FC1)  # fmt: skip


def undistort_linear_image(image: LinearImage, intrinsics: CameraIntrinsics | None) -> LinearImage:
    """`image` undistorted through `intrinsics` (scaled to its resolution); itself, unresampled, when the lens
    has no distortion and square pixels (or there are no intrinsics)."""
    import cv2

    if intrinsics is None or not intrinsics.is_distorted:
        return image
    height, width = image.clipped.shape
    intrinsics_aspect, image_aspect = intrinsics.width_px / intrinsics.height_px, width / height
    if abs(intrinsics_aspect / image_aspect - 1) > 0.01:
        raise ValueError(f"camera.intrinsics are stated at {intrinsics.width_px} x {intrinsics.height_px}, a"
                         f" different shape from this {width} x {height} image: give the intrinsics at the"
                         " photograph's full resolution")  # fmt: skip
    map_x, map_y = undistortion_maps(intrinsics, (width, height))
    rgb = cv2.remap(np.ascontiguousarray(image.rgb, np.float32), map_x, map_y, cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=(0.0, 0.0, 0.0))  # fmt: skip
    # Any weight on a clipped pixel, or on the outside (border value 1), makes the output pixel clipped.
    clipped = cv2.remap(image.clipped.astype(np.float32), map_x, map_y, cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_CONSTANT, borderValue=1.0) > 0  # fmt: skip
    return LinearImage(rgb=rgb, clipped=clipped)
