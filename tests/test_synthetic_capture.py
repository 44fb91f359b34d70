"""The demo's camera (`ingest.synthetic_capture.CameraModel`) against closed forms: the optics keep flux and
attenuate a sinusoid by their analytic MTF, the raw values' variance is shot + read noise at every ISO, the bit
depth quantises and clips."""

import math

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from ingest.synthetic_capture import (
    AIRY_GAUSSIAN_SIGMA_PER_LAMBDA_N,
    CameraModel,
    LensModel,
    SensorModel,
    exposure_factor,
)

PITCH = 4.78e-6
NO_LENS = LensModel(wavelength_m=0.0, defocus_px=0.0, olpf_split_px=0.0)


def _f_number_for_sigma(sigma_px: float, lens: LensModel) -> float:
    return sigma_px * PITCH / (AIRY_GAUSSIAN_SIGMA_PER_LAMBDA_N * lens.wavelength_m)


@pytest.mark.parametrize("lens", [LensModel(), LensModel(defocus_px=3.0, olpf_split_px=1.5), NO_LENS])
@pytest.mark.parametrize("f_number", [1.4, 8.0, 32.0])
def test_the_optics_keep_the_total_flux(lens, f_number):
    image = np.random.default_rng(1).gamma(2.0, size=(24, 38, 3))
    image[3:7, 5:9] = 40.0  # a bright spot near a corner: what the mirror extension must not lose
    blurred = lens.apply(image, f_number, PITCH)
    assert blurred.shape == image.shape
    np.testing.assert_allclose(blurred.sum(axis=(0, 1)), image.sum(axis=(0, 1)), rtol=1e-12)


def test_the_lens_is_the_gaussian_of_the_airy_core_at_its_f_number():
    """Diffraction alone is a Gaussian of 0.42 lambda N; scipy's sampled Gaussian (mirror boundary) is the
    independent computation, at a width where sampling a Gaussian is exact to ~1e-8."""
    lens = LensModel(defocus_px=0.0, olpf_split_px=0.0)
    image = np.random.default_rng(2).random((40, 50))
    f_number = _f_number_for_sigma(2.0, lens)
    assert lens.diffraction_sigma_px(f_number, PITCH) == pytest.approx(2.0)
    expected = gaussian_filter(image, 2.0, mode="reflect", truncate=8.0)
    np.testing.assert_allclose(lens.apply(image, f_number, PITCH), expected, atol=1e-7)
    # f/8 at 550 nm on 4.78 um photosites: about 0.39 photosites
    assert LensModel().diffraction_sigma_px(8.0, PITCH) == pytest.approx(0.42 * 0.55 * 8 / 4.78, rel=1e-9)


def test_the_olpf_is_four_spots():
    """A split of 2 photosites puts the four spots on photosites (+-1 in x and y): the filter is then the mean
    of the four diagonal neighbours of the mirror-extended image, computed here directly."""
    lens = LensModel(wavelength_m=0.0, defocus_px=0.0, olpf_split_px=2.0)
    image = np.random.default_rng(3).random((16, 22))
    padded = np.pad(image, 1, mode="symmetric")
    expected = 0.25 * (padded[:-2, :-2] + padded[:-2, 2:] + padded[2:, :-2] + padded[2:, 2:])
    np.testing.assert_allclose(lens.apply(image, 8.0, PITCH), expected, atol=1e-12)


def _amplitude(row: np.ndarray, frequency: float) -> float:
    x = np.arange(len(row)) + 0.5
    return 2 * float(np.mean((row - row.mean()) * np.cos(2 * math.pi * frequency * x)))


@pytest.mark.parametrize("k", [40, 45, 60])  # 0.31, 0.35, 0.47 cycles per photosite
def test_a_sinusoid_above_the_colour_nyquist_is_attenuated_by_the_analytic_mtf(k):
    """Above 0.25 cycles per photosite the Bayer mosaic's red and blue alias; the OLPF (split 1 photosite)
    attenuates by |cos(pi f)|, the lens on top by its Gaussian and its defocus disk's 2 J1(x) / x."""
    from scipy.special import j1

    width = 64
    frequency = k / (2 * width)
    x = np.arange(width) + 0.5
    image = np.tile(1.0 + 0.5 * np.cos(2 * math.pi * frequency * x), (8, 1))
    olpf = LensModel(wavelength_m=0.0, defocus_px=0.0, olpf_split_px=1.0)
    assert _amplitude(olpf.apply(image, 8.0, PITCH)[4], frequency) == pytest.approx(
        0.5 * math.cos(math.pi * frequency), abs=1e-12
    )
    lens = LensModel(defocus_px=1.0)
    sigma = lens.diffraction_sigma_px(11.0, PITCH)
    disk_arg = math.pi * 1.0 * frequency
    expected = 0.5 * math.cos(math.pi * frequency) * math.exp(-2 * (math.pi * sigma * frequency) ** 2)
    expected *= 2 * j1(disk_arg) / disk_arg
    assert _amplitude(lens.apply(image, 11.0, PITCH)[4], frequency) == pytest.approx(expected, abs=1e-12)
    assert abs(expected) < 0.5 * math.cos(math.pi * frequency)  # the lens blurs further


