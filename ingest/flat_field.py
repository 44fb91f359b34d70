"""Flat-field correction: a smooth per-channel gain map from a photograph of a uniform white target, and
photographs divided by it (lens vignetting and uneven illumination taken out).

The gain map is a least-squares fit of a 2-D Legendre polynomial of total degree `FLAT_POLYNOMIAL_DEGREE`
(28 terms at degree 6) to the flat, per channel, over its unclipped pixels (binned first to at most
`_FIT_GRID` bins a side, which a smooth surface does not notice), normalised to 1 at the pixel where the
sample's centre projects. A polynomial, not a Gaussian blur: it has no edge bias (a blur with a reflected
border shifts a sloped surface by 0.8 sigma times its slope there: about 1 % in the corners of a 30 % falloff
at sigma = 5 px on 320 x 240) and its noise falls with the number of pixels, not the kernel's area. It models vignetting and illumination falloff, not dust or per-pixel response.

The map's own noise is measured, not predicted: the fit is made twice, on two disjoint checkerboards of 8 x 8
pixel cells (AHD's noise is correlated over several pixels: 4 px cells measured 0.67x the noise two
independent flats show, 8 px cells 0.95x; half mode's independent pixels make 8 px cells 1.5x conservative), and the RMS difference of the two normalised maps, over
2, is the noise of the whole fit (each half holds half the pixels, so each has twice the full fit's variance).
A flat is refused (`FlatFieldError`, naming the file) when more than `FLAT_MAX_CLIPPED_FRACTION` of it clipped,
when its brightest channel at the normalisation point is below `FLAT_MIN_LEVEL` of the sensor's range, when that
noise is above `FLAT_MAX_NOISE` (0.2 %: below a photograph's per-pixel noise, 0.5-2 % for a sample at a
fifth to a half of the sensor's range with 4 electrons per DN), or when the gain falls below `FLAT_MIN_GAIN`
anywhere (a target that does not fill the frame).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import legendre

from configuration import Camera
from ingest.raw_decode import LinearImage

FLAT_POLYNOMIAL_DEGREE = 6
FLAT_MAX_NOISE = 0.002
FLAT_MIN_LEVEL = 0.10
FLAT_MAX_CLIPPED_FRACTION = 0.001
FLAT_MIN_GAIN = 0.1
_FIT_GRID = 128  # at most this many bins a side for the least-squares fit
_HALF_CELL_PX = 8  # the checkerboard cell of the two-halves noise measurement


class FlatFieldError(ValueError):
    """A flat that cannot be used; the message is one line naming the file and what to do."""


@dataclass(frozen=True, eq=False)
class FlatField:
    """A flat's gain map (H x W x 3 float32, 1 at `centre_px` in every channel) and what was measured of it:
    `level`, the flat's fitted value at the centre per channel as a fraction of the sensor's range; `noise`,
    the gain map's relative noise (worst channel, two halves); `min_gain`, its lowest value."""

    gain: np.ndarray
    centre_px: tuple[float, float]  # (x, y), pixel (0, 0)'s centre at (0, 0)
    level: tuple[float, float, float]
    noise: float
    min_gain: float

    def summary(self) -> dict:
        """What an image's recipe says of the flat it was divided by."""
        return {"centre_px": [round(v, 3) for v in self.centre_px], "level": [round(v, 6) for v in self.level],
                "noise": round(self.noise, 7), "min_gain": round(self.min_gain, 6),
                "degree": FLAT_POLYNOMIAL_DEGREE}  # fmt: skip


def sample_centre_pixel(camera: Camera, resolution: tuple[int, int]) -> tuple[float, float]:
    """Where the sample's centre (the world origin) projects in an image of `resolution` (width, height) through
    `camera`'s pinhole, (x, y) in OpenCV's pixel convention; the image's centre when it projects outside it."""
    width, height = resolution
    _, translation = camera.world_to_camera()
    point = camera.pinhole_matrix(resolution) @ translation  # the origin in camera coordinates, projected
    if point[2] > 0:
        x, y = point[0] / point[2], point[1] / point[2]
        if -0.5 <= x <= width - 0.5 and -0.5 <= y <= height - 0.5:
            return float(x), float(y)
    return (width - 1) / 2, (height - 1) / 2


def _coordinates(size: int, centres: np.ndarray) -> np.ndarray:
    """Pixel coordinates `centres` on [-1, 1] over an axis of `size` pixels (its outer edges at -1 and 1)."""
    return (np.asarray(centres, float) + 0.5) / size * 2.0 - 1.0


