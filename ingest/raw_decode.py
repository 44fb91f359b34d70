"""Decode a camera raw file linearly: black per CFA channel, white from the file, a saturation mask.

Values are (raw - black_c) / (white - min_c black_c), LibRaw's own scale, so the
two demosaic modes agree (and below-black noise stays negative, unbiased): `half` bins each 2x2 CFA block into one pixel (R,
mean of the two G, B; no interpolation), `full` is LibRaw's AHD. Images stay in
sensor orientation (the Orientation tag is ignored): the configuration's camera
describes the sensor.
"""

from __future__ import annotations

import io
import math
import os
import stat
from dataclasses import dataclass

import numpy as np
import rawpy

from ingest.exif import exposure_tags

DEMOSAIC_MODES = ("half", "full")
CLIP_FRACTION = 0.98
# How far a demosaic reaches: AHD draws on a 5x5 neighbourhood of the mosaic.
_FULL_CLIP_RADIUS = 2


class RawDecodeError(ValueError):
    """A raw file that cannot be decoded; the message is one line naming the cause."""


@dataclass(frozen=True)
class RawExposure:
    """Exposure metadata as LibRaw read it; None where the file does not say, or says something unusable:
    `invalid` then holds (field, what the file says), e.g. ("exposure_s", "ExposureTime 1/0 has a zero
    denominator")."""

    iso: float | None
    exposure_s: float | None
    f_number: float | None
    invalid: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class LinearImage:
    """A linear camera-RGB image (float32, H x W x 3) and its clipped-pixel mask (bool, H x W)."""

    rgb: np.ndarray
    clipped: np.ndarray

    @property
    def clipped_fraction(self) -> float:
        return float(self.clipped.mean()) if self.clipped.size else 0.0


# LibRaw options of the linear recipe (DESIGN.md: Ingest); benchmarks use the same.
LINEAR_POSTPROCESS = dict(
    gamma=(1, 1),
    no_auto_bright=True,
    output_bps=16,
    output_color=rawpy.ColorSpace.raw,
    user_wb=[1.0, 1.0, 1.0, 1.0],
    adjust_maximum_thr=0.0,
    user_flip=0,
    demosaic_algorithm=rawpy.DemosaicAlgorithm.AHD,
)


def _describe_libraw_error(error: Exception) -> str:
    if isinstance(error, rawpy.LibRawFileUnsupportedError):
        return "not a raw file LibRaw can read (unsupported format, or the file is cut short)"
    if isinstance(error, rawpy.LibRawIOError):
        return "raw data is truncated or unreadable (LibRaw: input/output error)"
    if isinstance(error, rawpy.LibRawDataError):
        return "raw data is corrupt (LibRaw: data error)"
    return f"LibRaw could not decode it ({type(error).__name__}: {error})"


