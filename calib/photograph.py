"""A photograph as the later stages compare it: the colour matrix applied, and the pixels that may be used."""

from __future__ import annotations

import numpy as np

from calib.constrained_solve import apply_matrix
from configuration import Configuration
from configuration.sample_region import sample_region_mask


def calibrated_photograph(image: np.ndarray, clipped: np.ndarray | None, matrix,
                          configuration: Configuration) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(render-space linear RGB, usable pixels) of a photograph's linear camera RGB (H x W x 3) and its
    clipped-pixel mask: `matrix` (3 x 3, render = M @ camera; None: the image is already in render RGB)
    applied, the usable pixels those of the sample region that did not clip."""
    image = image.astype(np.float64)
    if matrix is not None:
        image = apply_matrix(image, np.asarray(matrix))
    usable = sample_region_mask(configuration, (image.shape[1], image.shape[0]))
    if clipped is not None:
        usable &= ~clipped
    return image, usable
