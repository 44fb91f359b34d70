"""Render a chart shot's configuration spectrally: the chart's 24 patches on a black holder, the light, the sensor.

The scene holds only what the shot needs (no fabric). Patches are diffuse with
measured spectral reflectances; the light carries the shot's spectrum. Mitsuba's
spectral variant integrates against the CIE 1931 observer and writes linear
Rec.709 RGB (D65 white): the render colour space of swatchlab. The same pinhole
model gives the patches' quads in the image, where the render is sampled.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from configuration import Configuration, Spectrum
from render_backend.light_spectrum import VISIBLE_NM, spectral_power
from render_backend.scene import perspective_sensor

# The patch area's share of the chart and each patch's margin (of the pitch), as on the classic chart.
PATCH_AREA = (0.93, 0.91)
PATCH_MARGIN = 0.1
HOLDER_REFLECTANCE = 0.03


@dataclass(frozen=True)
class ChartRender:
    """A linear Rec.709 render (H x W x 3, float32), the patch quads in it (24 x 4 x 2, x, y), and its cost."""

    image: np.ndarray
    quads: np.ndarray
    spp: int
    seconds: float
    variant: str


def project_points(configuration: Configuration, resolution: tuple[int, int], points: np.ndarray) -> np.ndarray:
    """World points (N x 3) to pixel coordinates (N x 2; x right, y down, pixel centres at +0.5) through the
    camera's pinhole (`Camera.pinhole_matrix`: its intrinsics' principal point and focal length, as renders)."""
    rotation, translation = configuration.camera.world_to_camera()
    matrix = configuration.camera.pinhole_matrix(resolution)
    camera = np.asarray(points, float) @ rotation.T + translation
    x = matrix[0, 0] * camera[:, 0] / camera[:, 2] + matrix[0, 2] + 0.5
    y = matrix[1, 1] * camera[:, 1] / camera[:, 2] + matrix[1, 2] + 0.5
    return np.column_stack([x, y])


def patch_corners_world(configuration: Configuration) -> np.ndarray:
    """The 24 patches' corners (24 x 4 x 3) on the apparatus: chart centred at center_m, turned about z."""
    chart = configuration.chart
    width, height = chart.size_m[0] * PATCH_AREA[0], chart.size_m[1] * PATCH_AREA[1]
    angle = math.radians(chart.rotation_deg)
    c, s = math.cos(angle), math.sin(angle)
    corners = []
    for row in range(4):
        for col in range(6):
            u0, u1 = (col + PATCH_MARGIN) / 6, (col + 1 - PATCH_MARGIN) / 6
            v0, v1 = (row + PATCH_MARGIN) / 4, (row + 1 - PATCH_MARGIN) / 4
            local = np.array([[u0, v0], [u1, v0], [u1, v1], [u0, v1]])
            # Row 0 (dark skin ... bluish green) at +y, columns along +x.
            x, y = (local[:, 0] - 0.5) * width, (0.5 - local[:, 1]) * height
            corners.append(np.column_stack([c * x - s * y, s * x + c * y, np.zeros(4)]) + chart.center_m)
    return np.array(corners)


def light_spectrum_dict(mi, spectrum: Spectrum, scale: float) -> dict:
    """A light's spectrum for Mitsuba, with the luminance of Mitsuba's D65 times `scale` whatever its shape
    (so intensity_w_sr means the same for every spectrum, as in the RGB renders)."""
    if spectrum.kind == "d65":
        return {"type": "d65", "scale": scale}
    wavelengths = VISIBLE_NM
    values = spectral_power(mi, spectrum, wavelengths)
    y_bar = np.array(mi.cie1931_y(mi.Float(wavelengths)))
    d65 = spectral_power(mi, Spectrum("d65"), wavelengths)
    luminance = float(values @ y_bar)
    if luminance <= 0:
        raise ValueError("the light's spectrum has no visible power (its luminance is 0)")
    values = values * (scale * float(d65 @ y_bar) / luminance)
    return {"type": "spectrum", "value": [(float(w), float(v)) for w, v in zip(wavelengths, values, strict=True)]}


def render_chart(configuration: Configuration, resolution: tuple[int, int], reflectances: np.ndarray,
                 wavelengths_nm: np.ndarray, *, spp: int = 64, seed: int = 0) -> ChartRender:  # fmt: skip
    """Render the chart shot's configuration; `reflectances` (24 x K) sampled at `wavelengths_nm` (K)."""
    from render_backend.mitsuba_setup import load_mitsuba

    if configuration.chart is None:
        raise ValueError("render_chart: the configuration has no chart placement")
    mi = load_mitsuba(spectral=True)
    import drjit as dr

    started = time.perf_counter()
    corners = patch_corners_world(configuration)
    shapes = {}
    for index, quad in enumerate(corners):
        pairs = [(float(w), float(v)) for w, v in zip(wavelengths_nm, reflectances[index], strict=True)]
        centre = quad.mean(axis=0)
        half_u, half_v = (quad[1] - quad[0]) / 2, (quad[0] - quad[3]) / 2
        transform = mi.ScalarTransform4f(
            [[half_u[0], half_v[0], 0.0, centre[0]], [half_u[1], half_v[1], 0.0, centre[1]],
             [half_u[2], half_v[2], 1.0, centre[2] + 1e-5], [0.0, 0.0, 0.0, 1.0]]
        )  # fmt: skip
        shapes[f"patch_{index:02d}"] = {
            "type": "rectangle",
            "to_world": transform,
            "bsdf": {"type": "diffuse", "reflectance": {"type": "spectrum", "value": pairs}},
        }
    chart = configuration.chart
    angle = math.radians(chart.rotation_deg)
    holder = mi.ScalarTransform4f().translate(list(chart.center_m)) @ mi.ScalarTransform4f().rotate(
        [0, 0, 1], math.degrees(angle)
    ) @ mi.ScalarTransform4f().scale([chart.size_m[0] / 2, chart.size_m[1] / 2, 1.0])  # fmt: skip
    shapes["holder"] = {
        "type": "rectangle",
        "to_world": holder,
        "bsdf": {"type": "diffuse", "reflectance": {"type": "spectrum", "value": HOLDER_REFLECTANCE}},
    }
    camera, light = configuration.camera, configuration.light
    scene = mi.load_dict(
        {
            "type": "scene",
            "integrator": {"type": "path", "max_depth": 3},
            "sensor": perspective_sensor(mi, camera, resolution, spp=spp, length=float,
                                         film={"type": "hdrfilm", "width": resolution[0], "height": resolution[1],
                                               "pixel_format": "rgb", "rfilter": {"type": "box"}}),
            "light": {"type": "point", "position": list(light.position),
                      "intensity": light_spectrum_dict(mi, light.spectrum, light.intensity_w_sr)},
            **shapes,
        }
    )  # fmt: skip
    image = np.array(mi.render(scene, seed=seed), dtype=np.float32)
    dr.sync_thread()
    quads = project_points(configuration, resolution, corners.reshape(-1, 3)).reshape(24, 4, 2)
    return ChartRender(np.ascontiguousarray(image), quads, spp, time.perf_counter() - started, mi.variant())
