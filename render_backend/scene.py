"""The Mitsuba scene of a configuration: its camera, its point light (and how a built scene's light moves), the shapes.

Scenes are in scene units (millimetres, `scene_units`); the light's spectrum
becomes RGB here for the RGB variants.
"""

from __future__ import annotations

import math

import numpy as np

from configuration import Camera, Configuration, Light, Spectrum
from configuration.vocabulary import REC709_LUMINANCE
from render_backend.light_spectrum import VISIBLE_NM, spectral_power
from render_backend.quality import Quality
from render_backend.scene_units import intensity_to_scene, to_scene


def light_rgb(spectrum: Spectrum) -> tuple[float, float, float]:
    """A light spectrum as linear Rec.709 RGB, scaled so that D65 is (1, 1, 1)."""
    from render_backend.mitsuba_setup import load_mitsuba

    mi = load_mitsuba()
    if spectrum.kind == "d65":
        return (1.0, 1.0, 1.0)
    values = spectral_power(mi, spectrum, VISIBLE_NM)
    rgb = np.array(mi.spectrum_list_to_srgb(list(VISIBLE_NM), list(values), bounded=False))
    d65_values = spectral_power(mi, Spectrum("d65"), VISIBLE_NM)
    d65 = np.array(mi.spectrum_list_to_srgb(list(VISIBLE_NM), list(d65_values), bounded=False))
    rgb = rgb / d65
    luminance = float(rgb @ np.array(REC709_LUMINANCE))
    return tuple(float(v) for v in rgb / luminance)


def light_intensity(light: Light) -> list[float]:
    """The point light's RGB intensity (W/sr per channel, D65 = equal)."""
    return [v * light.intensity_w_sr for v in light_rgb(light.spectrum)]


def move_light(mi, scene, light: Light) -> None:
    """Put a built scene's point light where (and as bright as) `light` says; the kernels stay compiled."""
    values = mi.traverse(scene)
    values["light.position"] = mi.Point3f([to_scene(v) for v in light.position])
    values["light.intensity.value"] = mi.Color3f([intensity_to_scene(v) for v in light_intensity(light)])
    values.update()


def perspective_sensor(mi, camera: Camera, resolution: tuple[int, int], *, film: dict, spp: int,
                       length=to_scene) -> dict:  # fmt: skip
    """Mitsuba's `perspective` sensor for `camera` at `resolution` (width, height): the field of view and
    principal point of `camera.pinhole_matrix` (a calibrated lens's undistorted pinhole; square pixels, as
    Mitsuba's), so renders land where `chart_scene.project_points` projects. `length` maps metres to the
    scene's units (millimetres by default; the chart scene is in metres)."""
    width, height = resolution
    matrix = camera.pinhole_matrix(resolution)
    # Mitsuba adds the offset (a share of the film) to each pixel's sample: the axis ray then leaves the
    # pixel at (0.5 - offset) x size, the principal point in pixel-corner coordinates (OpenCV's + 0.5).
    return {
        "type": "perspective",
        "fov": math.degrees(2.0 * math.atan(width / (2.0 * matrix[0, 0]))),
        "fov_axis": "x",
        "principal_point_offset_x": 0.5 - (matrix[0, 2] + 0.5) / width,
        "principal_point_offset_y": 0.5 - (matrix[1, 2] + 0.5) / height,
        "to_world": mi.ScalarTransform4f().look_at(origin=[length(v) for v in camera.position],
                                                   target=[length(v) for v in camera.target], up=camera.up),
        "film": film,
        "sampler": {"type": "independent", "sample_count": spp},
    }  # fmt: skip


def build_scene(
    mi,
    configuration: Configuration,
    shapes: dict,
    resolution: tuple[int, int],
    quality: Quality,
    spp: int,
    *,
    integrator: str = "path",
    film: dict | None = None,
    intensity: dict | None = None,
):
    """The Mitsuba scene of a configuration: its camera, its point light, `shapes` (already in scene
    units, millimetres: `scene_units`). A fit passes `integrator="prb"` (path replay backpropagation:
    the same estimator, with gradients). `film` and `intensity` (plugin dicts, intensity in scene units)
    replace the linear-RGB film and the light's RGB intensity, e.g. for a spectral camera."""
    camera, light = configuration.camera, configuration.light
    film = film or {"type": "hdrfilm", "width": resolution[0], "height": resolution[1], "pixel_format": "rgb",
                    "rfilter": {"type": "box"}}  # fmt: skip
    scene = {
        "type": "scene",
        "integrator": {"type": integrator, "max_depth": quality.max_depth},
        "sensor": perspective_sensor(mi, camera, resolution, film=film, spp=spp),
        "light": {
            "type": "point",
            "position": [to_scene(v) for v in light.position],
            "intensity": intensity or {"type": "rgb", "value": [intensity_to_scene(v) for v in light_intensity(light)]},
        },
        **shapes,
    }
    return mi.load_dict(scene)
