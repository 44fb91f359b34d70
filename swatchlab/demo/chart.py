"""A spectral camera photographing the chart: what the tests and the demo write as chart DNGs.

The shot's reference render gives the geometry (where each patch lands, how
the point light's irradiance falls across it). Each pixel's camera RGB is then
the patch's spectrum through a real camera's spectral sensitivities
(colour-science's measured Nikon 5100 by default) under the light's spectrum,
scaled by the irradiance the render shows there. A camera is not a colorimeter,
so a 3x3 matrix cannot map it exactly onto the render: the residual ΔE is real.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from calib.chart_detection import PATCH_NAMES
from calib.reference_chart import WAVELENGTHS_NM, reference_reflectances, render_reference
from configuration import Configuration
from configuration.vocabulary import REC709_LUMINANCE
from render_backend.chart_scene import HOLDER_REFLECTANCE
from render_backend.light_spectrum import spectral_power
from render_backend.mitsuba_setup import load_mitsuba

DEFAULT_CAMERA = "Nikon 5100 (NPL)"


class ChartPhoto(NamedTuple):
    image: np.ndarray  # linear camera RGB, H x W x 3, float32
    scale: float  # what the camera's response (sum over WAVELENGTHS_NM) was divided by


def camera_sensitivities(camera: str = DEFAULT_CAMERA) -> np.ndarray:
    """A camera's measured RGB sensitivities at WAVELENGTHS_NM (K x 3), from colour-science."""
    import colour

    sensitivities = colour.MSDS_CAMERA_SENSITIVITIES[camera]
    return np.column_stack(
        [np.interp(WAVELENGTHS_NM, sensitivities.wavelengths, sensitivities.values[:, k]) for k in range(3)]
    )


def luminance_weights() -> np.ndarray:
    """The CIE 1931 y-bar at WAVELENGTHS_NM."""
    import colour

    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    return np.interp(WAVELENGTHS_NM, cmfs.wavelengths, cmfs.values[:, 1])


def simulate_chart_photo(configuration: Configuration, resolution: tuple[int, int], *, camera: str = DEFAULT_CAMERA,
                         spp: int = 64, seed: int = 0) -> ChartPhoto:  # fmt: skip
    """Linear camera RGB (H x W x 3) of the chart shot; the white patch's green is about 1 at the brightest.
    Its `scale` puts other simulated photos of the session on the same footing (`truth_simulation`)."""
    import cv2

    reference = render_reference(configuration, resolution, spp=spp, seed=seed)
    s_cam = camera_sensitivities(camera)
    y_bar = luminance_weights()
    power = spectral_power(load_mitsuba(spectral=True), configuration.light.spectrum, WAVELENGTHS_NM)
    reflectances = np.vstack([reference_reflectances(configuration.chart.reference),
                              np.full((1, len(WAVELENGTHS_NM)), HOLDER_REFLECTANCE)])  # fmt: skip
    camera_rgb = (reflectances * power) @ s_cam  # 25 x 3: the 24 patches, then the holder
    luminance = (reflectances * power) @ y_bar  # 25
    width, height = resolution
    labels = np.full((height, width), len(PATCH_NAMES), dtype=np.int32)
    for index, quad in enumerate(reference.quads):
        cv2.fillConvexPoly(labels, np.round(quad * 16).astype(np.int32), index, lineType=cv2.LINE_8, shift=4)
    rendered_y = reference.image @ np.array(REC709_LUMINANCE)
    irradiance = rendered_y / luminance[labels]
    photo = irradiance[..., None] * camera_rgb[labels]
    white = photo[labels == 18]
    scale = max(float(np.percentile(white[:, 1], 99)), 1e-30)
    return ChartPhoto((photo / scale).astype(np.float32), scale)
