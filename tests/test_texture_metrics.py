"""compare.texture: the metrics at the scale a procedural fabric can match, on synthetic arrays with known answers,
and the ranking that matters: a render of the truth on another placement of its fibers scores clearly better than a
wrong model on the same placement, where the pixel metrics hardly tell the two apart."""

import math

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from compare import MetricInputError, compare_images
from compare.texture import (
    contrast_periodogram,
    histogram_distance,
    luminance,
    noise_power,
    radial_power_spectrum,
    spectrum_bands,
    spectrum_distance,
    spectrum_peak,
    weave_direction,
    weave_period,
    yarn_scale_error,
    yarn_scale_lowpass,
)

TINT = np.array([1.0, 0.8, 0.6])
PERIOD = 24  # the synthetic textures' period in pixels (it divides both sides)


def texture(seed=1, period=PERIOD, shape=(72, 96), contrast=0.3) -> np.ndarray:
    """A periodic texture with a broad spectrum (a smoothed random tile, repeated), linear RGB about 0.1."""
    tile = gaussian_filter(np.random.default_rng(seed).standard_normal((period, period)), 1.0, mode="wrap")
    reps = (math.ceil(shape[0] / period), math.ceil(shape[1] / period))
    lum = np.tile(0.1 * (1 + contrast * tile / tile.std()), reps)[: shape[0], : shape[1]]
    return lum[..., None] * TINT


def everywhere(image) -> np.ndarray:
    return np.ones(image.shape[:2], bool)


def holed(image) -> np.ndarray:
    usable = everywhere(image)
    usable[:, :20] = False  # outside the sample region
    usable[40:46, 50:58] = False  # a clipped highlight
    return usable


def test_a_shifted_texture_scores_as_the_texture_itself():
    photo = texture()
    render = np.roll(photo, (5, 7), axis=(0, 1))  # the same texture, its fibers elsewhere
    usable = everywhere(photo)
    assert histogram_distance(photo, render, usable) == pytest.approx(0.0, abs=1e-12)
    assert spectrum_distance(photo, render, usable, scale_px=8) < 0.01
    assert yarn_scale_error(photo, render, usable, scale_px=PERIOD) < 0.02  # averaged over one period
    # A pixel-by-pixel comparison sees a different image.
    metrics, _ = compare_images(photo, render, usable)
    assert metrics.rmse / 0.1 > 0.3 and metrics.ssim < 0.5
    # A window cut to the usable pixels, with a hole the window tapers towards: a finite window of a line spectrum
    # depends a little on the phase (measured 0.074: the contrast of a 7% brighter texture), far under ln 2.
    assert spectrum_distance(photo, render, holed(photo), scale_px=8) < 0.1


def test_brightness_is_seen_by_the_yarn_scale_and_the_histogram_not_by_the_spectrum():
    photo = texture()
    usable = holed(photo)
    assert yarn_scale_error(photo, 1.1 * photo, usable, scale_px=8) == pytest.approx(0.1, rel=1e-9)
    assert histogram_distance(photo, 1.1 * photo, usable) == pytest.approx(0.1, rel=1e-9)
    assert spectrum_distance(photo, 1.1 * photo, usable, scale_px=8) == pytest.approx(0.0, abs=1e-9)
    assert yarn_scale_error(photo, np.zeros_like(photo), usable, scale_px=8) == pytest.approx(1.0)


@pytest.mark.parametrize("k", [0.5, 2.0])
def test_a_contrast_change_is_seen_by_the_spectrum_and_the_histogram(k):
    photo = texture()
    usable = holed(photo)
    mean = photo[usable].mean(axis=0)
    render = mean + k * (photo - mean)  # the same mean, k times the texture's contrast
    assert spectrum_distance(photo, render, usable, scale_px=8) == pytest.approx(abs(math.log(k)), abs=1e-3)
    lum = luminance(photo)[usable]
    expected = abs(1 - k) * np.mean(np.abs(lum - lum.mean())) / lum.mean()  # a monotone map keeps the order
    assert histogram_distance(photo, render, usable) == pytest.approx(expected, rel=1e-9)
    # At the yarn scale the mean is what is left, and it did not change.
    assert yarn_scale_error(photo, render, usable, scale_px=PERIOD) < 0.03


