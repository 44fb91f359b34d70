"""A session's photographs as the later stages use them: the colour matrix applied, the usable pixels."""

from __future__ import annotations

import json

import numpy as np

from catalog import Workspace
from configuration import Configuration


def session_matrix(workspace: Workspace, session_name: str, *, uncalibrated: bool = False):
    """(calibration id, 3 x 3 matrix) of the session's newest calibration; (None, None) with `uncalibrated`.
    Without a calibration: a ValueError that says to run swatchlab calibrate."""
    if uncalibrated:
        return None, None
    calibration = workspace.latest_calibration(session_name)
    if calibration is None:
        raise ValueError(f"session {session_name!r} has no colour calibration: run swatchlab calibrate "
                         f"{session_name} first (or pass --uncalibrated for photos already in render RGB)")  # fmt: skip
    return calibration["id"], np.array(json.loads(calibration["matrix"]))


def calibrated_photo(workspace: Workspace, row, matrix: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(calibrated linear RGB, usable pixels) of an ingested sample image: the matrix applied, the sample
    region only, clipped pixels out."""
    image = workspace.objects.get(row["object_sha256"])["RGB"]
    clipped = workspace.objects.get(row["mask_sha256"])["Y"] > 0 if row["mask_sha256"] else None
    configuration = Configuration.from_dict(json.loads(row["configuration"]))
    return calibrate(image, clipped, matrix, configuration)


def calibrate(image: np.ndarray, clipped: np.ndarray | None, matrix, configuration: Configuration):
    """(calibrated linear RGB, usable pixels) of a photograph's linear image and clipped-pixel mask."""
    from calib.constrained_solve import apply_matrix
    from configuration.sample_region import sample_region_mask

    image = image.astype(np.float64)
    if matrix is not None:
        image = apply_matrix(image, np.asarray(matrix))
    usable = sample_region_mask(configuration, (image.shape[1], image.shape[0]))
    if clipped is not None:
        usable &= ~clipped
    return image, usable
