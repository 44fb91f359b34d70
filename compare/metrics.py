"""Photograph-against-render metrics on the usable pixels (sample region, not clipped), linear RGB in.

- RMSE of the linear values.
- Relative MSE: mean of (render - photo)^2 / (photo^2 + epsilon m^2), m the
  photo's mean on the usable pixels and epsilon (0.01, recorded) keeping
  near-black pixels from dominating whatever the light level.
- SSIM (Wang et al. 2004: Gaussian window sigma 1.5, K1 0.01, K2 0.03) on
  tone-mapped images with an explicit data range of 1: both images are scaled
  by the same exposure (the photo's 99th percentile on the usable pixels maps
  to 1), clipped to [0, 1] and sRGB-encoded; the SSIM map is averaged over the
  usable pixels.
- Mean HDR-FLIP (NVIDIA's `flip-evaluator`, photo as reference), averaged over
  the usable pixels. SSIM and FLIP filter over neighbourhoods, so outside the
  usable pixels the render takes the photo's values first. Its inputs are validated here first: the library calls
  sys.exit on bad ones.
- CIEDE2000 of the mean colours with the textile weighting (kL = 2): both
  means from the render colour space (linear Rec.709 primaries, D65) to CIELAB
  (D65), scaled together so that the photo's mean luminance is Y = 0.5.

RMSE, relative MSE, SSIM and FLIP compare pixel by pixel: right for registered
geometry, but a procedural fabric's fibers never lie where the sample's do. The
metrics at the scale such a fabric can match (yarn-scale error, luminance
histogram distance, spectrum distance) are `compare.texture`'s; `compare_images`
computes them too (the first and last need the yarn period in pixels).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

RELATIVE_EPSILON = 0.01
_SRGB_TO_XYZ = np.array(
    [[0.4124564, 0.3575761, 0.1804375], [0.2126729, 0.7151522, 0.0721750], [0.0193339, 0.1191920, 0.9503041]]
)


class MetricInputError(ValueError):
    """The images cannot be compared as given; the message says which and why."""


# The version of what `compare_images` computes, stored with every comparison: a comparison stored at an older one
# is made again by the next `compare`. 1: the pixel metrics; 2: the texture metrics (yarn scale, histogram,
# spectrum; catalogue schema 8) and the weave periods (each image's radially averaged spectrum's peak, schema 10);
# 3: both periods along the photograph's strongest direction (schema 11, 23 Dec).
METRICS_VERSION = 3


@dataclass(frozen=True)
class Metrics:
    rmse: float
    relative_mse: float
    relative_epsilon: float
    ssim: float
    ssim_exposure: float  # the factor both images were scaled by before tone mapping
    flip: float
    delta_e_mean_colour: float
    pixels: int
    # `compare.texture`'s metrics; NaN where the photo is black (nothing to normalise by), the yarn scale's two
    # None without a yarn period (`yarn_scale_px`, one yarn period in pixels, recorded with them).
    histogram_distance: float = math.nan
    yarn_scale_px: float | None = None
    yarn_scale_error: float | None = None
    spectrum_distance: float | None = None
    spectrum_noise_removed: bool = False  # the render's noise image was taken out of its spectrum (`spectrum_distance`)
    # The weave's period in pixels in each image (`compare.texture.weave_period`), both along the direction of the
    # photograph's strongest frequency (`weave_direction`, degrees); None without a yarn period.
    photo_period_px: float | None = None
    render_period_px: float | None = None
    weave_direction_deg: float | None = None
    metrics_version: int = METRICS_VERSION

    def to_dict(self) -> dict:
        return asdict(self)


def validate(photo: np.ndarray, render: np.ndarray, usable: np.ndarray) -> None:
    """Shapes, dtypes and values a comparison accepts; raises MetricInputError naming the problem."""
    for name, image in (("photograph", photo), ("render", render)):
        if image.ndim != 3 or image.shape[2] != 3:
            raise MetricInputError(f"{name}: expected an H x W x 3 image, got shape {image.shape}")
        if not np.isfinite(image).all():
            raise MetricInputError(f"{name}: {int((~np.isfinite(image)).sum())} non-finite values")
    if photo.shape != render.shape:
        raise MetricInputError(f"photograph {photo.shape[:2]} and render {render.shape[:2]} differ in size")
    if usable.shape != photo.shape[:2]:
        raise MetricInputError(f"usable mask {usable.shape} does not match the images {photo.shape[:2]}")
    if not usable.any():
        raise MetricInputError("no usable pixel (sample region empty or all clipped)")


def tone_map(image: np.ndarray, exposure: float) -> np.ndarray:
    """exposure * image, clipped to [0, 1], sRGB-encoded (IEC 61966-2-1)."""
    v = np.clip(image * exposure, 0.0, 1.0)
    return np.where(v <= 0.0031308, 12.92 * v, 1.055 * np.power(v, 1 / 2.4) - 0.055)


def ssim(photo: np.ndarray, render: np.ndarray, usable: np.ndarray) -> tuple[float, float]:
    """(mean SSIM over the usable pixels, the exposure used) on tone-mapped images, data range 1."""
    from skimage.metrics import structural_similarity

    level = float(np.percentile(photo[usable].mean(axis=1), 99))
    exposure = 1.0 / level if level > 0 else 1.0
    a, b = tone_map(photo, exposure), tone_map(render, exposure)
    if min(a.shape[:2]) < 7:
        raise MetricInputError(f"SSIM needs images of at least 7 x 7 pixels, got {a.shape[1]} x {a.shape[0]}")
    _, full = structural_similarity(a, b, channel_axis=2, data_range=1.0, gaussian_weights=True, sigma=1.5,
                                    use_sample_covariance=False, full=True)  # fmt: skip
    return float(full.mean(axis=2)[usable].mean()), exposure


def flip_map(photo: np.ndarray, render: np.ndarray) -> np.ndarray:
    """HDR-FLIP error per pixel (H x W, in [0, 1]), the photograph as reference.

    FLIP derives its exposure range from the reference and calls sys.exit when
    that range is empty (an all-black reference: log of zero). So both images
    are first scaled together to a reference mean of 1 (HDR-FLIP's exposure
    range moves with the scale, the map does not), negative values (a
    calibrated photo's noise below black) are clipped to 0, and 1e-6 is added
    to both: an all-black pair becomes a constant one, which FLIP accepts."""
    import flip_evaluator as flip

    reference, test = np.maximum(photo, 0.0), np.maximum(render, 0.0)
    mean = float(reference.mean()) or float(test.mean())
    scale = 1.0 / mean if mean > 0 else 1.0
    reference = np.ascontiguousarray(reference * scale + 1e-6, dtype=np.float32)
    test = np.ascontiguousarray(test * scale + 1e-6, dtype=np.float32)
    error, _, _ = flip.evaluate(reference, test, "HDR", applyMagma=False, computeMeanError=False)
    error = np.asarray(error, dtype=np.float32)
    return error[..., 0] if error.ndim == 3 else error


def rec709_to_lab(rgb: np.ndarray) -> np.ndarray:
    """Linear Rec.709 (D65) to CIELAB (D65), white Y = 1."""
    import colour

    xyz = np.asarray(rgb, dtype=np.float64) @ _SRGB_TO_XYZ.T
    return colour.XYZ_to_Lab(xyz, colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"])


def delta_e_mean_colour(photo: np.ndarray, render: np.ndarray, usable: np.ndarray) -> float:
    """CIEDE2000 (textiles, kL = 2) between the mean colours, both scaled so the photo's mean Y is 0.5:
    the fabric's colour at a mid exposure, not the apparatus' absolute light level."""
    import colour

    photo_mean, render_mean = photo[usable].mean(axis=0), render[usable].mean(axis=0)
    luminance = float(_SRGB_TO_XYZ[1] @ photo_mean)
    scale = 0.5 / luminance if luminance > 0 else 1.0
    lab_photo, lab_render = rec709_to_lab(photo_mean * scale), rec709_to_lab(render_mean * scale)
    return float(colour.delta_E(lab_photo, lab_render, method="CIE 2000", textiles=True))


def compare_images(photo: np.ndarray, render: np.ndarray, usable: np.ndarray, *, epsilon: float = RELATIVE_EPSILON,
                   yarn_scale_px: float | None = None,
                   render_noise: np.ndarray | None = None) -> tuple[Metrics, np.ndarray]:  # fmt: skip
    """(the metrics, the FLIP map) of `render` against `photo` on the `usable` pixels; with `yarn_scale_px` (one
    yarn period in pixels) the yarn-scale error and the spectrum distance too (`compare.texture`), the latter
    without the render's noise where `render_noise` (its noise image) is given."""
    from compare import texture

    photo, render = np.asarray(photo, dtype=np.float64), np.asarray(render, dtype=np.float64)
    usable = np.asarray(usable, dtype=bool)
    validate(photo, render, usable)
    if yarn_scale_px is not None:
        yarn_scale_px = texture.checked_scale(yarn_scale_px)
    difference = (render - photo)[usable]
    rmse = math.sqrt(float(np.mean(difference**2)))
    floor = max(epsilon * float(photo[usable].mean()) ** 2, 1e-30)
    relative = float(np.mean(difference**2 / (photo[usable] ** 2 + floor)))
    # SSIM and FLIP filter over neighbourhoods: outside the usable pixels the render takes the photo's
    # values, so what lies there (background, clipped pixels) neither adds error nor leaks into it.
    inside = np.where(usable[..., None], render, photo)
    similarity, exposure = ssim(photo, inside, usable)
    flip_error = flip_map(photo, inside)
    metrics = Metrics(rmse=rmse, relative_mse=relative, relative_epsilon=epsilon, ssim=similarity,
                      ssim_exposure=exposure, flip=float(flip_error[usable].mean()),
                      delta_e_mean_colour=delta_e_mean_colour(photo, render, usable),
                      pixels=int(usable.sum()),
                      **_texture_metrics(photo, render, usable, yarn_scale_px, render_noise))  # fmt: skip
    return metrics, flip_error


def _texture_metrics(photo: np.ndarray, render: np.ndarray, usable: np.ndarray, scale: float | None,
                     render_noise: np.ndarray | None) -> dict:  # fmt: skip
    """`compare.texture`'s metrics as `Metrics` fields: NaN where the photo's mean luminance is not positive (a
    black frame: they normalise by it), the yarn scale's None without a scale."""
    from compare import texture

    lit = float(texture.luminance(photo)[usable].mean()) > 0
    values = {"histogram_distance": texture.histogram_distance(photo, render, usable) if lit else math.nan,
              "yarn_scale_px": scale, "yarn_scale_error": None, "spectrum_distance": None}  # fmt: skip
    if scale is not None and lit:
        values["yarn_scale_error"] = texture.yarn_scale_error(photo, render, usable, scale_px=scale)
        values["spectrum_distance"] = texture.spectrum_distance(photo, render, usable, scale_px=scale,
                                                                render_noise=render_noise)  # fmt: skip
        values["spectrum_noise_removed"] = render_noise is not None
        direction = texture.weave_direction(photo, usable, scale_px=scale)
        values["weave_direction_deg"] = direction
        values["photo_period_px"] = texture.weave_period(photo, usable, scale_px=scale, direction_deg=direction)
        values["render_period_px"] = texture.weave_period(render, usable, scale_px=scale, direction_deg=direction)
    elif scale is not None:
        values["yarn_scale_error"] = values["spectrum_distance"] = math.nan
        values["photo_period_px"] = values["render_period_px"] = values["weave_direction_deg"] = math.nan
    return values