def weave(period: float, seed: int, shape=(72, 96)) -> np.ndarray:
    """Yarns of `period` pixels both ways (bright crossings), with a little pixel noise: a line spectrum at the
    yarn frequency and its diagonal, over a flat floor."""
    y, x = np.mgrid[0 : shape[0], 0 : shape[1]]
    lum = 0.1 * (1 + 0.5 * np.sin(np.pi * x / period) ** 2 * np.sin(np.pi * y / period) ** 2)
    noise = 0.01 * np.random.default_rng(seed).random(shape)
    return (lum + noise)[..., None] * TINT


def test_a_weave_of_another_period_is_seen_by_the_spectrum():
    photo = weave(8, seed=1)
    usable = everywhere(photo)
    assert spectrum_distance(photo, np.roll(weave(8, seed=2), 3, axis=1), usable, scale_px=8) < 0.15
    assert spectrum_distance(photo, weave(12, seed=2), usable, scale_px=8) > 1.0
    assert spectrum_distance(photo, weave(5, seed=2), usable, scale_px=8) > 1.0


def test_the_histogram_distance_is_the_wasserstein_distance():
    from scipy.stats import wasserstein_distance

    photo = texture()
    render = photo * (1 + 0.3 * np.random.default_rng(3).standard_normal(photo.shape)) + 0.01
    usable = holed(photo)
    mean = luminance(photo)[usable].mean()
    expected = wasserstein_distance(luminance(photo)[usable] / mean, luminance(render)[usable] / mean)
    assert histogram_distance(photo, render, usable) == pytest.approx(expected, rel=1e-9)


def test_the_lowpass_is_a_normalised_convolution_over_the_usable_pixels():
    flat = np.full((48, 64, 3), 0.3)
    usable = holed(flat)
    # A constant stays constant up to the mask's edges: unusable pixels do not darken their neighbours.
    np.testing.assert_allclose(yarn_scale_lowpass(flat, usable, scale_px=5)[usable], 0.3, rtol=1e-12)
    # One yarn period, the Gaussian's standard deviation, is averaged away (exp(-2 pi^2) of it is left).
    x = np.arange(96)
    wave = np.tile(np.sin(2 * np.pi * x / 8), (72, 1))
    assert np.abs(yarn_scale_lowpass(wave, np.ones((72, 96), bool), scale_px=8)[20:50, 40:60]).max() < 1e-5


def test_the_spectrum_is_a_periodogram_of_the_contrast_averaged_over_rings():
    photo = texture()
    usable = everywhere(photo)
    radius, power = contrast_periodogram(photo, usable)
    # Parseval: the power sums (over the window's pixels) to the Hann-windowed contrast's mean square.
    lum = luminance(photo)
    hann = np.outer(np.hanning(72), np.hanning(96))
    contrast = (lum / lum.mean() - 1) * hann
    assert power.sum() / power.size == pytest.approx(np.sum(contrast**2) / np.sum(hann**2), rel=1e-9)
    # Rings of one FFT sample's width, k / N, up to the Nyquist; each the mean of its samples.
    frequencies, rings = radial_power_spectrum(photo, usable)
    assert frequencies[0] == 0 and frequencies[-1] == pytest.approx(0.5) and len(frequencies) == 37
    ring = np.rint(radius * 72).astype(int)
    assert rings[10] == pytest.approx(power[ring == 10].mean(), rel=1e-12)
    edges = spectrum_bands(8, 72)
    assert edges[0] == pytest.approx(1 / 16) and edges[-1] == pytest.approx(0.5) and len(edges) == 7  # 3 octaves
    # No band above a yarn of about a pixel: nothing to compare.
    assert spectrum_bands(1.1, 72) is None and math.isnan(spectrum_distance(photo, photo, usable, scale_px=1.1))
    # A render with no texture at all is far off, not infinite.
    flat = np.broadcast_to(photo[usable].mean(axis=0), photo.shape)
    assert 5 < spectrum_distance(photo, flat, usable, scale_px=8) < 20


def test_the_mask_is_respected():
    photo = texture()
    render = np.roll(photo, 3, axis=1) * 0.9
    usable = holed(photo)
    wrong = render.copy()
    wrong[~usable] = 50.0  # however wrong the unusable pixels are, they do not count
    for metric in (histogram_distance, lambda *a: yarn_scale_error(*a, scale_px=6),
                   lambda *a: spectrum_distance(*a, scale_px=6)):  # fmt: skip
        assert metric(photo, wrong, usable) == metric(photo, render, usable)
    photo_wrong = photo.copy()
    photo_wrong[~usable] = 0.0
    assert histogram_distance(photo_wrong, render, usable) == histogram_distance(photo, render, usable)


