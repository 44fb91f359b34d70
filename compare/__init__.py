"""Photograph against render: metrics on the usable pixels, error images, optional alignment.

Pure functions of arrays; the `swatchlab compare` job feeds them from the
workspace and stores what they return.
"""

from compare.alignment import phase_correlation_shift, shifted
from compare.error_images import error_images
from compare.metrics import MetricInputError, Metrics, compare_images

__all__ = [
    "MetricInputError",
    "Metrics",
    "compare_images",
    "error_images",
    "phase_correlation_shift",
    "shifted",
]
