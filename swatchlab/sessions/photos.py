"""A session's photographs as the later stages use them: the colour matrix applied, the usable pixels."""

from __future__ import annotations

import numpy as np

from calib.photograph import calibrated_photograph
from catalog import ShotImage, Workspace


def session_matrix(workspace: Workspace, session_name: str, *, uncalibrated: bool = False):
    """(calibration id, 3 x 3 matrix) of the session's newest calibration; (None, None) with `uncalibrated`.
    Without a calibration: a ValueError that says to run swatchlab calibrate."""
    if uncalibrated:
        return None, None
    calibration = workspace.calibrations.newest(session_name)
    if calibration is None:
        raise ValueError(f"session {session_name!r} has no colour calibration: run swatchlab calibrate "
                         f"{session_name} first (or pass --uncalibrated for photos already in render RGB)")  # fmt: skip
    return calibration.id, np.array(calibration.matrix)


def calibrated_photo(workspace: Workspace, row: ShotImage, matrix: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(calibrated linear RGB, usable pixels) of an ingested sample image: the matrix applied, the sample
    region only, clipped pixels out."""
    image = workspace.objects.get(row.object_sha256)["RGB"]
    clipped = workspace.objects.get(row.mask_sha256)["Y"] > 0 if row.mask_sha256 else None
    return calibrated_photograph(image, clipped, matrix, row.configuration)
