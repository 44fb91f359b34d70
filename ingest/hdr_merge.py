"""Exposure brackets merged into one linear HDR image, each pixel weighted by its inverse noise variance.

Every exposure arrives decoded and normalised to the session's reference exposure (value v = k (raw - black) / R,
k the exposure scale, R = white - min black in DN). Its variance follows the sensor's noise model, shot noise
plus read noise in DN at that exposure's ISO:

    var_DN = max(DN, 0) / g(ISO) + r^2,   g(ISO) = g_100 * 100 / ISO electrons per DN,   DN = v R / k
    var_v  = (k / R)^2 var_DN

so a longer exposure (smaller k) of the same radiance has the lower variance, until it clips. The merge is the
inverse-variance weighted mean over the exposures whose pixel is not clipped (`LinearImage.clipped`, which
already holds the demosaic's neighbours of a clipped raw site). The variance is evaluated at one shared signal
estimate, not at each exposure's own noisy value (which would weight low draws up and bias the mean down): a
first pass weighted by read noise alone, then the weights of that estimate. Where every exposure clipped, the
value is the shortest exposure's (a lower bound) and the pixel stays in the clip mask; nowhere else is it masked.

Not colour-hdri's `image_stack_to_HDRI`: its weights are a function of the normalised pixel value alone
(Debevec's hat), which cannot see the exposure or the ISO, so it cannot be inverse variance; it clips values to
[eps, 1] first (dark pixels' negative noise is cut off, a bias upwards), forces the first and last image's weight
to 1 over half the range (clipped highlights of the first image enter the mean), and keeps no clip mask.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ingest.raw_decode import LinearImage

# Two exposures whose scales are within this fraction of each other are the same exposure.
_SAME_EXPOSURE = 0.01


@dataclass(frozen=True)
class SensorNoise:
    """The sensor's noise model: `electrons_per_dn` at ISO 100 (a 14-bit sensor holds about 4 at base ISO;
    at ISO s it is that x 100 / s) and the read noise `read_noise_dn` in DN."""

    electrons_per_dn: float = 4.0
    read_noise_dn: float = 3.0

    def __post_init__(self) -> None:
        if not (self.electrons_per_dn > 0 and np.isfinite(self.electrons_per_dn)):
            raise ValueError(f"electrons_per_dn {self.electrons_per_dn}: expected a number > 0")
        if not (self.read_noise_dn > 0 and np.isfinite(self.read_noise_dn)):
            raise ValueError(f"read_noise_dn {self.read_noise_dn}: expected a number > 0")

    def variance(self, value: np.ndarray, *, scale: float, iso: float, level_range_dn: float) -> np.ndarray:
        """The variance of a normalised value `value` (v = scale (raw - black) / level_range_dn) of one raw
        sample at `iso` (a demosaic that averages samples, as half mode's two greens, lowers it)."""
        dn = np.maximum(value, 0.0) * (level_range_dn / scale)
        electrons_per_dn = self.electrons_per_dn * 100.0 / iso
        return (dn / electrons_per_dn + self.read_noise_dn**2) * (scale / level_range_dn) ** 2


@dataclass(frozen=True, eq=False)
class BracketExposure:
    """One exposure of a bracket: its decoded image (normalised by `scale`), its ISO and the file's
    `level_range_dn` (white - min black), and the file it came from, for messages."""

    image: LinearImage
    scale: float
    iso: float
    level_range_dn: float
    file: str


@dataclass(frozen=True, eq=False)
class MergedImage:
    """The merged HDR image (its clip mask: where every exposure clipped) and each value's variance under the
    noise model (H x W x 3), and how many exposures each pixel was made from (0 where all clipped)."""

    image: LinearImage
    variance: np.ndarray
    exposures_used: np.ndarray


def check_bracket(exposures: list[BracketExposure]) -> None:
    """ValueError, naming the files, for a bracket that cannot be merged: none, images of different sizes, or
    two exposures at the same exposure (within 1 %: nothing to bracket)."""
    if not exposures:
        raise ValueError("a bracket needs at least one exposure")
    shape = exposures[0].image.rgb.shape
    for exposure in exposures[1:]:
        if exposure.image.rgb.shape != shape:
            raise ValueError(f"bracket: {exposure.file!r} is {exposure.image.rgb.shape[1]} x {exposure.image.rgb.shape[0]}"
                             f" pixels, {exposures[0].file!r} {shape[1]} x {shape[0]}: every exposure of a bracket "
                             "must come from the same camera and sensor area")  # fmt: skip
    ordered = sorted(exposures, key=lambda e: e.scale)
    for shorter, longer in zip(ordered[1:], ordered[:-1], strict=True):
        if shorter.scale <= longer.scale * (1 + _SAME_EXPOSURE):
            raise ValueError(f"bracket: {longer.file!r} and {shorter.file!r} are the same exposure (scale "
                             f"{longer.scale:.4g} and {shorter.scale:.4g}); a bracket's exposures must differ, "
                             "e.g. by 1 to 3 stops of shutter time")  # fmt: skip


def merge_exposures(exposures: list[BracketExposure], noise: SensorNoise = SensorNoise()) -> MergedImage:
    """Merge a bracket's exposures into one linear image by inverse-variance weighting (module docstring).
    One exposure comes back as it is."""
    check_bracket(exposures)
    usable = [~e.image.clipped[..., None] for e in exposures]

    def weighted(signal: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
        """(the weighted mean, its total weight, each exposure's variance), the variances at `signal`."""
        total = np.zeros(signal.shape)
        weights = np.zeros(signal.shape)
        variances = []
        for exposure, use in zip(exposures, usable, strict=True):
            variance = noise.variance(signal, scale=exposure.scale, iso=exposure.iso,
                                      level_range_dn=exposure.level_range_dn)  # fmt: skip
            weight = np.where(use, 1.0 / variance, 0.0)
            total += weight * exposure.image.rgb
            weights += weight
            variances.append(variance)
        with np.errstate(invalid="ignore", divide="ignore"):
            return total / weights, weights, variances

    first, _, _ = weighted(np.zeros(exposures[0].image.rgb.shape))
    merged, weights, variances = weighted(np.nan_to_num(first))
    all_clipped = np.logical_and.reduce([e.image.clipped for e in exposures])
    shortest = max(range(len(exposures)), key=lambda i: exposures[i].scale)
    rgb = np.where(all_clipped[..., None], exposures[shortest].image.rgb, merged).astype(np.float32)
    with np.errstate(divide="ignore"):
        variance = np.where(all_clipped[..., None], variances[shortest], 1.0 / weights)
    used = np.sum([~e.image.clipped for e in exposures], axis=0)
    if len(exposures) == 1:
        rgb = exposures[0].image.rgb
    return MergedImage(image=LinearImage(rgb=rgb, clipped=all_clipped), variance=variance.astype(np.float32),
                       exposures_used=used)  # fmt: skip
