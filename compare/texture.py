"""Photograph-against-render metrics that do not depend on where each fiber lies: the scale a procedural fabric can
match. Linear RGB in, on the usable pixels (sample region, not clipped); pure functions of arrays.

The pixel metrics (`compare.metrics`: RMSE, relative MSE, SSIM, FLIP) compare two placements of fibers when the
render's geometry is procedural: its fibers never lie where the real sample's do, so every model scores about the
same on them. These compare what a model can get right:

- `yarn_scale_error`: the relative RMS difference of the two images low-passed at the yarn scale (a Gaussian
  of standard deviation one yarn period, by normalised convolution over the usable pixels: Knutsson and Westin
  1993, "Normalized and differential convolution", CVPR): the shading across the sample, the fiber placement
  averaged away.
- `histogram_distance`: the 1-D Wasserstein (earth mover's) distance between the usable pixels' luminance
  distributions, both in units of the photograph's mean luminance: how bright and how contrasted the pixels
  are, wherever they lie.
- `spectrum_distance`: the RMS log-ratio of the radially averaged amplitude spectra of the mean-normalised
  luminance, from half the yarn frequency to the Nyquist: the texture's period and contrast, not its phase.

The scale is an argument in pixels (one yarn period as the camera sees it), so this module needs no renderer:
the workspace stage (`swatchlab.sessions.comparison`) derives it from the material's weave and the camera.
"""

from __future__ import annotations

import math

import numpy as np

from compare.metrics import MetricInputError, validate
from configuration.vocabulary import REC709_LUMINANCE

_LUMINANCE = np.array(REC709_LUMINANCE)
# A floor under the radially averaged power (the squared contrast per frequency bin, dimensionless): a render
# with no texture at all scores a large but finite spectrum distance, and two textureless images score 0.
SPECTRUM_FLOOR = 1e-12
# The largest share of a band's power that a render's noise may have for `spectrum_distance` to count the band:
# the noise-free power is then at least a quarter of the band's, so the noise estimate's error (about 6 % draw to
# draw, `noise_power`) moves the band's log-ratio by at most about 0.08. Measured on a synthetic texture with
# noise 0.6 of its mean per pixel: at 0.5 a render with half the photograph's contrast has no band left; at 0.9
# the right texture scores 0.16 where at 0.75 it scores 0.13 (noise-free: 0.001; a wrong one: 0.7).
MAX_NOISE_SHARE = 0.75
# The spectrum's window falls to 0 over this many pixels towards each hole of the usable mask (clipped pixels):
# a hard edge would spread the texture's power over every frequency, and by how much would depend on its phase.
HOLE_TAPER_PX = 4.0


def _checked(photo, render, usable) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    photo, render = np.asarray(photo, dtype=np.float64), np.asarray(render, dtype=np.float64)
    usable = np.asarray(usable, dtype=bool)
    validate(photo, render, usable)
    return photo, render, usable


def checked_scale(scale_px) -> float:
    """`scale_px` as a float, or MetricInputError: a yarn period in pixels is a finite number > 0."""
    try:
        scale = float(scale_px)
    except (TypeError, ValueError):
        raise MetricInputError(f"yarn scale {scale_px!r}: expected a number of pixels") from None
    if not (math.isfinite(scale) and scale > 0):
        raise MetricInputError(f"yarn scale {scale_px!r} px: expected a finite number of pixels > 0")
    return scale


def _photo_mean_luminance(photo: np.ndarray, usable: np.ndarray) -> tuple[np.ndarray, float]:
    lum = photo @ _LUMINANCE
    mean = float(lum[usable].mean())
    if not mean > 0:
        raise MetricInputError(f"photograph: mean luminance {mean:.3g} over the usable pixels, nothing to "
                               "normalise by (an all-black photograph?)")  # fmt: skip
    return lum, mean


def luminance(image: np.ndarray) -> np.ndarray:
    """Rec. 709 luminance (H x W) of a linear H x W x 3 image."""
    return np.asarray(image, dtype=np.float64) @ _LUMINANCE


