"""Photograph against render: metrics on the usable pixels (pixel by pixel, and at the scale a procedural fabric
can match: `compare.texture`), error images, optional alignment.

Pure functions of arrays; the `swatchlab compare` job feeds them from the
workspace and stores what they return.
"""

from compare.alignment import phase_correlation_shift, shifted
from compare.error_images import error_images
from compare.metrics import MetricInputError, Metrics, compare_images
from compare.texture import histogram_distance, spectrum_distance, yarn_scale_error

__all__ = [
    "MetricInputError",
    "Metrics",
    "compare_images",
    "error_images",
    "histogram_distance",
    "phase_correlation_shift",
    "shifted",
    "spectrum_distance",
    "yarn_scale_error",
]
