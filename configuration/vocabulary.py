"""The words every stage shares: the models, the splits, the metrics (and which way is better), the error images,
the fiber parameters' names, and Rec. 709's luminance weights. One home, so no stage keeps a copy.

Pure data: importable by every stage, the web gallery and remote workers.
"""

from __future__ import annotations

from dataclasses import dataclass

from configuration.materials import FIBER_PARAMETER_DOMAIN

# The appearance models in the order Khungurn et al. 2015's evaluation shows them (supplementary Section 5) (photograph, then these);
# `render_backend.models.registry` registers exactly these names.
MODEL_NAMES: tuple[str, ...] = ("fiber", "volume-bcsdf", "microflake")

# A sample shot is fitted to ("fit") or only judged ("holdout").
SPLITS: tuple[str, ...] = ("fit", "holdout")

# The fiber model's parameters as the manifest, the plugins and the catalogue name them.
FIBER_PARAMETERS: tuple[str, ...] = tuple(FIBER_PARAMETER_DOMAIN)

# Linear Rec. 709 / sRGB primaries, D65 white: Y = 0.2126 R + 0.7152 G + 0.0722 B (ITU-R BT.709-6, item 3.3).
REC709_LUMINANCE: tuple[float, float, float] = (0.2126, 0.7152, 0.0722)


@dataclass(frozen=True)
class Metric:
    """One comparison metric: its catalogue name, the label tables print, which way is better, what it means."""

    name: str
    label: str
    lower_is_better: bool
    meaning: str


METRICS: dict[str, Metric] = {
    m.name: m
    for m in (
        Metric("rmse", "rmse", True, "root-mean-square difference of linear RGB over the sample region"),
        Metric("relative_mse", "rel. mse", True, "mean of (render - photo)^2 / (photo^2 + eps): error as a share of the signal"),
        Metric("ssim", "ssim", False, "structural similarity of the tone-mapped images (1: identical)"),
        Metric("flip", "flip", True, "mean HDR-FLIP: the perceived difference when flipping between the two (0: none)"),
        Metric("delta_e", "ΔE00", True, "CIEDE2000 between the mean colours of the sample region (about 1: just noticeable)"),
        # At the scale a procedural fabric can match (`compare.texture`): where each fiber lies does not count.
        Metric("yarn_scale_error", "yarn err", True, "relative RMS difference of the images low-passed at one yarn period: the shading across the sample, fiber placement averaged away (0: the same, 1: a black render)"),
        Metric("histogram_distance", "lum. W1", True, "Wasserstein distance between the pixels' luminance distributions, in the photo's mean luminance: brightness and contrast wherever the pixels lie (0.1: 10% brighter)"),
        Metric("spectrum_distance", "spectrum", True, "RMS log-ratio of the luminance contrast's amplitude spectra, half the yarn frequency to Nyquist, the render's Monte Carlo noise taken out: the weave's period and texture contrast, not their phase (ln 2 = 0.69: twice or half the contrast; missing: the render's noise drowns every band, render more samples)"),
    )
}  # fmt: skip
METRIC_NAMES: tuple[str, ...] = tuple(METRICS)

# The error images of a comparison; the display-referred ones are shown as they are (no exposure, no tone map).
ERROR_IMAGES: tuple[str, ...] = ("relative", "false_colour", "flip")
DISPLAY_REFERRED_IMAGES: tuple[str, ...] = ("false_colour", "flip")


@dataclass(frozen=True)
class ErrorImageScale:
    """How an error image maps its quantity to colour, for `compare` (which draws it) and the gallery's legend:
    matplotlib's `colormap` over [low, high] (beyond saturates), or None: the linear value itself, shown through
    the viewer's exposure like a photograph (low black, high white at 0 EV)."""

    name: str
    label: str
    colormap: str | None
    low: float
    high: float
    quantity: str
    low_means: str
    high_means: str
    percent: bool = False  # a ratio, said in percent


ERROR_IMAGE_SCALES: dict[str, ErrorImageScale] = {
    s.name: s
    for s in (
        ErrorImageScale("relative", "relative error", None, 0.0, 1.0, "|render − photo| / photo, per channel",
                        "no difference (black)", "a difference this share of the photo's value or more (white;"
                        " the viewer's exposure scales it)", percent=True),
        ErrorImageScale("false_colour", "signed luminance error", "coolwarm", -0.5, 0.5,
                        "(render − photo) / photo of luminance", "the render this much darker or more (blue)",
                        "the render this much brighter or more (red)", percent=True),
        ErrorImageScale("flip", "FLIP", "magma", 0.0, 1.0, "HDR-FLIP perceived difference",
                        "no visible difference (black)", "the largest perceived difference (light yellow)"),
    )
}  # fmt: skip