def yarn_scale_lowpass(image: np.ndarray, usable: np.ndarray, *, scale_px: float) -> np.ndarray:
    """`image` (H x W or H x W x C) low-passed by a Gaussian of standard deviation `scale_px` over its
    `usable` pixels only: normalised convolution, G * (image x usable) / G * usable (Knutsson and Westin 1993),
    so a pixel outside the mask neither adds to nor darkens its neighbours' averages (the image's border is
    outside too). Pixels with no usable pixel within reach are NaN. A period of `scale_px` is attenuated to
    exp(-2 pi^2) (nothing), twice it (a plain weave's repeat) to exp(-pi^2 / 2), under 1%."""
    from scipy.ndimage import gaussian_filter

    image = np.asarray(image, dtype=np.float64)
    usable = np.asarray(usable, dtype=bool)
    scale = checked_scale(scale_px)
    if usable.shape != image.shape[:2]:
        raise MetricInputError(f"usable mask {usable.shape} does not match the image {image.shape[:2]}")
    weight = usable.astype(np.float64)
    sigma = (scale, scale) + (0,) * (image.ndim - 2)
    numerator = gaussian_filter(np.where(usable.reshape(usable.shape + (1,) * (image.ndim - 2)), image, 0.0),
                                sigma, mode="constant", cval=0.0)  # fmt: skip
    denominator = gaussian_filter(weight, (scale, scale), mode="constant", cval=0.0)
    denominator = denominator.reshape(denominator.shape + (1,) * (image.ndim - 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(denominator > 1e-12, numerator / np.maximum(denominator, 1e-300), np.nan)


def yarn_scale_error(photo: np.ndarray, render: np.ndarray, usable: np.ndarray, *, scale_px: float) -> float:
    """Relative RMS difference of the two images low-passed at the yarn scale, over the usable pixels:
    sqrt(sum (R' - P')^2) / sqrt(sum P'^2), the sums over the usable pixels and the three channels, P' and R'
    the photograph and the render through `yarn_scale_lowpass` (a Gaussian of standard deviation `scale_px`,
    one yarn period in pixels, by normalised convolution over the usable pixels).

    Where each fiber lies is averaged away; what is left is the shading at the scale of a few yarns (the
    highlight's shape, the falloff across the sample, the colour), which a procedural fabric can match. 0: the
    same; 1: a black render; a render k times as bright everywhere scores |k - 1|."""
    photo, render, usable = _checked(photo, render, usable)
    scale = checked_scale(scale_px)
    low_photo = yarn_scale_lowpass(photo, usable, scale_px=scale)[usable]
    low_render = yarn_scale_lowpass(render, usable, scale_px=scale)[usable]
    reference = math.sqrt(float(np.sum(low_photo**2)))
    if not reference > 0:
        raise MetricInputError("photograph: black over the usable pixels at the yarn scale, nothing to compare with")
    return math.sqrt(float(np.sum((low_render - low_photo) ** 2))) / reference


def histogram_distance(photo: np.ndarray, render: np.ndarray, usable: np.ndarray) -> float:
    """The 1-D Wasserstein distance W1 between the luminance distributions of the usable pixels of the two
    images, both divided by the photograph's mean luminance (dimensionless).

    W1 is the earth mover's distance (Rubner et al. 2000; in 1-D the L1 distance between the quantile
    functions, here exactly mean |sort(a) - sort(b)|, the two samples being the same pixels). Unlike a binned
    histogram distance (chi-square, Kullback-Leibler) it needs no bins, stays finite when the two
    distributions do not overlap, and reads in the units of the luminance: a render 10% brighter everywhere
    scores 0.1, one with the photograph's mean but no texture scores the photograph's mean absolute deviation
    over its mean. Where each pixel lies does not count: a shifted texture scores 0."""
    photo, render, usable = _checked(photo, render, usable)
    lum_photo, mean = _photo_mean_luminance(photo, usable)
    a = np.sort(lum_photo[usable] / mean)
    b = np.sort(luminance(render)[usable] / mean)
    return float(np.mean(np.abs(a - b)))


def _window(usable: np.ndarray) -> tuple[slice, slice]:
    rows, cols = np.nonzero(usable)
    return slice(int(rows.min()), int(rows.max()) + 1), slice(int(cols.min()), int(cols.max()) + 1)


def contrast_periodogram(image: np.ndarray, usable: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(radial frequency in cycles per pixel, power) of every FFT sample of the mean-normalised luminance over
    the usable window, both arrays the window's shape.

    The window is the bounding box of the usable pixels. In it the contrast is luminance / its mean over the
    usable pixels - 1, set to 0 (the mean: no texture) at the unusable ones, times a 2-D Hann window and, where
    the mask has holes (clipped pixels), a raised-cosine taper to 0 over `HOLE_TAPER_PX` towards each hole.
    The power |FFT|^2 is divided by the sum of the squared window, so that it sums to the windowed contrast's
    variance (Parseval). An image with no positive mean (a black render) has no contrast: zero power."""
    fy, fx, power = _periodogram(image, usable)
    return np.hypot(fy, fx), power


def _periodogram(image: np.ndarray, usable: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(frequency along y, frequency along x, power): `contrast_periodogram`'s samples, NumPy's FFT order."""
    lum, mask, mean, window, _ = _windowed_luminance(image, usable)
    contrast = np.where(mask, lum / mean - 1.0, 0.0) if mean > 0 else np.zeros_like(lum)
    power = np.abs(np.fft.fft2(contrast * window)) ** 2 / max(float(np.sum(window**2)), 1e-300)
    height, width = lum.shape
    fy, fx = np.meshgrid(np.fft.fftfreq(height), np.fft.fftfreq(width), indexing="ij")
    return fy, fx, power


def _windowed_luminance(image: np.ndarray, usable: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, np.ndarray,
                                                                         tuple[slice, slice]]:  # fmt: skip
    """(luminance, mask, mean luminance over the mask, window, the bounding box's (rows, cols)) over the usable
    pixels' bounding box: the periodogram's inputs (`contrast_periodogram`)."""
    image = np.asarray(image, dtype=np.float64)
    usable = np.asarray(usable, dtype=bool)
    if image.ndim != 3 or image.shape[2] != 3 or usable.shape != image.shape[:2]:
        raise MetricInputError(f"expected an H x W x 3 image and its H x W mask, got {image.shape} and {usable.shape}")
    if not usable.any():
        raise MetricInputError("no usable pixel (sample region empty or all clipped)")
    rows, cols = _window(usable)
    lum, mask = luminance(image)[rows, cols], usable[rows, cols]
    height, width = lum.shape
    window = np.outer(np.hanning(height), np.hanning(width)) if min(height, width) > 2 else np.ones_like(lum)
    if not mask.all():
        from scipy.ndimage import distance_transform_edt

        distance = distance_transform_edt(mask)  # to the nearest hole; the Hann window sees to the border
        window = window * (0.5 - 0.5 * np.cos(np.pi * np.clip((distance - 0.5) / HOLE_TAPER_PX, 0.0, 1.0)))
    return lum, mask, float(lum[mask].mean()), window, (rows, cols)


def noise_power(render: np.ndarray, noise: np.ndarray, usable: np.ndarray) -> float:
    """The power that a render's Monte Carlo noise adds at every frequency of its `contrast_periodogram`, from
    its noise image (`RenderResult.noise_image`: one draw of that noise, uncorrelated with the render).

    Each sample lands in one pixel (a box filter), so the pixels' noise is independent and its expected power
    is the same at every frequency, however it varies from pixel to pixel: the window-weighted mean of the
    noise's squared contrast (its luminance over the render's mean; Parseval). One number, estimated from
    every pixel of the noise image; its own periodogram would be as noisy, band by band, as the noise."""
    _, mask, mean, window, (rows, cols) = _windowed_luminance(render, usable)
    if np.shape(noise) != np.shape(render):
        raise MetricInputError(f"noise image {np.shape(noise)}: expected the render's shape {np.shape(render)}")
    if not mean > 0:
        return 0.0
    contrast = np.where(mask, luminance(np.asarray(noise, dtype=np.float64))[rows, cols] / mean, 0.0)
    return float(np.sum((contrast * window) ** 2)) / max(float(np.sum(window**2)), 1e-300)


def radial_power_spectrum(image: np.ndarray, usable: np.ndarray, *,
                          edges: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(frequencies, power): the `contrast_periodogram` averaged over rings of radial frequency, ring k from
    `edges[k]` to `edges[k + 1]` (cycles per pixel; the last ring holds its upper edge), reported at the ring's
    geometric centre. Default: rings of width 1/N centred on k/N, k = 0 .. N/2, N the window's shorter side. A
    ring that holds no FFT sample has NaN power."""
    radius, power = contrast_periodogram(image, usable)
    if edges is None:
        n = min(radius.shape)
        edges = (np.arange(n // 2 + 2) - 0.5) / n
        centres = np.arange(n // 2 + 1) / n
    else:
        edges = np.asarray(edges, dtype=np.float64)
        if edges.ndim != 1 or len(edges) < 2 or not (np.diff(edges) > 0).all() or edges[0] < 0:
            raise MetricInputError(f"ring edges {edges}: expected at least two increasing frequencies >= 0")
        centres = np.sqrt(edges[:-1] * edges[1:]) if edges[0] > 0 else 0.5 * (edges[:-1] + edges[1:])
    ring = np.searchsorted(edges, radius.ravel(), side="right") - 1
    ring[radius.ravel() == edges[-1]] = len(edges) - 2  # the last ring holds its upper edge (the Nyquist)
    inside = (ring >= 0) & (ring < len(edges) - 1)
    sums = np.bincount(ring[inside], weights=power.ravel()[inside], minlength=len(edges) - 1)
    counts = np.bincount(ring[inside], minlength=len(edges) - 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return centres, np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)


def spectrum_peak(image: np.ndarray, usable: np.ndarray, *, low_frequency: float,
                  local_maximum: bool = False) -> tuple[float, float]:  # fmt: skip
    """(period in pixels, prominence) of the strongest ring of the radially averaged power spectrum
    (`radial_power_spectrum`, rings of width 1 / N, N the usable window's shorter side) at or above
    `low_frequency` cycles per pixel, and how far it stands out: its power over the median ring's (0 for an image
    with no texture; white noise alone gives about 1.3). With `local_maximum`, only a ring above both its
    neighbours (the one below the band's first ring included) counts: a spectrum that falls through the whole
    band has its largest ring at the band's edge, which is no period of the image. (NaN, 0) when no ring
    qualifies.

    A render's Monte Carlo noise adds the same power to every ring (`noise_power`), so it does not move the
    peak; only the rings' own scatter can, where the noise's power is many times the weave's."""
    frequencies, power = radial_power_spectrum(image, usable)
    return _strongest_ring(frequencies, power, low_frequency, local_maximum=local_maximum)


def _strongest_ring(frequencies: np.ndarray, power: np.ndarray, low_frequency: float, *,
                    local_maximum: bool) -> tuple[float, float]:  # fmt: skip
    """`spectrum_peak` of a spectrum given as rings (`frequencies`, `power`; NaN where a ring is empty)."""
    above = (frequencies >= low_frequency) & (frequencies > 0) & (frequencies <= 0.5) & np.isfinite(power)
    if local_maximum:
        padded = np.concatenate(([np.inf], np.where(np.isfinite(power), power, np.inf), [-np.inf]))
        above &= (power > padded[:-2]) & (power > padded[2:])
    if not above.any():
        return math.nan, 0.0
    peak = int(np.flatnonzero(above)[np.argmax(power[above])])
    if power[peak] <= SPECTRUM_FLOOR:  # no texture (a flat image's power is rounding error)
        return 1.0 / float(frequencies[peak]), 0.0
    return 1.0 / float(frequencies[peak]), float(power[peak]) / max(float(np.median(power[above])), SPECTRUM_FLOOR)


def directional_power_spectrum(image: np.ndarray, usable: np.ndarray, *,
                               direction_deg: float) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(frequencies, power): the `contrast_periodogram` along one direction of frequency. Its samples within one
    FFT sample (1 / N, N the usable window's shorter side) of the line through the origin at `direction_deg`
    are averaged in rings of width 1 / N by their distance along the line (both ways: a real image's spectrum is
    symmetric), ring k centred on k / N, k = 0 .. N/2. The direction is that of the frequency vector in the
    image, degrees from its x axis towards its rows' order: 0 is a texture that varies along each row (vertical
    yarns), 90 one that varies down the columns. A ring that holds no sample has NaN power."""
    fy, fx, power = _periodogram(image, usable)
    n = min(power.shape)
    angle = math.radians(float(direction_deg))
    along = fx * math.cos(angle) + fy * math.sin(angle)
    across = fy * math.cos(angle) - fx * math.sin(angle)
    ring = np.rint(np.abs(along) * n).astype(np.int64)
    inside = (np.abs(across) <= 1.0 / n + 1e-12) & (ring <= n // 2)
    sums = np.bincount(ring[inside], weights=power[inside], minlength=n // 2 + 1)
    counts = np.bincount(ring[inside], minlength=n // 2 + 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.arange(n // 2 + 1) / n, np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)


def _weave_band(image, usable, scale_px) -> tuple[np.ndarray, np.ndarray, float | None]:
    """(image, usable as arrays, the lowest frequency of the band a weave's period is looked for in, as
    `spectrum_bands`'s; None without a usable pixel or a band)."""
    image, usable = np.asarray(image, dtype=np.float64), np.asarray(usable, dtype=bool)
    checked_scale(scale_px)
    if not usable.any():
        return image, usable, None
    rows, cols = _window(usable)
    edges = spectrum_bands(scale_px, min(rows.stop - rows.start, cols.stop - cols.start))
    return image, usable, None if edges is None else float(edges[0])


def weave_direction(image: np.ndarray, usable: np.ndarray, *, scale_px: float) -> float:
    """The direction of the image's strongest spatial frequency in the weave's band, in degrees in [0, 180) (as
    `directional_power_spectrum` measures it): the largest sample of its periodogram, smoothed over 3 x 3 samples
    (one sample's power scatters as much as its mean), from half the yarn frequency (`spectrum_bands`) to the
    Nyquist. A photograph of a weave has it across its most contrasted yarns. NaN where the image has no texture
    or no band (`weave_period`)."""
    from scipy.ndimage import uniform_filter

    image, usable, low = _weave_band(image, usable, scale_px)
    if low is None:
        return math.nan
    fy, fx, power = _periodogram(image, usable)
    smoothed = uniform_filter(power, size=3, mode="wrap")
    radius = np.hypot(fy, fx)
    band = (radius >= low) & (radius <= 0.5)
    if not band.any() or smoothed[band].max() <= SPECTRUM_FLOOR:
        return math.nan
    peak = np.flatnonzero(band.ravel())[np.argmax(smoothed[band])]
    return float(np.degrees(np.arctan2(fy.ravel()[peak], fx.ravel()[peak])) % 180.0)


def weave_period(image: np.ndarray, usable: np.ndarray, *, scale_px: float,
                 direction_deg: float | None = None) -> float:  # fmt: skip
    """The weave's period in pixels as the image shows it along one direction: the strongest local maximum of its
    `directional_power_spectrum` at `direction_deg` (default: the image's own `weave_direction`) from the repeat
    of two yarns (half the yarn frequency, 1 / (2 `scale_px`), as `spectrum_bands`; never below 2 / N, where the
    window leaks the mean) to the Nyquist. A comparison measures the render along its photograph's direction.

    Along one direction, not over all: a weave's spectrum is a lattice, and which of its points is strongest
    depends on how the yarns are shaded. A plain weave's yarns give its period P across them; its crossings,
    bright where one yarn is on top and dark where the other is, give a checkerboard whose frequency lies on the
    diagonal, at 1 / (P sqrt 2). The demo's photographs peak across their yarns (7.5 px on cotton) and its
    volume models' renders, which show the crossings, on the diagonal (10 px): the radially averaged spectrum
    called them off their photograph's period, where along the photograph's direction they peak at it (measured
    23 Dec). A render that does not show the weave at its period, or not in that direction (another weave, a
    rotated sample, a grid too coarse for its yarns), peaks elsewhere or nowhere. NaN for a textureless image,
    and where `spectrum_bands` has no band (a yarn of about a pixel, or a window of a few pixels)."""
    image, usable, low = _weave_band(image, usable, scale_px)
    if low is None:
        return math.nan
    if direction_deg is None:
        direction_deg = weave_direction(image, usable, scale_px=scale_px)
    if not math.isfinite(direction_deg):
        return math.nan
    frequencies, power = directional_power_spectrum(image, usable, direction_deg=direction_deg)
    period, prominence = _strongest_ring(frequencies, power, low, local_maximum=True)
    return period if prominence > 0 else math.nan


def spectrum_bands(scale_px: float, shorter_side: int) -> np.ndarray | None:
    """The edges of the half-octave bands `spectrum_distance` compares, in cycles per pixel: from half the
    yarn frequency, 1 / (2 `scale_px`) (a plain weave's repeat of two yarns; the yarn frequency itself is then
    inside), to the Nyquist, 0.5, in log-spaced bands about half an octave wide; never below 2 / N (N the
    window's `shorter_side`: the Hann window leaks the mean into the lowest two rings). None when that range is
    under a quarter of an octave (a yarn period of about a pixel): nothing to compare."""
    low = max(0.5 / checked_scale(scale_px), 2.0 / max(int(shorter_side), 1))
    if low >= 0.5:
        return None
    count = round(2 * math.log2(0.5 / low))
    if count < 1:
        return None
    return low * (0.5 / low) ** (np.arange(count + 1) / count)


def spectrum_distance(photo: np.ndarray, render: np.ndarray, usable: np.ndarray, *, scale_px: float,
                      render_noise: np.ndarray | None = None) -> float:  # fmt: skip
    """RMS over the half-octave bands from the yarn scale to the Nyquist (`spectrum_bands`) of ln(A_render /
    A_photo), A the radially averaged amplitude spectrum (the square root of the band's mean power,
    `radial_power_spectrum`) of each image's mean-normalised luminance over the usable window
    (`contrast_periodogram`); each band counts once.

    Does the render have the photograph's weave period and texture contrast? Where the yarns and fibers lie
    (the texture's phase) and the overall brightness (each image is divided by its own mean) do not count: a
    shifted texture scores about 0, a render with k times the photograph's contrast at every frequency scores
    |ln k|, a weave of another period the log-ratio at the two periods. Bands, not rings of one FFT sample's
    width: the periodogram of one ring is noisy (chi-square of a few degrees of freedom), a half-octave band
    averages many, and the yarn's octave weighs as much as the fibers'. NaN when there is no band (a yarn
    period of about a pixel, or a window of a few pixels): nothing to compare at these frequencies.

    A render's Monte Carlo noise adds power at every frequency, most of it in the fibers' bands, so a noisy
    render of the right texture scores as too contrasted, and the noisier model as the worse one. With
    `render_noise` (the render's noise image) its power (`noise_power`, the same in every band) is taken out of
    each band of the render, and only the bands where it was at most `MAX_NOISE_SHARE` of the render's power
    count: there the noise-free power is at least a quarter of the band's, elsewhere the render says little
    of its texture. NaN when no band is left (a render too noisy to say anything of its texture). Two other ways
    were tried on a synthetic texture with noise 0.6 of its mean per pixel, where the noise-free render scores
    0.001: every band, the difference floored at a tenth of the band's power, scored 0.63 (a small difference
    of two noisy powers, whose log goes where the noise takes it); the photograph given the render's noise
    power instead scored 0.06, but then a wrong texture's distance shrinks with the noise (0.72 noise-free, 0.38
    at 0.6, 0.20 at 1.2), so the noisier model would score the better."""
    photo, render, usable = _checked(photo, render, usable)
    scale = checked_scale(scale_px)
    _photo_mean_luminance(photo, usable)
    rows, cols = _window(usable)
    edges = spectrum_bands(scale, min(rows.stop - rows.start, cols.stop - cols.start))
    if edges is None:
        return math.nan
    _, power_photo = radial_power_spectrum(photo, usable, edges=edges)
    _, power_render = radial_power_spectrum(render, usable, edges=edges)
    held = np.isfinite(power_photo) & np.isfinite(power_render)
    if render_noise is not None:
        level = noise_power(render, render_noise, usable)
        held &= level <= MAX_NOISE_SHARE * np.where(np.isfinite(power_render), power_render, 0.0)
        power_render = power_render - level
    if not held.any():
        return math.nan
    ratio = 0.5 * np.log((power_render[held] + SPECTRUM_FLOOR) / (power_photo[held] + SPECTRUM_FLOOR))
    return math.sqrt(float(np.mean(ratio**2)))