def test_bad_input_is_refused():
    photo = texture()
    usable = everywhere(photo)
    with pytest.raises(MetricInputError, match="differ in size"):
        histogram_distance(photo, photo[:, :-1], usable[:, :-1])
    nan = photo.copy()
    nan[0, 0, 0] = np.nan
    with pytest.raises(MetricInputError, match="non-finite"):
        spectrum_distance(photo, nan, usable, scale_px=8)
    with pytest.raises(MetricInputError, match="no usable pixel"):
        yarn_scale_error(photo, photo, np.zeros_like(usable), scale_px=8)
    with pytest.raises(MetricInputError, match="usable mask"):
        histogram_distance(photo, photo, usable[:-1])
    with pytest.raises(MetricInputError, match="H x W x 3"):
        histogram_distance(photo[..., 0], photo[..., 0], usable)
    for scale in (0, -1.0, math.nan, math.inf, "wide"):
        with pytest.raises(MetricInputError, match="yarn scale"):
            yarn_scale_error(photo, photo, usable, scale_px=scale)
        with pytest.raises(MetricInputError, match="yarn scale"):
            compare_images(photo, photo, usable, yarn_scale_px=scale)
    with pytest.raises(MetricInputError, match="mean luminance"):
        histogram_distance(np.zeros_like(photo), photo, usable)


def test_compare_images_computes_them_with_a_yarn_scale():
    photo = texture()
    usable = holed(photo)
    render = 0.9 * np.roll(photo, 2, axis=0)
    metrics, _ = compare_images(photo, render, usable, yarn_scale_px=8)
    assert metrics.yarn_scale_px == 8.0
    assert metrics.yarn_scale_error == yarn_scale_error(photo, render, usable, scale_px=8)
    assert metrics.histogram_distance == histogram_distance(photo, render, usable)
    assert metrics.spectrum_distance == spectrum_distance(photo, render, usable, scale_px=8)
    direction = weave_direction(photo, usable, scale_px=8)
    assert metrics.weave_direction_deg == direction  # the photograph's; both periods along it
    assert metrics.photo_period_px == weave_period(photo, usable, scale_px=8)
    render_period = weave_period(render, usable, scale_px=8, direction_deg=direction)
    assert metrics.render_period_px == render_period == metrics.photo_period_px  # the same texture, shifted
    plain, _ = compare_images(photo, render, usable)
    assert plain.yarn_scale_px is None and plain.yarn_scale_error is None and plain.spectrum_distance is None
    assert plain.histogram_distance == metrics.histogram_distance
    # A black photograph has nothing to normalise by: the texture metrics are NaN (stored as missing).
    black, _ = compare_images(np.zeros_like(photo), render, usable, yarn_scale_px=8)
    assert all(math.isnan(v) for v in (black.yarn_scale_error, black.histogram_distance, black.spectrum_distance,
                                       black.photo_period_px, black.weave_direction_deg))  # fmt: skip


