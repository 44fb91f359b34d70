"""A more detailed truth model photographing the fabric: what the demo writes as its sample DNGs.

The demo's photographs must not be renders of the model being fitted, or every
comparison would be a self-comparison. This one differs from the three
appearance models on every count:

- every fiber of the preset (density 1, where the quality presets keep a share
  of them and widen those);
- Mitsuba's built-in `hair` BSDF (Chiang et al.: R, TT *and* TRT lobes, an
  absorbing, refracting fiber with scale tilt) instead of the fitted R + TT
  lobes;
- a spectral render through a real camera's measured spectral sensitivities
  (Mitsuba's `specfilm`, colour-science's Nikon 5100 as the chart shot uses),
  under the light's spectrum; the demo then adds shot and read noise and the
  Bayer mosaic (`demo_session`).

Camera RGB is put on the chart photograph's scale (`ChartPhoto.scale`): a
flat white diffuser rendered in the same configuration gives, per channel,
its luminance Y times sum(power s_cam) / sum(power y_bar), as a chart patch
of reflectance 1 does in `chart_simulation`. So the matrix that calibration
solves on the chart maps these photographs onto the renders' scale too, up to
what a 3x3 matrix cannot do for a camera that is not a colorimeter.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from calib.reference_chart import WAVELENGTHS_NM
from configuration import Configuration
from configuration.vocabulary import REC709_LUMINANCE
from render_backend.light_spectrum import spectral_power
from render_backend.models.fiber import curve_shapes
from render_backend.quality import quality_preset
from render_backend.scene import build_scene
from render_backend.scene_units import intensity_to_scene, to_scene
from render_backend.visibility import sample_fibers
from swatchlab.demo.chart import DEFAULT_CAMERA, camera_sensitivities, luminance_weights


@dataclass(frozen=True)
class HairFiber:
    """Parameters of Mitsuba's `hair` BSDF: absorption per fiber radius (RGB, upsampled to a spectrum),
    longitudinal and azimuthal roughness (0..1), scale tilt (degrees), refractive index."""

    sigma_a: tuple[float, float, float]
    beta_m: float = 0.3
    beta_n: float = 0.3
    alpha_deg: float = 2.0
    eta: float = 1.55

    def plugin(self) -> dict:
        return {"type": "hair", "sigma_a": {"type": "rgb", "value": list(self.sigma_a)},
                "longitudinal_roughness": self.beta_m, "azimuthal_roughness": self.beta_n,
                "scale_tilt": self.alpha_deg, "int_ior": self.eta}  # fmt: skip


TRUTH_DEPTH = 12  # path depth of the truth photographs (the preview renders stop at 6)


def _film(mi, resolution: tuple[int, int], camera: str, rgb: bool) -> dict:
    film = {"width": resolution[0], "height": resolution[1], "rfilter": {"type": "box"}}
    if rgb:
        return {"type": "hdrfilm", "pixel_format": "rgb", **film}
    s_cam = camera_sensitivities(camera)
    bands = {f"band{k}_{name}": {"type": "spectrum", "value": [(float(w), float(v)) for w, v in
                                                                zip(WAVELENGTHS_NM, s_cam[:, k], strict=True)]}
             for k, name in enumerate(("r", "g", "b"))}  # fmt: skip
    return {"type": "specfilm", "component_format": "float32", **film, **bands}


def _scene(mi, configuration: Configuration, shapes: dict, resolution, spp: int, film: dict):
    from render_backend.chart_scene import light_spectrum_dict

    light = configuration.light
    quality = replace(quality_preset("final"), max_depth=TRUTH_DEPTH)
    intensity = light_spectrum_dict(mi, light.spectrum, intensity_to_scene(light.intensity_w_sr))
    return build_scene(mi, configuration, shapes, resolution, quality, spp, film=film, intensity=intensity)


def camera_gain(configuration: Configuration, camera: str = DEFAULT_CAMERA, spp: int = 256) -> np.ndarray:
    """Per channel: what the specfilm's camera RGB is multiplied by to be the chart simulation's camera
    response (before its scale), measured on a flat white diffuser under this configuration's light."""
    from render_backend.mitsuba_setup import load_mitsuba

    mi = load_mitsuba(spectral=True)
    import drjit as dr

    plane = {"white": {"type": "rectangle", "to_world": mi.ScalarTransform4f().scale([to_scene(0.2)] * 3),
                       "bsdf": {"type": "diffuse", "reflectance": {"type": "spectrum", "value": 1.0}}}}  # fmt: skip
    resolution = (8, 6)
    images = {}
    for rgb in (True, False):
        scene = _scene(mi, configuration, plane, resolution, spp, _film(mi, resolution, camera, rgb))
        images[rgb] = np.array(mi.render(scene, seed=0), dtype=np.float64)
        dr.sync_thread()
    luminance = float((images[True] @ np.array(REC709_LUMINANCE)).mean())
    response = images[False].reshape(-1, 3).mean(axis=0)
    power = spectral_power(mi, configuration.light.spectrum, WAVELENGTHS_NM)
    expected = luminance * (power @ camera_sensitivities(camera)) / float(power @ luminance_weights())
    return expected / response


def truth_photos(configurations: list[Configuration], fabric: str, fiber: HairFiber, resolution: tuple[int, int],
                 *, scale: float, spp: int = 16, seed: int = 0, camera: str = DEFAULT_CAMERA) -> list[np.ndarray]:  # fmt: skip
    """Linear camera RGB (H x W x 3, float32) of sample shots of one material, on the chart photo's footing
    (`scale`: the chart's `ChartPhoto.scale`). Shots that differ only in their light's position share one
    scene (the fibers are generated and the curves built once)."""
    from render_backend.mitsuba_setup import load_mitsuba

    mi = load_mitsuba(spectral=True)
    import drjit as dr

    quality = replace(quality_preset("final"), fiber_density=1.0)
    photos, built, gains = [], {}, {}
    for index, configuration in enumerate(configurations):
        light = configuration.light
        key = (configuration.camera, configuration.sample, light.spectrum, light.intensity_w_sr)
        if key not in built:
            fibers = sample_fibers(configuration, fabric, resolution, quality, seed=0)
            with tempfile.TemporaryDirectory(prefix="swatchlab-truth-") as folder:
                shapes = curve_shapes(fibers, fiber.plugin(), Path(folder))
                film = _film(mi, resolution, camera, rgb=False)
                built[key] = _scene(mi, configuration, shapes, resolution, spp, film)
            gains[key] = camera_gain(configuration, camera)
        scene = built[key]
        values = mi.traverse(scene)
        values["light.position"] = mi.Point3f([to_scene(v) for v in light.position])
        values.update()
        image = np.array(mi.render(scene, seed=seed + index), dtype=np.float64)
        dr.sync_thread()
        photos.append((image * gains[key] / scale).astype(np.float32))
    return photos
