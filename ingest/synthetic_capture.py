"""Simulated cameras: linear scene RGB -> Bayer mosaic at an exposure, with black level and noise.

Two of them, for two jobs:

- `mosaic_from_linear`, the test fixtures' camera, whose expected decoding is
  known: digital number = black_c + gain * exposure_factor * scene_c, exposure_factor
  = (ISO / 100) * t / N^2, plus optional shot and read noise;
- `CameraModel.capture`, a camera a lab would recognise (the demo's): the lens
  (its falloff toward the corners, optional: cos^4 natural vignetting;
  diffraction at the shot's f-number, approximated by a Gaussian of the Airy
  core's width at a mid wavelength, and a small defocus disk), the 4-spot
  birefringent optical low-pass filter, the Bayer mosaic, photon shot noise and
  read noise in electrons at the shot's ISO (a full well and a base ISO: the
  electrons per digital number fall as the ISO rises), and the sensor's bit
  depth (quantised, clipped at white).

The optics filter the image as the symmetric (mirror) extension of it: a
multiplication of its DCT-II by the optics' modulation transfer function, so
they keep its total flux exactly (the vignetting aside, which takes light off
toward the corners) and attenuate each frequency by the closed-form MTF. Pure
numpy/scipy; `distort_linear_image` (a calibrated lens's distortion put into a
pinhole image: what ingest's undistortion takes out) uses OpenCV.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from configuration import CameraIntrinsics
from ingest.dng_writer import cfa_channel_map


def exposure_factor(iso: float, exposure_s: float, f_number: float) -> float:
    """Relative sensor signal of an exposure: ISO gain x shutter time x aperture area."""
    return (iso / 100.0) * exposure_s / f_number**2


def mosaic_from_linear(
    scene_rgb: np.ndarray,
    *,
    cfa_pattern: str = "RGGB",
    black_levels: tuple[int, int, int, int] = (512, 512, 512, 512),
    white_level: int = 16383,
    gain: float = 1.0,
    read_noise_dn: float = 0.0,
    shot_noise: bool = False,
    electrons_per_dn: float = 1.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Sample `scene_rgb` (H x W x 3, linear, even sizes) through a CFA into a uint16 mosaic.

    `gain` maps scene values to digital numbers above black (include the
    exposure factor in it). Values clip at `white_level`, as a sensor does.
    Shot noise is Poisson in electrons, `electrons_per_dn` of them per digital number.
    """
    height, width, _ = scene_rgb.shape
    channel = np.tile(cfa_channel_map(cfa_pattern), (height // 2, width // 2))
    black = np.tile(np.asarray(black_levels, dtype=np.float64).reshape(2, 2), (height // 2, width // 2))
    signal = np.take_along_axis(scene_rgb.astype(np.float64), channel[..., None], axis=2)[..., 0] * gain
    if shot_noise or read_noise_dn:
        rng = rng or np.random.default_rng(0)
        if shot_noise:  # Poisson in electrons; a real 14-bit sensor holds about 4 electrons per DN at base ISO
            signal = rng.poisson(np.maximum(signal, 0) * electrons_per_dn) / electrons_per_dn
        if read_noise_dn:
            signal = signal + rng.normal(0.0, read_noise_dn, signal.shape)
    return np.clip(np.rint(black + signal), 0, white_level).astype(np.uint16)


def weave_scene(height: int, width: int, albedo: tuple[float, float, float], light_azimuth_deg: float) -> np.ndarray:
    """A shaded plain-weave texture (not a render): yarns along x and y alternating over/under, lit from an
    azimuth. A photograph-like test scene without a chart in it."""
    y, x = np.mgrid[0:height, 0:width] / 24.0
    warp_on_top = (np.floor(x) + np.floor(y)) % 2 == 0
    across = np.where(warp_on_top, x % 1.0, y % 1.0)
    profile = np.sin(np.pi * across)
    azimuth = math.radians(light_azimuth_deg)
    facing = np.where(warp_on_top, math.cos(azimuth), math.sin(azimuth))
    shade = 0.35 + 0.55 * profile * (0.6 + 0.4 * np.abs(facing))
    highlight = 0.25 * profile**8 * np.abs(facing)
    return shade[..., None] * np.asarray(albedo) + highlight[..., None]


MID_WAVELENGTH_M = 550e-9  # the wavelength the lens's diffraction is taken at (the Airy core's width)
# The Gaussian of the Airy pattern's core: sigma = 0.42 lambda N (Zhang, Zerubia and Olivo-Marin 2007, "Gaussian
# approximations of fluorescence microscope point-spread function models", Appl. Opt. 46(10): 0.21 lambda / NA,
# with NA = 1 / (2 N) for a lens in air).
AIRY_GAUSSIAN_SIGMA_PER_LAMBDA_N = 0.42


@dataclass(frozen=True)
class SensorModel:
    """A raw sensor: its photosite pitch, full well and base ISO (where the full well fills the raw range), read
    noise before the ISO gain (electrons) and after it (the ADC's, in digital numbers), bit depth, black levels
    per CFA position and pattern. The defaults are round figures of a 16 MP APS-C sensor of the Nikon D5100's
    generation (4.78 um photosites, 14-bit raw)."""

    pixel_pitch_m: float = 4.78e-6
    full_well_e: float = 39000.0
    base_iso: float = 100.0
    read_noise_e: float = 2.5
    adc_noise_dn: float = 1.0
    bits: int = 14
    black_levels: tuple[int, int, int, int] = (512, 514, 510, 512)
    cfa_pattern: str = "RGGB"

    def __post_init__(self) -> None:
        for name in ("pixel_pitch_m", "full_well_e", "base_iso"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"sensor {name} {value}: expected a finite number > 0")
        for name in ("read_noise_e", "adc_noise_dn"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"sensor {name} {value}: expected a finite number >= 0")
        if not 8 <= self.bits <= 16:
            raise ValueError(f"sensor bits {self.bits}: expected 8 to 16 (a uint16 raw)")
        if len(self.black_levels) != 4 or not all(0 <= b < self.white_level for b in self.black_levels):
            raise ValueError(
                f"sensor black levels {self.black_levels}: expected four levels in [0, {self.white_level})"
            )
        cfa_channel_map(self.cfa_pattern)  # an unknown pattern fails here

    @property
    def white_level(self) -> int:
        """The largest raw value, 2^bits - 1."""
        return 2**self.bits - 1

    @property
    def raw_range_dn(self) -> float:
        """Digital numbers between the highest black level and white."""
        return float(self.white_level - max(self.black_levels))

    def electrons_per_dn(self, iso: float) -> float:
        """The conversion gain at `iso`: the full well over the raw range at the base ISO, inversely
        proportional to the ISO (ISO 200 doubles the digital numbers an electron makes)."""
        if not (math.isfinite(iso) and iso > 0):
            raise ValueError(f"ISO {iso}: expected a finite number > 0")
        return self.full_well_e / self.raw_range_dn * self.base_iso / iso

    def saturation_dn(self, iso: float) -> float:
        """The highest value a photosite reads above black at `iso`: the full well's digital numbers, or white
        (above the base ISO the raw range fills before the well; below it, at ISO 50, the well fills first and
        the file never reaches white)."""
        return min(self.full_well_e / self.electrons_per_dn(iso), self.raw_range_dn)

    def noise_variance_dn2(self, electrons: np.ndarray | float, iso: float) -> np.ndarray | float:
        """The closed-form variance of a photosite's raw value (DN^2) at a mean signal of `electrons`: Poisson
        shot noise, read noise before and after the gain, and the quantisation's 1/12 (unclipped signals)."""
        gain = self.electrons_per_dn(iso)
        return np.asarray(electrons) / gain**2 + (self.read_noise_e / gain) ** 2 + self.adc_noise_dn**2 + 1 / 12

    def read_out(self, electrons: np.ndarray, iso: float, rng: np.random.Generator) -> np.ndarray:
        """A mosaic of mean photoelectrons (H x W) -> uint16 raw values: Poisson photon noise, the full well,
        read noise, the ISO gain, the ADC's noise, quantisation, clipping to [0, white]."""
        electrons = np.asarray(electrons, dtype=np.float64)
        if not np.isfinite(electrons).all():
            raise ValueError("sensor signal: expected finite electrons (got NaN or infinity)")
        height, width = electrons.shape
        collected = np.minimum(rng.poisson(np.maximum(electrons, 0.0)), self.full_well_e)
        collected = collected + rng.normal(0.0, self.read_noise_e, collected.shape)
        dn = collected / self.electrons_per_dn(iso) + rng.normal(0.0, self.adc_noise_dn, collected.shape)
        black = np.tile(np.asarray(self.black_levels, dtype=np.float64).reshape(2, 2), (height // 2, width // 2))
        return np.clip(np.rint(black + dn), 0, self.white_level).astype(np.uint16)


@dataclass(frozen=True)
class LensModel:
    """The lens and the filter stack in front of the sensor: its natural vignetting (`corner_falloff`, the
    share of the light lost at the frame's corners; 0: none), diffraction at the shot's f-number (a Gaussian
    of the Airy core's width at `wavelength_m`), a defocus disk of `defocus_px` photosites across, and the
    4-spot birefringent optical low-pass filter splitting each point into four spots `olpf_split_px` apart
    along each axis (0: no filter)."""

    wavelength_m: float = MID_WAVELENGTH_M
    defocus_px: float = 0.5
    olpf_split_px: float = 1.0
    corner_falloff: float = 0.0

    def __post_init__(self) -> None:
        for name in ("wavelength_m", "defocus_px", "olpf_split_px"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"lens {name} {value}: expected a finite number >= 0")
        if not (math.isfinite(self.corner_falloff) and 0 <= self.corner_falloff < 1):
            raise ValueError(f"lens corner_falloff {self.corner_falloff}: expected a share of the light in [0, 1)")

    def relative_illumination(self, height: int, width: int) -> np.ndarray:
        """The vignetting's gain per photosite (H x W, 1 at the frame's centre, 1 - `corner_falloff` at its
        corners): the cos^4 law of natural vignetting, cos^4(theta) = 1 / (1 + tan^2 theta)^2, for a lens whose
        frame corners lie at tan^2 theta_c = (1 - corner_falloff)^(-1/2) - 1 off its axis (0.118 for a 20 %
        falloff: theta_c = 19 degrees), tan theta growing with the distance from the frame's centre."""
        corner_tan2 = (1.0 - self.corner_falloff) ** -0.5 - 1.0
        y = (np.arange(height) - (height - 1) / 2) / (height / 2)
        x = (np.arange(width) - (width - 1) / 2) / (width / 2)
        radius2 = (y[:, None] ** 2 * height**2 + x[None, :] ** 2 * width**2) / (height**2 + width**2)
        return 1.0 / (1.0 + corner_tan2 * radius2) ** 2

    def diffraction_sigma_px(self, f_number: float, pixel_pitch_m: float) -> float:
        """The Gaussian standard deviation of the Airy core at `f_number`, in photosites."""
        if not (math.isfinite(f_number) and f_number > 0):
            raise ValueError(f"f-number {f_number}: expected a finite number > 0")
        return AIRY_GAUSSIAN_SIGMA_PER_LAMBDA_N * self.wavelength_m * f_number / pixel_pitch_m

    def mtf(self, fx: np.ndarray, fy: np.ndarray, f_number: float, pixel_pitch_m: float) -> np.ndarray:
        """The optics' modulation transfer function at spatial frequencies (cycles per photosite): the
        Gaussian's exp(-2 pi^2 sigma^2 f^2), the defocus disk's 2 J1(pi d f) / (pi d f) and the OLPF's
        cos(pi s fx) cos(pi s fy) (its four spots at +-s/2: an even, real filter; past 1 / 2s the sign turns)."""
        from scipy.special import j1

        sigma = self.diffraction_sigma_px(f_number, pixel_pitch_m)
        radial = np.hypot(fx, fy)
        lens = np.exp(-2.0 * math.pi**2 * sigma**2 * radial**2)
        arg = math.pi * self.defocus_px * radial
        with np.errstate(invalid="ignore", divide="ignore"):
            disk = np.where(arg > 1e-8, 2.0 * j1(arg) / np.where(arg > 1e-8, arg, 1.0), 1.0)
        olpf = np.cos(math.pi * self.olpf_split_px * fx) * np.cos(math.pi * self.olpf_split_px * fy)
        return lens * disk * olpf

    def apply(self, image: np.ndarray, f_number: float, pixel_pitch_m: float) -> np.ndarray:
        """`image` (H x W or H x W x C, one pixel a photosite) through the optics: the vignetting's gain
        (`relative_illumination`, when there is a falloff), then each channel's DCT-II times the MTF at its
        frequencies (k / 2N cycles per photosite), which filters the image's mirror extension and so keeps
        its total flux exactly."""
        from scipy.fft import dctn, idctn

        image = np.asarray(image, dtype=np.float64)
        height, width = image.shape[:2]
        if self.corner_falloff:
            gain = self.relative_illumination(height, width)
            image = image * (gain[..., None] if image.ndim == 3 else gain)
        fy, fx = np.meshgrid(np.arange(height) / (2.0 * height), np.arange(width) / (2.0 * width), indexing="ij")
        transfer = self.mtf(fx, fy, f_number, pixel_pitch_m)
        if image.ndim == 3:
            transfer = transfer[..., None]
        coefficients = dctn(image, type=2, axes=(0, 1), norm="ortho")
        return idctn(coefficients * transfer, type=2, axes=(0, 1), norm="ortho")


@dataclass(frozen=True)
class CameraModel:
    """A camera: its lens and filter stack over its sensor, and the share of the full well a scene value of 1
    fills at the reference shutter time and aperture (`unit_fill`; the exposure's shutter time and aperture
    scale the photoelectrons, the ISO only the gain)."""

    sensor: SensorModel = SensorModel()
    lens: LensModel = LensModel()
    unit_fill: float = 0.8
    reference_exposure_s: float = 1 / 60
    reference_f_number: float = 8.0

    def __post_init__(self) -> None:
        for name in ("unit_fill", "reference_exposure_s", "reference_f_number"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"camera {name} {value}: expected a finite number > 0")

    def electrons_per_unit(self, exposure_s: float, f_number: float) -> float:
        """Photoelectrons a scene value of 1 gives at this shutter time and aperture: the light is t / N^2."""
        if not (math.isfinite(exposure_s) and exposure_s > 0):
            raise ValueError(f"exposure {exposure_s} s: expected a finite number > 0")
        relative = (exposure_s / f_number**2) / (self.reference_exposure_s / self.reference_f_number**2)
        return self.unit_fill * self.sensor.full_well_e * relative

    def capture(self, scene_rgb: np.ndarray, *, iso: float, exposure_s: float, f_number: float,
                rng: np.random.Generator) -> np.ndarray:  # fmt: skip
        """Photograph `scene_rgb` (H x W x 3 linear camera RGB at photosite resolution, even sizes): the
        optics, the CFA, the sensor's read-out at `iso`. Returns the uint16 mosaic."""
        scene_rgb = np.asarray(scene_rgb, dtype=np.float64)
        if scene_rgb.ndim != 3 or scene_rgb.shape[2] != 3 or scene_rgb.shape[0] % 2 or scene_rgb.shape[1] % 2:
            raise ValueError(f"scene of shape {scene_rgb.shape}: expected H x W x 3 with even H and W (a Bayer mosaic)")
        if not np.isfinite(scene_rgb).all():
            raise ValueError("scene: expected finite values (got NaN or infinity)")
        optical = self.lens.apply(scene_rgb, f_number, self.sensor.pixel_pitch_m)
        height, width, _ = optical.shape
        channel = np.tile(cfa_channel_map(self.sensor.cfa_pattern), (height // 2, width // 2))
        signal = np.take_along_axis(optical, channel[..., None].astype(np.intp), axis=2)[..., 0]
        electrons = np.maximum(signal, 0.0) * self.electrons_per_unit(exposure_s, f_number)
        return self.sensor.read_out(electrons, iso, rng)

    def to_dict(self) -> dict:
        """JSON-ready: every dial of the lens and the sensor."""
        from dataclasses import asdict

        return asdict(self)


def lens_distortion_maps(intrinsics: CameraIntrinsics, resolution: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """For each pixel of the photograph a lens takes (`resolution`: width, height), where it lies in the
    undistorted pinhole image (two H x W float32 maps, OpenCV's pixel convention): the inverse of
    `ingest.undistortion.undistortion_maps`, by `cv2.undistortPoints` (iterated to 1e-6 of a normalised
    coordinate, far below a pixel's 1 / fx)."""
    import cv2

    width, height = resolution
    rows, cols = np.mgrid[0:height, 0:width].astype(np.float64)
    points = np.stack([cols.ravel(), rows.ravel()], axis=1).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-9)
    pinhole = cv2.undistortPoints(points, intrinsics.lens_matrix(resolution), intrinsics.distortion, R=None,
                                  P=intrinsics.undistorted_matrix(resolution), criteria=criteria)  # fmt: skip
    pinhole = pinhole.reshape(height, width, 2).astype(np.float32)
    return pinhole[..., 0], pinhole[..., 1]


def distort_linear_image(image: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """A pinhole image (H x W x C, linear, rendered through `intrinsics.undistorted_matrix`) as the lens
    images it: each photosite takes the pinhole image at `lens_distortion_maps`'s point, linearly
    interpolated (a convex combination: the image stays linear). What the lens sees beyond the pinhole
    image's edge (a barrel lens's corners reach past it) repeats the edge's pixels; ingest's undistortion
    never reads those back. Unresampled when the lens has no distortion and square pixels."""
    import cv2

    image = np.asarray(image, dtype=np.float32)
    if not intrinsics.is_distorted:
        return image
    height, width = image.shape[:2]
    map_x, map_y = lens_distortion_maps(intrinsics, (width, height))
    return cv2.remap(np.ascontiguousarray(image), map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