def _binned(
    values: np.ndarray, usable: np.ndarray, bin_px: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(bin means H' x W' x C, pixel counts H' x W', bin-centre rows, bin-centre columns) of `values` over
    `usable` pixels, in bins of `bin_px` a side (a last partial bin kept)."""
    height, width = usable.shape
    rows, cols = -(-height // bin_px), -(-width // bin_px)
    padded_h, padded_w = rows * bin_px, cols * bin_px
    # One H x W float32 plane at a time: a 24 MP flat needs about 100 MB here, not gigabytes.
    weights = np.zeros((padded_h, padded_w), np.float32)
    weights[:height, :width] = usable
    blocks = weights.reshape(rows, bin_px, cols, bin_px)
    counts = blocks.sum(axis=(1, 3), dtype=np.float64)
    # A bin's centre is the mean position of its usable pixels; for full bins, the middle.
    ys = np.arange(padded_h, dtype=np.float64).reshape(rows, bin_px, 1, 1)
    xs = np.arange(padded_w, dtype=np.float64).reshape(1, 1, cols, bin_px)
    centre_y = (blocks.sum(axis=3, dtype=np.float64)[..., None] * ys).sum(axis=(1, 3))
    centre_x = (blocks.sum(axis=1, dtype=np.float64)[:, None] * xs).sum(axis=(1, 3))
    sums = np.empty((rows, cols, values.shape[2]))
    plane = np.zeros((padded_h, padded_w), np.float32)
    for channel in range(values.shape[2]):
        plane[:height, :width] = values[..., channel]
        plane[:height, :width][~usable] = 0.0
        sums[..., channel] = plane.reshape(rows, bin_px, cols, bin_px).sum(axis=(1, 3), dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        return sums / counts[..., None], counts, centre_y / counts, centre_x / counts


def _bin_centres(size: int, bin_px: int) -> np.ndarray:
    """The middle of each bin of `bin_px` pixels along an axis of `size` (the last one possibly partial)."""
    starts = np.arange(0, size, bin_px)
    return (starts + np.minimum(starts + bin_px, size) - 1) / 2.0


def _design(y: np.ndarray, x: np.ndarray, degree: int) -> np.ndarray:
    """The Legendre terms P_i(y) P_j(x), i + j <= degree, at points (y, x) on [-1, 1]: N x terms."""
    py = legendre.legvander(y, degree)
    px = legendre.legvander(x, degree)
    return np.stack([py[:, i] * px[:, j] for i in range(degree + 1) for j in range(degree + 1 - i)], axis=1)


def _fit(means: np.ndarray, counts: np.ndarray, y: np.ndarray, x: np.ndarray, selected: np.ndarray,
         degree: int) -> np.ndarray:  # fmt: skip
    """Least-squares coefficients (terms x C) over the selected bins, each weighted by its pixel count."""
    use = selected & (counts > 0)
    design = _design(y[use], x[use], degree)
    weighted = design * counts[use][:, None]
    # Normal equations: Legendre terms on [-1, 1] are near-orthogonal, so design^T W design is well conditioned.
    # einsum, not BLAS: a 28 x N product is too small to thread, and threaded BLAS on a loaded machine took 1 s.
    normal = np.einsum("ni,nj->ij", weighted, design)
    return np.linalg.solve(normal, np.einsum("ni,nc->ic", weighted, means[use]))


def _evaluate(coefficients: np.ndarray, y: np.ndarray, x: np.ndarray, degree: int) -> np.ndarray:
    """The fitted surface on the grid of rows `y` x columns `x` (both on [-1, 1]): len(y) x len(x) x C,
    separably (P(y) C P(x)^T per channel), so a full-resolution map costs two small matrix products."""
    py, px = legendre.legvander(y, degree), legendre.legvander(x, degree)
    terms = [(i, j) for i in range(degree + 1) for j in range(degree + 1 - i)]
    out = np.empty((len(y), len(x), coefficients.shape[1]), np.float32)
    for channel in range(coefficients.shape[1]):
        table = np.zeros((degree + 1, degree + 1))
        for (i, j), c in zip(terms, coefficients[:, channel], strict=True):
            table[i, j] = c
        out[..., channel] = py @ table @ px.T
    return out


def flat_field_from_image(flat: LinearImage, centre_px: tuple[float, float], *, name: str,
                          degree: int = FLAT_POLYNOMIAL_DEGREE) -> FlatField:  # fmt: skip
    """The gain map of `flat` (decoded at scale 1, its dark frame subtracted: values are fractions of the
    sensor's range), normalised at `centre_px`; FlatFieldError, naming `name`, for a flat unfit for use."""
    height, width, _ = flat.rgb.shape
    if flat.clipped_fraction > FLAT_MAX_CLIPPED_FRACTION:
        raise FlatFieldError(f"flat {name!r} is clipped: {100 * flat.clipped_fraction:.2g}% of its pixels reach the "
                             f"sensor's white level (at most {100 * FLAT_MAX_CLIPPED_FRACTION:g}%); shoot it darker")  # fmt: skip
    usable = ~flat.clipped & np.isfinite(flat.rgb).all(axis=2)
    bin_px = max(1, math.ceil(max(height, width) / _FIT_GRID))
    means, counts, bin_y, bin_x = _binned(flat.rgb, usable, bin_px)
    by, bx = _coordinates(height, bin_y), _coordinates(width, bin_x)
    cell = max(1, math.ceil(_HALF_CELL_PX / bin_px))
    rows, cols = np.mgrid[0 : counts.shape[0], 0 : counts.shape[1]]
    first_half = (rows // cell + cols // cell) % 2 == 0
    everything = np.ones_like(first_half)
    if (counts > 0).sum() < 4 * len(_design(np.zeros(1), np.zeros(1), degree)[0]):
        raise FlatFieldError(f"flat {name!r}: too few usable pixels ({int(usable.sum())}) to fit its gain map")
    centre_y, centre_x = _coordinates(height, [centre_px[1]]), _coordinates(width, [centre_px[0]])

    def normalised(selected):
        coefficients = _fit(means, counts, by, bx, selected, degree)
        centre = _evaluate(coefficients, centre_y, centre_x, degree)[0, 0]
        return coefficients, centre

    coefficients, centre = normalised(everything)
    level = tuple(float(v) for v in centre)
    if max(level) < FLAT_MIN_LEVEL:
        stops = math.log2(FLAT_MIN_LEVEL / max(max(level), 1e-6))
        raise FlatFieldError(f"flat {name!r} is too dark: {100 * max(level):.2g}% of the sensor's range at the sample's "
                             f"centre (at least {100 * FLAT_MIN_LEVEL:g}%); expose it {stops:.1f} stops more")  # fmt: skip
    if min(level) <= 0:
        raise FlatFieldError(f"flat {name!r}: a channel has no signal at the sample's centre (levels {level})")
    grid_y = _coordinates(height, _bin_centres(height, bin_px))
    grid_x = _coordinates(width, _bin_centres(width, bin_px))
    halves = []
    for selected in (first_half, ~first_half):
        half_coefficients, half_centre = normalised(selected)
        halves.append(_evaluate(half_coefficients, grid_y, grid_x, degree) / half_centre)
    difference = (halves[0] - halves[1])[counts > 0]
    gain = _evaluate(coefficients, _coordinates(height, np.arange(height)), _coordinates(width, np.arange(width)),
                     degree)  # fmt: skip
    gain /= centre.astype(np.float32)
    min_gain = float(gain.min())
    if min_gain < FLAT_MIN_GAIN:
        row, col, _ = np.unravel_index(int(np.argmin(gain)), gain.shape)
        raise FlatFieldError(f"flat {name!r}: its gain falls to {min_gain:.3g} at pixel ({col}, {row}) (at least "
                             f"{FLAT_MIN_GAIN:g}); the white target must fill the frame, evenly lit")  # fmt: skip
    noise = float(np.sqrt(np.mean(difference**2, axis=0)).max() / 2.0)
    if noise > FLAT_MAX_NOISE:
        raise FlatFieldError(f"flat {name!r} is too noisy: its gain map's relative noise is {100 * noise:.2g}% (at most "
                             f"{100 * FLAT_MAX_NOISE:g}%); expose it more, shoot it at a lower ISO, or check the target "
                             "for dust, edges or uneven light")  # fmt: skip
    return FlatField(gain=gain, centre_px=centre_px, level=level, noise=noise, min_gain=min_gain)


def divide_by_flat(image: LinearImage, gain: np.ndarray, *, flat_name: str) -> LinearImage:
    """`image` divided by a flat's gain map (photograph / gain), its clip mask kept; ValueError when the sizes
    differ."""
    if gain.shape != image.rgb.shape:
        raise ValueError(f"flat {flat_name!r} is {gain.shape[1]} x {gain.shape[0]} pixels, this image "
                         f"{image.rgb.shape[1]} x {image.rgb.shape[0]}: shoot the flat with the same camera and "
                         "ingest both with the same --demosaic")  # fmt: skip
    return LinearImage(rgb=np.divide(image.rgb, gain, dtype=np.float32), clipped=image.clipped)