def _flat_capture(camera: CameraModel, value: float, iso: float, *, size: int = 400, seed: int = 0):
    scene = np.full((size, size, 3), value)
    mosaic = camera.capture(scene, iso=iso, exposure_s=camera.reference_exposure_s,
                            f_number=camera.reference_f_number, rng=np.random.default_rng(seed))  # fmt: skip
    black = np.tile(np.asarray(camera.sensor.black_levels, dtype=np.float64).reshape(2, 2), (size // 2, size // 2))
    return mosaic.astype(np.float64) - black


@pytest.mark.parametrize("iso", [50, 400, 3200, 25600])
@pytest.mark.parametrize("share", [0.0, 0.02, 0.3, 0.8])  # of the signal that saturates at this ISO
def test_flat_field_variance_is_shot_plus_read_noise(iso, share):
    """Mean and variance of a flat field's raw values against the closed form, written out here:
    mean S / g, variance S / g^2 + (read_e / g)^2 + adc^2 + 1/12, g = full well / raw range x base ISO / ISO."""
    camera = CameraModel()
    sensor = camera.sensor
    gain = sensor.full_well_e / (sensor.white_level - max(sensor.black_levels)) * sensor.base_iso / iso
    saturating_e = min(sensor.full_well_e, gain * (sensor.white_level - max(sensor.black_levels)))
    electrons = share * saturating_e
    value = electrons / (camera.unit_fill * sensor.full_well_e)
    raw = _flat_capture(camera, value, iso)
    variance = electrons / gain**2 + (sensor.read_noise_e / gain) ** 2 + sensor.adc_noise_dn**2 + 1 / 12
    if share == 0.0 and iso == 25600:
        # 260 DN of read noise about a black of ~512: the raw values are a normal censored at 0 (about 2.5 %
        # of them read 0). Its moments in closed form, about the mean black level.
        from scipy.stats import norm

        sigma, floor = math.sqrt(variance), -float(np.mean(sensor.black_levels))
        alpha, above = floor / sigma, norm.sf(floor / sigma)
        mean = floor * norm.cdf(alpha) + sigma * norm.pdf(alpha)
        second = floor**2 * norm.cdf(alpha) + sigma**2 * above + sigma * floor * norm.pdf(alpha)
        assert 0.01 < float(np.mean(raw <= floor + 2)) < 0.04
        assert raw.mean() == pytest.approx(mean, abs=3.0)
        assert raw.var() == pytest.approx(second - mean**2, rel=0.03)
        return
    assert raw.mean() == pytest.approx(electrons / gain, abs=4 * math.sqrt(variance / raw.size) + 1e-9)
    assert raw.var() == pytest.approx(variance, rel=0.03)
    assert sensor.noise_variance_dn2(electrons, iso) == pytest.approx(variance, rel=1e-12)


def test_base_iso_noise_is_a_real_cameras():
    """A mid-grey at base ISO (a fifth of the full well) has about 1 % noise per photosite, as a lab's camera."""
    raw = _flat_capture(CameraModel(), 0.25, 100)
    assert 0.005 < raw.std() / raw.mean() < 0.015


def test_exposure_and_iso_scale_the_raw_values_as_ingest_normalises_them():
    """Four times the ISO and a quarter of the light (f/16 for f/8) give the same raw mean: what ingest's
    (ISO_ref / ISO) (t_ref / t) (N / N_ref)^2 assumes; the noise is not the same (fewer photons)."""
    camera = CameraModel()
    scene = np.full((200, 200, 3), 0.3)
    base = camera.capture(scene, iso=100, exposure_s=1 / 60, f_number=8.0, rng=np.random.default_rng(0))
    pushed = camera.capture(scene, iso=400, exposure_s=1 / 60, f_number=16.0, rng=np.random.default_rng(1))
    black = float(np.mean(camera.sensor.black_levels))
    ratio = (pushed.mean() - black) / (base.mean() - black)
    assert ratio == pytest.approx(exposure_factor(400, 1 / 60, 16.0) / exposure_factor(100, 1 / 60, 8.0), rel=2e-3)
    assert ratio == pytest.approx(1.0, rel=2e-3)
    assert pushed.std() > 1.5 * base.std()


def test_bit_depth_quantises_and_clips_at_white():
    sensor = SensorModel(bits=12, black_levels=(64, 64, 64, 64))
    camera = CameraModel(sensor=sensor)
    assert sensor.white_level == 4095
    raw = camera.capture(np.full((32, 32, 3), 50.0), iso=800, exposure_s=1 / 60, f_number=8.0,
                         rng=np.random.default_rng(0))  # fmt: skip
    assert raw.dtype == np.uint16 and (raw == 4095).all()  # far past the full well: white
    raw = camera.capture(np.full((32, 32, 3), 0.3), iso=200, exposure_s=1 / 60, f_number=8.0,
                         rng=np.random.default_rng(0))  # fmt: skip
    assert raw.max() < 4095 and raw.min() > 64
    # Integers: 12 bits give 4031 levels above black; a 0.3 signal at ISO 200 sits at 0.48 of them.
    assert raw.mean() - 64 == pytest.approx(0.3 * 0.8 * 2 * (4095 - 64), rel=0.01)


def test_below_base_iso_the_full_well_fills_before_white():
    """At ISO 50 (half the base) the well's 39 000 electrons make half the raw range: a saturated photosite
    reads there, with read noise, and the file never reaches white."""
    camera = CameraModel()
    sensor = camera.sensor
    raw = _flat_capture(camera, 10.0, 50, size=64)
    assert sensor.saturation_dn(50) == pytest.approx(0.5 * sensor.raw_range_dn)
    assert raw.mean() == pytest.approx(sensor.saturation_dn(50), abs=0.5)
    assert raw.max() < sensor.white_level - max(sensor.black_levels)
    assert sensor.saturation_dn(25600) == sensor.raw_range_dn  # high ISO: the raw range fills first


def test_zero_signal_reads_black_with_read_noise_only():
    camera = CameraModel()
    raw = _flat_capture(camera, 0.0, 100)
    assert abs(raw.mean()) < 0.02
    assert raw.var() == pytest.approx(camera.sensor.noise_variance_dn2(0.0, 100), rel=0.03)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: SensorModel(bits=20), "bits 20"),
        (lambda: SensorModel(full_well_e=0.0), "full_well_e"),
        (lambda: SensorModel(black_levels=(512, 512, 512, 70000)), "black levels"),
        (lambda: LensModel(defocus_px=-1.0), "defocus_px"),
        (lambda: CameraModel(unit_fill=float("nan")), "unit_fill"),
        (lambda: SensorModel().electrons_per_dn(0), "ISO 0"),
        (lambda: LensModel().diffraction_sigma_px(0.0, PITCH), "f-number"),
    ],
)
def test_bad_settings_say_which_and_why(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_bad_scenes_are_refused():
    camera, rng = CameraModel(), np.random.default_rng(0)
    with pytest.raises(ValueError, match="even H and W"):
        camera.capture(np.ones((5, 4, 3)), iso=100, exposure_s=0.01, f_number=8.0, rng=rng)
    scene = np.ones((4, 4, 3))
    scene[1, 1, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        camera.capture(scene, iso=100, exposure_s=0.01, f_number=8.0, rng=rng)


def test_vignetting_is_the_cos4_law_of_the_field_angle_and_off_by_default():
    """`corner_falloff`: natural vignetting, cos^4 of the field angle, 1 on the axis and 1 - falloff at the
    frame's corners (tan^2 theta_c = (1 - falloff)^(-1/2) - 1); applied before the MTF, so the optics keep the
    flux the falloff leaves. LensModel() has none: every other camera is as it was."""
    height, width = 24, 38
    lens = LensModel(corner_falloff=0.2)
    gain = lens.relative_illumination(height, width)
    rows, cols = np.mgrid[0:height, 0:width]
    radius = np.hypot(cols + 0.5 - width / 2, rows + 0.5 - height / 2) / math.hypot(width / 2, height / 2)
    corner_tan = math.sqrt(0.8**-0.5 - 1)
    np.testing.assert_allclose(gain, np.cos(np.arctan(radius * corner_tan)) ** 4, rtol=1e-12)
    assert math.cos(math.atan(corner_tan)) ** 4 == pytest.approx(0.8, rel=1e-12)  # at the corner itself
    assert 0.8 < gain.min() < 0.82 and 0.999 < gain.max() < 1.0
    image = np.random.default_rng(2).gamma(2.0, size=(height, width, 3))
    np.testing.assert_allclose(lens.apply(image, 8.0, PITCH).sum(axis=(0, 1)),
                               (image * gain[..., None]).sum(axis=(0, 1)), rtol=1e-12)  # fmt: skip
    assert LensModel().corner_falloff == 0.0
    np.testing.assert_array_equal(LensModel().relative_illumination(height, width), np.ones((height, width)))
    for falloff in (-0.1, 1.0, float("nan")):
        with pytest.raises(ValueError, match="corner_falloff"):
            LensModel(corner_falloff=falloff)
