"""compare: metrics against closed forms and their own definitions, extremes, input validation, alignment."""

import itertools
import math

import numpy as np
import pytest

from compare import MetricInputError, compare_images, error_images, phase_correlation_shift, shifted
from compare.metrics import RELATIVE_EPSILON, delta_e_mean_colour, flip_map


def photo(height=48, width=64, seed=0) -> np.ndarray:
    """A textured linear image with a highlight, values about 0.01 .. 0.3."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:height, 0:width]
    base = 0.05 + 0.03 * np.sin(x / 3.0) * np.cos(y / 4.0)
    highlight = 0.25 * np.exp(-((x - 40) ** 2 + (y - 20) ** 2) / 40.0)
    image = (base + highlight)[..., None] * np.array([1.0, 0.8, 0.6])
    return image * (1 + 0.02 * rng.standard_normal(image.shape))


def test_identical_images_are_perfect():
    p = photo()
    usable = np.ones(p.shape[:2], bool)
    metrics, flip = compare_images(p, p, usable)
    assert metrics.rmse == 0 and metrics.relative_mse == 0 and metrics.flip == 0
    assert metrics.ssim == pytest.approx(1.0, abs=1e-12)
    assert metrics.delta_e_mean_colour == pytest.approx(0.0, abs=1e-9)
    assert metrics.pixels == p.shape[0] * p.shape[1] and (flip == 0).all()


def test_rmse_and_relative_mse_follow_their_definitions_on_the_usable_pixels():
    p = photo()
    r = p * 1.1 + 0.002
    usable = np.ones(p.shape[:2], bool)
    usable[:, :16] = False
    metrics, _ = compare_images(p, r, usable)
    d = (r - p)[usable]
    assert metrics.rmse == pytest.approx(math.sqrt(np.mean(d**2)), rel=1e-12)
    floor = RELATIVE_EPSILON * p[usable].mean() ** 2
    assert metrics.relative_mse == pytest.approx(np.mean(d**2 / (p[usable] ** 2 + floor)), rel=1e-12)
    assert metrics.relative_epsilon == RELATIVE_EPSILON and metrics.pixels == usable.sum()
    # Masked-out pixels do not count, however wrong they are.
    wrong = r.copy()
    wrong[:, :16] = 100.0
    again, _ = compare_images(p, wrong, usable)
    assert again == metrics


def test_worse_renders_score_worse_on_every_metric():
    p = photo()
    usable = np.ones(p.shape[:2], bool)
    rng = np.random.default_rng(5)
    scores = []
    for noise in (0.01, 0.05, 0.2):
        r = p * (1 + noise * rng.standard_normal(p.shape)) * (1 + noise)
        scores.append(compare_images(p, r, usable)[0])
    for a, b in itertools.pairwise(scores):
        assert a.rmse < b.rmse and a.relative_mse < b.relative_mse
        assert a.ssim > b.ssim and a.flip < b.flip and a.delta_e_mean_colour < b.delta_e_mean_colour


def test_delta_e_of_the_mean_colour_sees_hue_more_than_the_textile_weighted_lightness():
    p = photo()
    usable = np.ones(p.shape[:2], bool)
    brighter = delta_e_mean_colour(p, p * 1.2, usable)
    bluer = delta_e_mean_colour(p, p * np.array([0.9, 1.0, 1.25]), usable)
    assert 0 < brighter < bluer
    # kL = 2: a pure lightness change costs half of what CIEDE2000's default weighting says.
    import colour

    from compare.metrics import rec709_to_lab

    scale = 0.5 / (np.array([0.2126729, 0.7151522, 0.0721750]) @ p.mean(axis=(0, 1)))
    a, b = rec709_to_lab(p.mean(axis=(0, 1)) * scale), rec709_to_lab(1.2 * p.mean(axis=(0, 1)) * scale)
    assert brighter == pytest.approx(colour.delta_E(a, b, method="CIE 2000", textiles=True), rel=1e-9)
    assert brighter < colour.delta_E(a, b, method="CIE 2000")


def test_extremes_black_photo_tiny_images_and_bad_input():
    black = np.zeros((16, 16, 3))
    usable = np.ones((16, 16), bool)
    metrics, _ = compare_images(black, black, usable)
    assert metrics.rmse == 0 and metrics.relative_mse == 0 and math.isfinite(metrics.ssim)
    assert math.isfinite(compare_images(black, black + 0.01, usable)[0].relative_mse)
    # A calibrated photo may dip below zero (noise under black): FLIP gets it clipped, nothing fails.
    negative = photo(16, 16) - 0.06
    assert math.isfinite(flip_map(negative, photo(16, 16)).mean())
    with pytest.raises(MetricInputError, match="non-finite"):
        compare_images(np.full((16, 16, 3), np.nan), black, usable)
    with pytest.raises(MetricInputError, match="differ in size"):
        compare_images(black, np.zeros((8, 16, 3)), usable)
    with pytest.raises(MetricInputError, match="no usable pixel"):
        compare_images(black, black, np.zeros((16, 16), bool))
    with pytest.raises(MetricInputError, match="H x W x 3"):
        compare_images(np.zeros((16, 16)), np.zeros((16, 16)), usable)
    with pytest.raises(MetricInputError, match="at least 7 x 7"):
        compare_images(np.zeros((4, 4, 3)), np.zeros((4, 4, 3)), np.ones((4, 4), bool))


def test_error_images_are_zero_outside_the_usable_pixels_and_signed_in_false_colour():
    p = photo()
    usable = np.ones(p.shape[:2], bool)
    usable[:8] = False
    r = p.copy()
    r[:, 32:] *= 1.3  # right half brighter
    metrics, flip = compare_images(p, r, usable)
    images = error_images(p, r, usable, flip, epsilon=metrics.relative_epsilon)
    assert set(images) == {"relative", "false_colour", "flip"}
    for image in images.values():
        assert image.dtype == np.float32 and image.shape == p.shape and (image[:8] == 0).all()
    np.testing.assert_allclose(images["relative"][8:, :32], 0, atol=1e-7)
    assert images["relative"][8:, 32:].mean() == pytest.approx(0.3, rel=0.05)
    colour = images["false_colour"]
    assert colour[20, 50, 0] > colour[20, 50, 2]  # brighter: red
    np.testing.assert_allclose(colour[20, 10, 0], colour[20, 10, 2], atol=0.05)  # equal: the map's neutral middle


def test_phase_correlation_recovers_a_known_sub_pixel_shift():
    p = photo(64, 64)
    for shift in ((1.3, -2.0), (0.0, 0.5), (-3.2, 2.7)):
        moved = shifted(p, shift)
        dy, dx = phase_correlation_shift(p, moved)
        assert dy == pytest.approx(-shift[0], abs=0.25) and dx == pytest.approx(-shift[1], abs=0.25)


def test_flip_never_exits_the_process_on_black_or_nearly_black_images():
    """flip-evaluator calls sys.exit on an empty exposure range; these all once killed the test process."""
    for reference, test in (
        (np.zeros((16, 16, 3)), np.zeros((16, 16, 3))),
        (np.zeros((16, 16, 3)), np.full((16, 16, 3), 0.01)),
        (np.full((16, 16, 3), 1e-30), np.full((16, 16, 3), 1e-30)),
    ):
        error = flip_map(reference, test)
        assert error.shape == (16, 16) and np.isfinite(error).all()
    # Scaling both images together leaves the map as it was.
    p, r = photo(16, 16), photo(16, 16, seed=1) * 1.2
    np.testing.assert_allclose(flip_map(p, r), flip_map(1000 * p, 1000 * r), atol=2e-3)