def noisy_render(truth: np.ndarray, sigma: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(render, noise image) as `render` makes them: the mean of two independent halves of Monte Carlo noise
    with relative standard deviation `sigma` per pixel (so it grows with the radiance, as a render's does), and
    half their difference."""
    rng = np.random.default_rng(seed)
    first, second = (sigma * math.sqrt(2) * truth * rng.standard_normal(truth.shape[:2])[..., None] for _ in range(2))
    return truth + 0.5 * (first + second), 0.5 * (first - second)


def test_the_noise_power_is_flat_and_what_the_noise_adds_to_each_band():
    """Averaged over noise draws, the periodogram of a flat render with pixel-independent noise (stronger on one
    side of the image) is the same in every band, and `noise_power` of each draw's noise image says how much:
    the Parseval sum, checked against the periodogram of the noise itself."""
    flat = np.full((48, 64, 3), 0.1) * TINT
    usable = holed(flat)
    sigma = 0.4 * np.linspace(0.5, 1.5, 64)[None, :, None]  # heteroscedastic: the noise grows across the image
    edges = spectrum_bands(4, 44)
    bands, levels = [], []
    for seed in range(24):
        rng = np.random.default_rng(seed)
        first, second = (math.sqrt(2) * sigma * flat * rng.standard_normal((48, 64, 1)) for _ in range(2))
        render, noise = flat + 0.5 * (first + second), 0.5 * (first - second)
        bands.append(radial_power_spectrum(render, usable, edges=edges)[1])
        levels.append(noise_power(render, noise, usable))
    mean_bands, level = np.mean(bands, axis=0), float(np.mean(levels))
    print("bands over the noise power", np.round(mean_bands / level, 3), "its spread", np.std(levels) / level)
    assert np.allclose(mean_bands, level, rtol=0.1)  # measured within 5 %
    assert np.std(levels) / level < 0.1  # one number from every pixel: measured 0.06 draw to draw
    assert noise_power(flat, np.zeros_like(flat), usable) == 0.0
    assert noise_power(np.zeros_like(flat), flat, usable) == 0.0  # a black render: no contrast, no noise power


@pytest.mark.parametrize("sigma", [0.3, 0.6])
def test_a_noisy_render_of_the_right_texture_scores_as_it_once_its_noise_is_taken_out(sigma):
    """The demo's renders carry 0.3-2 of their mean as noise per pixel. Without its noise image such a render
    of the photograph's own texture scores as badly contrasted (measured 0.84 at 0.3, 1.20 at 0.6); with it,
    0.07 and 0.13 (four draws; the noise-free render scores 0.001). A zero noise image changes nothing."""
    photo = texture()
    usable = everywhere(photo)
    truth = np.roll(photo, (5, 7), axis=(0, 1))
    assert spectrum_distance(photo, truth, usable, scale_px=8) < 0.01
    for seed in range(4):
        render, noise = noisy_render(truth, sigma, seed)
        assert spectrum_distance(photo, render, usable, scale_px=8) > 0.7
        assert spectrum_distance(photo, render, usable, scale_px=8, render_noise=noise) < 0.25
        assert spectrum_distance(photo, render, usable, scale_px=8, render_noise=np.zeros_like(noise)) == \
            spectrum_distance(photo, render, usable, scale_px=8)  # fmt: skip


def test_taking_the_noise_out_keeps_the_ranking_that_the_noise_breaks():
    """At 0.6 of the mean per pixel, a render with half the photograph's contrast scored better (1.15) than a
    render of its own texture (1.20) before the noise was taken out. Taken out, the right texture scores 0.13
    and one with twice the contrast 0.71 (noise-free: 0.72), and the one with half the contrast has no band
    left: its texture is under the noise everywhere, so the distance is missing instead of wrong. At 0.3 all
    three are scored: 0.07, 0.71 and 0.77 (noise-free 0.001, 0.72, 0.71)."""
    photo = texture()
    usable = everywhere(photo)
    candidates = {"right": np.roll(photo, (5, 7), axis=(0, 1)), "twice the contrast": texture(contrast=0.6),
                  "half the contrast": texture(contrast=0.15)}  # fmt: skip

    def scores(sigma, **noise_out):
        out = {}
        for name, truth in candidates.items():
            draws = [noisy_render(truth, sigma, seed) for seed in range(4)]
            out[name] = np.mean([spectrum_distance(photo, r, usable, scale_px=8,
                                                   **({"render_noise": n} if noise_out else {})) for r, n in draws])
        return out  # fmt: skip

    plain, taken_out, less_noise = scores(0.6), scores(0.6, noise_out=True), scores(0.3, noise_out=True)
    print("plain", plain, "\nnoise taken out", taken_out, "\nat 0.3", less_noise)
    assert plain["half the contrast"] < plain["right"]  # the noise's ranking: wrong
    assert 3 * taken_out["right"] < taken_out["twice the contrast"]
    assert math.isnan(taken_out["half the contrast"])
    assert 0.6 < taken_out["twice the contrast"] < 0.85  # unbiased: the noise-free render's 0.72
    assert 5 * less_noise["right"] < min(less_noise["twice the contrast"], less_noise["half the contrast"])
    render, noise = noisy_render(candidates["right"], 3.0, seed=0)  # nothing but noise in every band
    assert math.isnan(spectrum_distance(photo, render, usable, scale_px=8, render_noise=noise))


def test_compare_images_takes_a_noise_image_out_of_the_spectrum_when_given_one():
    photo = texture()
    usable = holed(photo)
    render, noise = noisy_render(np.roll(photo, 2, axis=0), 0.5, seed=3)
    metrics, _ = compare_images(photo, render, usable, yarn_scale_px=8, render_noise=noise)
    assert metrics.spectrum_noise_removed
    assert metrics.spectrum_distance == spectrum_distance(photo, render, usable, scale_px=8, render_noise=noise)
    assert metrics.yarn_scale_error == yarn_scale_error(photo, render, usable, scale_px=8)  # the others: as before
    plain, _ = compare_images(photo, render, usable, yarn_scale_px=8)
    assert not plain.spectrum_noise_removed and plain.spectrum_distance > 2 * metrics.spectrum_distance
    with pytest.raises(MetricInputError, match="noise image"):
        compare_images(photo, render, usable, yarn_scale_px=8, render_noise=noise[:10])


def test_the_stage_derives_the_yarn_scale_from_the_weave_and_the_camera():
    from configuration import Camera, Configuration, Light, SamplePlacement, Spectrum
    from swatchlab.sessions.comparison import (
        FALLBACK_YARN_SPACING_M,
        _material_presets,
        yarn_spacing_m,
    )

    assert yarn_spacing_m("silk") == pytest.approx(0.12e-3) and yarn_spacing_m("fleece") == pytest.approx(0.6e-3)
    assert yarn_spacing_m(None) == FALLBACK_YARN_SPACING_M == 0.3e-3  # traced or scanned, no preset named
    # 0.5 m from the sample's centre, 2 tan(5 deg) of it across 100 pixels: 0.875 mm a pixel.
    camera = Camera((0.0, -0.3, 0.4), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 10.0)
    configuration = Configuration(camera, Light((0.0, 0.0, 1.0), Spectrum("d65"), 1.0), SamplePlacement((0.05, 0.05)))
    assert configuration.pixel_footprint_m(100) == pytest.approx(0.5 * 2 * math.tan(math.radians(5)) / 100)
    assert configuration.yarn_period_px(1000, 0.3e-3) == pytest.approx(0.3e-3 / 8.7489e-5, rel=1e-4)
    manifest = '[materials.a]\npreset = "silk"\n[materials.b]\ngeometry = "b.txt"\n'
    assert _material_presets(manifest) == {"a": "silk", "b": None}


# -- the ranking that matters --------------------------------------------------------------------------------------

PIXEL_METRICS = ("rmse", "relative_mse", "ssim", "flip")
TEXTURE_METRICS = ("yarn_scale_error", "histogram_distance", "spectrum_distance", "delta_e_mean_colour")


def wrong_model(truth: dict) -> dict:
    """Albedos halved, lobe widths doubled, clamped to the fiber parameters' domain."""
    from configuration import FIBER_PARAMETER_DOMAIN

    def clamp(name, value):
        low, high, _ = FIBER_PARAMETER_DOMAIN[name]
        return min(max(value, low), high)

    return {name: tuple(clamp(name, 0.5 * c) for c in value) if isinstance(value, tuple) else clamp(name, 2 * value)
            for name, value in truth.items()}  # fmt: skip


def separation(name: str, truth: float, wrong: float) -> float:
    """How many times worse the wrong model scores (SSIM by its dissimilarity, 1 - SSIM)."""
    if name == "ssim":
        return (1 - wrong) / (1 - truth)
    return wrong / truth


@pytest.mark.slow  # three renders, about 10 s on 2 cores
def test_the_truth_on_another_placement_of_its_fibers_beats_a_wrong_model():
    """A "photograph": the fiber model with known parameters on the cotton weave, geometry seed 1. The truth at
    geometry seed 2 (its fibers elsewhere in the yarns: the best any procedural model can do) against a wrong model
    at seed 2, lit at a grazing angle. Each new metric (and the mean colour's ΔE00) must rank them clearly; the
    pixel metrics compare two placements of fibers, and separate them far less, or the wrong way round."""
    from configuration.sample_region import sample_region_mask
    from fit.synthetic_targets import KNOWN_PARAMETERS, apparatus_configuration
    from render_backend.render import render
    from render_backend.settings import RenderSettings
    from swatchlab.sessions.comparison import yarn_spacing_m

    resolution = (96, 72)
    configuration = apparatus_configuration(60, 90, 20, fov_deg=3.0)
    scale = configuration.yarn_period_px(resolution[0], yarn_spacing_m("cotton"))
    assert 6 < scale < 8  # 0.3 mm yarns, 44 um pixels
    usable = sample_region_mask(configuration, resolution)
    truth, wrong = dict(KNOWN_PARAMETERS), wrong_model(KNOWN_PARAMETERS)

    def image(parameters, geometry_seed, seed):
        settings = RenderSettings("preview", spp=64, seed=seed, geometry_seed=geometry_seed)
        result = render(configuration, "fiber", parameters, settings, resolution=resolution, fabric="cotton")
        return result.image.astype(np.float64)

    photo = image(truth, 1, 11)
    scores = {name: compare_images(photo, image(parameters, 2, seed), usable, yarn_scale_px=scale)[0]
              for name, parameters, seed in (("truth", truth, 12), ("wrong", wrong, 13))}  # fmt: skip
    ratios = {}
    print(f"\nyarn scale {scale:.2f} px; metric: truth at another seed, wrong model (x worse)")
    for name in PIXEL_METRICS + TEXTURE_METRICS:
        a, b = getattr(scores["truth"], name), getattr(scores["wrong"], name)
        ratios[name] = separation(name, a, b)
        print(f"  {name:20s} {a:8.4f} {b:8.4f}  (x{ratios[name]:.2f})")
    for name in TEXTURE_METRICS:
        assert ratios[name] > 2.0, (name, ratios[name])
    assert max(ratios[name] for name in PIXEL_METRICS) < min(ratios[name] for name in TEXTURE_METRICS)


@pytest.mark.parametrize("period", [5, 8, 12])
def test_the_weave_period_is_the_spectrum_peak_wherever_the_yarns_lie(period):
    photo = weave(period, seed=1)
    usable = everywhere(photo)
    # the rings are 1 / 72 cycles per pixel wide: the period to within its ring
    ring = 1.0 / 72
    for image in (photo, np.roll(weave(period, seed=2), 3, axis=1)):
        found = weave_period(image, usable, scale_px=period)
        assert abs(1 / found - 1 / period) <= ring / 2 + 1e-12, found
    assert weave_period(photo, holed(photo), scale_px=period) == pytest.approx(period, rel=0.25)


def test_the_weave_period_keeps_through_a_renders_noise_and_is_missing_without_texture():
    """White noise adds the same power to every ring: a render of the weave with noise 1.0 of its mean per pixel
    (more than the demo's refined renders) peaks where the weave does; a flat image has no period, nor a
    window too small to hold the band from two yarns to the Nyquist."""
    photo = weave(8, seed=1)
    usable = everywhere(photo)
    render, _ = noisy_render(np.roll(photo, 5, axis=0), 1.0, seed=4)
    assert weave_period(render, usable, scale_px=8) == weave_period(photo, usable, scale_px=8)
    assert math.isnan(weave_period(np.full((72, 96, 3), 0.2), usable, scale_px=8))
    assert math.isnan(weave_period(photo[:3, :3], everywhere(photo[:3, :3]), scale_px=8))
    assert math.isnan(weave_period(photo, np.zeros(photo.shape[:2], bool), scale_px=8))
    assert math.isnan(weave_period(photo, usable, scale_px=1.05))  # a yarn of a pixel: no band above it
    with pytest.raises(MetricInputError, match="yarn scale"):
        weave_period(photo, usable, scale_px=0)


def lattice(period: float, *, yarns: float, crossings: float, angle_deg: float = 0.0, offset=(0.0, 0.0), seed: int,
            shape=(72, 96)) -> np.ndarray:  # fmt: skip
    """A plain weave of `period` pixels turned by `angle_deg`: its yarns' contrast across them (`yarns`: a
    line spectrum at 1 / period on both yarn axes) and its crossings' (`crossings`: a checkerboard of two yarns,
    one on top where the other is below: lines on the diagonals, at 1 / (period sqrt 2)), offset by `offset`
    pixels, with a little pixel noise."""
    y, x = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float64)
    x, y = x - offset[1], y - offset[0]
    a = math.radians(angle_deg)
    u, v = x * math.cos(a) + y * math.sin(a), y * math.cos(a) - x * math.sin(a)
    k = np.pi / period
    lum = 1 + yarns * (np.cos(2 * k * u) + np.cos(2 * k * v)) / 2 + crossings * np.cos(k * u) * np.cos(k * v)
    noise = 0.01 * np.random.default_rng(seed).random(shape)
    return (0.1 * lum + noise)[..., None] * TINT


def test_a_render_that_shades_the_crossings_shows_the_photographs_period_along_its_direction():
    """The demo's case (23 Dec): its photographs peak across their yarns, the volume models' renders at their
    crossings, on the diagonal. Over all directions the render's strongest ring is the crossings' (period
    sqrt 2 times the yarns'), 41 % off; along the photograph's direction the render has its period."""
    photo = lattice(8, yarns=0.5, crossings=0.1, seed=1)
    render = lattice(8, yarns=0.15, crossings=0.6, offset=(3, 5), seed=2)  # its yarns elsewhere, as a render's are
    usable = holed(photo)
    ring = 1 / 72
    over_all, _ = spectrum_peak(render, usable, low_frequency=1 / 16, local_maximum=True)
    assert abs(1 / over_all - 1 / (8 * math.sqrt(2))) <= ring / 2 + 1e-12  # what the radial average calls it
    direction = weave_direction(photo, usable, scale_px=8)
    assert min(direction, 180 - direction) < 1e-9 or abs(direction - 90) < 1e-9  # across one of the yarn axes
    assert weave_period(photo, usable, scale_px=8) == pytest.approx(8.0)
    assert weave_period(render, usable, scale_px=8, direction_deg=direction) == pytest.approx(8.0)
    # Its own strongest direction is a diagonal, and there the crossings' period.
    assert weave_direction(render, usable, scale_px=8) == pytest.approx(45.0, abs=6) or \
        weave_direction(render, usable, scale_px=8) == pytest.approx(135.0, abs=6)  # fmt: skip


@pytest.mark.parametrize("angle", [0.0, 30.0, 90.0, 140.0])
def test_the_weave_direction_is_across_the_yarns_however_the_sample_is_turned(angle):
    """One yarn axis stronger than the other: the direction is across it, within the spectrum's sampling (an
    FFT sample at the yarn frequency, 1 / 8, spans 7 degrees on a 72-pixel window), and the period along it
    is the yarns' to within a ring."""
    y, x = np.mgrid[0:72, 0:96].astype(np.float64)
    a = math.radians(angle)
    u = x * math.cos(a) + y * math.sin(a)
    photo = (0.1 * (1 + 0.4 * np.cos(2 * np.pi * u / 8)) + 0.1 * lattice(8, yarns=0.1, crossings=0.0,
                                                                       angle_deg=angle, seed=3)[..., 1])[..., None] * TINT  # fmt: skip
    usable = everywhere(photo)
    direction = weave_direction(photo, usable, scale_px=8)
    assert min(abs(direction - angle), 180 - abs(direction - angle)) <= 4.0, direction
    assert abs(1 / weave_period(photo, usable, scale_px=8) - 1 / 8) <= 1 / 144 + 1e-12
    # The same weave turned 45 degrees against it has no peak at the yarns' period in the photograph's direction.
    turned = 0.1 * (1 + 0.4 * np.cos(2 * np.pi * (x * math.cos(a + np.pi / 4) + y * math.sin(a + np.pi / 4)) / 8))
    found = weave_period(turned[..., None] * TINT, usable, scale_px=8, direction_deg=direction)
    assert not (math.isfinite(found) and abs(found / 8 - 1) <= 0.2), found


def test_the_directional_spectrum_averages_the_periodogram_near_its_line():
    """Along 0 degrees: the periodogram's samples within one FFT sample (1 / N) of the horizontal frequency axis,
    by ring; a direction and its opposite are one (the spectrum of a real image is symmetric)."""
    from compare.texture import directional_power_spectrum

    photo = texture()
    usable = everywhere(photo)
    _, power = contrast_periodogram(photo, usable)
    fy, fx = np.meshgrid(np.fft.fftfreq(72), np.fft.fftfreq(96), indexing="ij")
    frequencies, along = directional_power_spectrum(photo, usable, direction_deg=0.0)
    assert len(frequencies) == 37 and frequencies[-1] == pytest.approx(0.5)
    near = (np.abs(fy) <= 1 / 72 + 1e-12) & (np.rint(np.abs(fx) * 72) == 10)
    assert along[10] == pytest.approx(power[near].mean(), rel=1e-12)
    np.testing.assert_allclose(directional_power_spectrum(photo, usable, direction_deg=180.0)[1], along, rtol=1e-12)
    assert math.isnan(weave_direction(np.full((72, 96, 3), 0.2), usable, scale_px=8))