_FILE_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"),
               (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"))  # fmt: skip


def _not_regular(mode: int) -> RawDecodeError:
    kind = next((name for test, name in _FILE_KINDS if test(mode)), "not a plain file")
    return RawDecodeError(f"not a regular file ({kind}); name a raw file")


def read_regular_file(path: str | os.PathLike) -> bytes:
    """The bytes of the regular file at `path` (links followed). Anything else is refused before it is read
    (RawDecodeError): reading a FIFO would wait for a writer forever, a device would never end. Opened
    non-blocking, so that a FIFO put there after the check cannot block the open either."""
    mode = os.stat(path).st_mode
    if not stat.S_ISREG(mode):
        raise _not_regular(mode)
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    with os.fdopen(fd, "rb") as handle:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise _not_regular(mode)
        return handle.read()


# The exposure tags, as LibRaw's `other` names them, and the EXIF tags they come from.
_EXPOSURE_FIELDS = (("iso", "iso_speed", "ISO"), ("exposure_s", "shutter_speed", "ExposureTime"),
                    ("f_number", "aperture", "FNumber"))  # fmt: skip


def read_exposure(other, tags: dict) -> RawExposure:
    """The exposure from LibRaw's reading (`other`), each value checked against the tag as the file writes it
    (`exif.exposure_tags`): LibRaw reads a zero denominator as 1 (1/0 s becomes 1 s) and passes a negative
    SRATIONAL on. A 0 is "not given", as LibRaw has it."""
    values, invalid = {}, []
    for key, attribute, tag_name in _EXPOSURE_FIELDS:
        value = float(getattr(other, attribute))
        tag = tags.get(tag_name)
        if tag is not None and tag.value != 0 and not tag.usable:
            problem = "has a zero denominator" if tag.value is None else "is not > 0"
            invalid.append((key, f"{tag.name} {tag.text} {problem}"))
            value = 0.0
        elif not (math.isfinite(value) and value >= 0):
            invalid.append((key, f"{tag_name} {value:g} (as LibRaw reads it) is not > 0"))
            value = 0.0
        values[key] = value or None
    return RawExposure(**values, invalid=tuple(invalid))


class RawFile:
    """An opened raw file: its exposure metadata, CFA layout and levels; `decode` makes the linear image."""

    def __init__(self, data: bytes, name: str) -> None:
        self.name = name
        if not data:
            raise RawDecodeError("empty file (0 bytes)")
        try:
            self._raw = rawpy.imread(io.BytesIO(data))
            _ = self._raw.raw_image_visible  # forces the unpack: truncation shows here
        except rawpy.LibRawError as error:
            raise RawDecodeError(_describe_libraw_error(error)) from None
        if self._raw.num_colors != 3 or self._raw.raw_pattern is None:
            raise RawDecodeError("not a 3-colour CFA raw (monochrome, linear DNG or Foveon files are not supported)")
        self.exposure = read_exposure(self._raw.other, exposure_tags(data))
        self.black_levels = np.array(self._raw.black_level_per_channel, dtype=np.float32)
        self.white_level = float(self._raw.white_level)
        if self.white_level <= float(self.black_levels.max()):
            self._raw.close()
            black = ", ".join(f"{b:g}" for b in self.black_levels)
            raise RawDecodeError(f"white level {self.white_level:g} is at or below its black level (per channel: "
                                 f"{black}): the file's levels leave no signal range")  # fmt: skip
        self._saturated: np.ndarray | None = None  # set once a dark frame has changed the mosaic

    @classmethod
    def open(cls, path: str | os.PathLike) -> RawFile:
        try:
            data = read_regular_file(path)
        except OSError as error:
            raise RawDecodeError(f"cannot read: {error.strerror or error}") from None
        return cls(data, os.fspath(path))

    def close(self) -> None:
        self._raw.close()

    def __enter__(self) -> RawFile:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def mosaic(self) -> np.ndarray:
        return self._raw.raw_image_visible

    @property
    def colors(self) -> np.ndarray:
        return self._raw.raw_colors_visible

    def _black_map(self) -> np.ndarray:
        return self.black_levels[self.colors]

    def _clipped_mosaic(self) -> np.ndarray:
        """Raw sites at or above 98% of (white - black_c) above black_c, compared in integers."""
        thresholds = np.ceil(self.black_levels + CLIP_FRACTION * (self.white_level - self.black_levels))
        mosaic = self.mosaic
        if self._raw.raw_pattern.shape != (2, 2):
            return mosaic >= thresholds[self.colors]
        pattern = self.colors[:2, :2]  # the visible area's own phase of the CFA
        clipped = np.empty(mosaic.shape, dtype=bool)
        for dy in range(2):
            for dx in range(2):
                np.greater_equal(mosaic[dy::2, dx::2], thresholds[pattern[dy, dx]], out=clipped[dy::2, dx::2])
        return clipped

    def subtract_dark(self, dark: RawFile) -> None:
        """Subtract a dark frame's signal (dark - black) from this file's mosaic, in place, clipped at black."""
        if dark.mosaic.shape != self.mosaic.shape or not np.array_equal(dark._raw.raw_pattern, self._raw.raw_pattern):
            raise RawDecodeError(
                f"dark frame {dark.name!r} does not match: sensor {dark.mosaic.shape} vs {self.mosaic.shape}"
            )
        black = dark._black_map()
        signal = self.mosaic.astype(np.float32) - np.maximum(dark.mosaic.astype(np.float32) - black, 0)
        self._saturated = self._clipped_mosaic()  # saturation belongs to the exposure, not to its dark
        self.mosaic[...] = np.clip(np.rint(signal), 0, 65535).astype(np.uint16)

    def decode(self, demosaic: str, *, scale: float = 1.0) -> LinearImage:
        """The linear image times `scale` (the exposure normalisation, folded into the one float pass)."""
        if demosaic not in DEMOSAIC_MODES:
            raise ValueError(f"demosaic {demosaic!r}: expected one of {', '.join(DEMOSAIC_MODES)}")
        clipped = self._saturated if self._saturated is not None else self._clipped_mosaic()
        level_range = self.white_level - float(self.black_levels.min())
        if demosaic == "full":
            # LibRaw clips values below black to 0, which biases dark, noisy patches upward. A pedestal
            # added to the mosaic first keeps that noise, and comes off again in float (demosaicing
            # carries a constant through). It stays under 2% of the range, inside the clip threshold.
            pedestal = int(min(256, 0.01 * (self.white_level - float(self.black_levels.max()))))
            mosaic = self.mosaic
            np.minimum(mosaic, 65535 - pedestal, out=mosaic)
            mosaic += np.uint16(pedestal)
            try:
                out = self._raw.postprocess(**LINEAR_POSTPROCESS)
            except rawpy.LibRawError as error:
                raise RawDecodeError(_describe_libraw_error(error)) from None
            finally:
                mosaic -= np.uint16(pedestal)
            rgb = np.empty(out.shape, dtype=np.float32)
            np.multiply(out, np.float32(scale / 65535.0), out=rgb, casting="unsafe")
            rgb -= np.float32(scale * pedestal / level_range)
            mask = _dilate(clipped, _FULL_CLIP_RADIUS)[: rgb.shape[0], : rgb.shape[1]]
            return LinearImage(rgb=rgb, clipped=mask)
        return self._decode_half(clipped, np.float32(scale / level_range))

    def _decode_half(self, clipped: np.ndarray, factor: np.float32) -> LinearImage:
        if self._raw.raw_pattern.shape != (2, 2):
            raise RawDecodeError(
                f"half demosaic needs a 2x2 Bayer CFA, this sensor's is {self._raw.raw_pattern.shape}; use --demosaic full"
            )
        height, width = (self.mosaic.shape[0] // 2) * 2, (self.mosaic.shape[1] // 2) * 2
        pattern = self.colors[:2, :2]  # the visible area's own phase of the CFA
        blocks = self.mosaic[:height, :width].reshape(height // 2, 2, width // 2, 2)
        rgb = np.empty((height // 2, width // 2, 3), dtype=np.float32)
        greens = []
        for dy in range(2):
            for dx in range(2):
                colour = int(pattern[dy, dx])
                # Below-black values are noise around zero: kept, so that dark means stay unbiased.
                plane = blocks[:, dy, :, dx].astype(np.float32) - self.black_levels[colour]
                if colour in (1, 3):
                    greens.append(plane)
                else:
                    np.multiply(plane, factor, out=rgb[..., colour])
        np.multiply(greens[0] + greens[1], factor * np.float32(0.5), out=rgb[..., 1])
        mask = clipped[:height, :width].reshape(height // 2, 2, width // 2, 2).any(axis=(1, 3))
        return LinearImage(rgb=rgb, clipped=mask)


def _dilate(mask: np.ndarray, radius: int) -> np.ndarray:
    """Binary dilation by a (2r+1)^2 square, separably."""
    out = mask.copy()
    for _ in range(radius):
        grown = out.copy()
        grown[1:] |= out[:-1]
        grown[:-1] |= out[1:]
        out = grown
    for _ in range(radius):
        grown = out.copy()
        grown[:, 1:] |= out[:, :-1]
        grown[:, :-1] |= out[:, 1:]
        out = grown
    return out
