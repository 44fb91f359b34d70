"""Write real, minimal DNG files from a Bayer mosaic (test fixtures, the demo session).

No sample raw files can be downloaded, so swatchlab writes its own: uncompressed
16-bit CFA data with the tags LibRaw needs to decode it exactly as a camera's
file (CFA pattern, 2x2 black levels, white level, ColorMatrix1, AsShotNeutral)
and exposure metadata in the EXIF sub-IFD, the only place LibRaw reads ISO.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

CFA_COLOUR_INDEX = {"R": 0, "G": 1, "B": 2}
CFA_PATTERNS = ("RGGB", "BGGR", "GRBG", "GBRG")

_BYTE, _ASCII, _SHORT, _LONG, _RATIONAL, _UNDEFINED, _SRATIONAL = 1, 2, 3, 4, 5, 7, 10
_TYPE_FORMAT = {_BYTE: "B", _UNDEFINED: "B", _SHORT: "H", _LONG: "I", _RATIONAL: "I", _SRATIONAL: "i"}

# A plausible XYZ->camera matrix (DNG ColorMatrix1), D65 calibration illuminant.
DEFAULT_COLOR_MATRIX = (
    (0.6722, -0.0635, -0.0963),
    (-0.4287, 1.2460, 0.2028),
    (-0.0908, 0.2162, 0.5668),
)


@dataclass(frozen=True)
class TagRational:
    """A TIFF rational written exactly as given, bad values included (a zero denominator; with `signed`, an
    SRATIONAL that may be negative): what a broken camera or tool writes, for tests of how ingest reads it."""

    numerator: int
    denominator: int
    signed: bool = False


@dataclass(frozen=True)
class DngExposure:
    """Exposure metadata written to the EXIF sub-IFD; None omits the tag. `exposure_s` and `f_number` are
    written as the nearest rational, or a `TagRational` as it is."""

    iso: int | None = 100
    exposure_s: float | TagRational | None = 0.01
    f_number: float | TagRational | None = 8.0


def cfa_channel_map(pattern: str) -> np.ndarray:
    """2x2 array of colour indices (0 R, 1 G, 2 B) for a CFA pattern name like 'RGGB'."""
    if pattern not in CFA_PATTERNS:
        raise ValueError(f"CFA pattern {pattern!r}: expected one of {', '.join(CFA_PATTERNS)}")
    return np.array([CFA_COLOUR_INDEX[c] for c in pattern], dtype=np.uint8).reshape(2, 2)


def _rational(value: float, signed: bool = False) -> tuple[int, int]:
    frac = Fraction(value).limit_denominator(1_000_000)
    num, den = frac.numerator, frac.denominator
    limit = 2**31 - 1 if signed else 2**32 - 1
    while abs(num) > limit or den > limit:
        num, den = num // 2, max(den // 2, 1)
    return num, den


class _Ifd:
    """One TIFF image file directory: tags collected, then laid out at an offset."""

    def __init__(self) -> None:
        self.entries: dict[int, tuple[int, list]] = {}

    def add(self, tag: int, kind: int, values) -> None:
        if kind == _ASCII:
            values = list(values.encode("ascii") + b"\0")
        elif not isinstance(values, (list, tuple)):
            values = [values]
        self.entries[tag] = (kind, list(values))

    def add_rationals(self, tag: int, values, signed: bool = False) -> None:
        flat = [part for v in values for part in _rational(v, signed)]
        self.entries[tag] = (_SRATIONAL if signed else _RATIONAL, flat)

    def add_exposure_value(self, tag: int, value: float | TagRational) -> None:
        if isinstance(value, TagRational):
            self.entries[tag] = (_SRATIONAL if value.signed else _RATIONAL, [value.numerator, value.denominator])
        else:
            self.add_rationals(tag, [value])

    def _value_bytes(self, kind: int, values: list) -> tuple[int, bytes]:
        if kind == _ASCII:
            return len(values), bytes(values)
        per = 2 if kind in (_RATIONAL, _SRATIONAL) else 1
        count = len(values) // per
        fmt = _TYPE_FORMAT[kind] * len(values)
        return count, struct.pack("<" + fmt, *values)

    def size(self) -> int:
        total = 2 + 12 * len(self.entries) + 4
        for kind, values in self.entries.values():
            _, data = self._value_bytes(kind, values)
            if len(data) > 4:
                total += len(data) + (len(data) & 1)
        return total

    def pack(self, offset: int) -> bytes:
        """The directory and its out-of-line values, placed at file offset `offset`."""
        head = struct.pack("<H", len(self.entries))
        extra = b""
        extra_offset = offset + 2 + 12 * len(self.entries) + 4
        for tag in sorted(self.entries):
            kind, values = self.entries[tag]
            count, data = self._value_bytes(kind, values)
            if len(data) <= 4:
                head += struct.pack("<HHI", tag, kind, count) + data.ljust(4, b"\0")
            else:
                head += struct.pack("<HHII", tag, kind, count, extra_offset + len(extra))
                extra += data + (b"\0" if len(data) & 1 else b"")
        return head + struct.pack("<I", 0) + extra


def _exif_ifd(exposure: DngExposure) -> _Ifd:
    """The EXIF sub-IFD: ExposureTime, FNumber, ISO (LibRaw reads a DNG's ISO only from here)."""
    exif = _Ifd()
    if exposure.exposure_s is not None:
        exif.add_exposure_value(33434, exposure.exposure_s)
    if exposure.f_number is not None:
        exif.add_exposure_value(33437, exposure.f_number)
    if exposure.iso is not None:
        exif.add(34855, _SHORT, [int(exposure.iso)])
    exif.add(36864, _UNDEFINED, list(b"0230"))  # ExifVersion
    return exif


def _dng_bytes(data: bytes, width: int, height: int, pattern: list[int], *, black_levels, white_level: int,
               exposure: DngExposure, color_matrix, as_shot_neutral, camera_model: str) -> bytes:  # fmt: skip
    """The whole file: header | image data | IFD0 (the DNG tags) | EXIF IFD."""
    exif = _exif_ifd(exposure)
    ifd0 = _Ifd()
    ifd0.add(254, _LONG, 0)
    ifd0.add(256, _LONG, width)
    ifd0.add(257, _LONG, height)
    ifd0.add(258, _SHORT, 16)
    ifd0.add(259, _SHORT, 1)
    ifd0.add(262, _SHORT, 32803)  # CFA
    ifd0.add(271, _ASCII, "swatchlab")
    ifd0.add(272, _ASCII, camera_model)
    ifd0.add(274, _SHORT, 1)
    ifd0.add(277, _SHORT, 1)
    ifd0.add(278, _LONG, height)
    ifd0.add(279, _LONG, len(data))
    ifd0.add(284, _SHORT, 1)
    ifd0.add(33421, _SHORT, [2, 2])
    ifd0.add(33422, _BYTE, pattern)
    ifd0.add(50706, _BYTE, [1, 4, 0, 0])
    ifd0.add(50707, _BYTE, [1, 1, 0, 0])
    ifd0.add(50708, _ASCII, camera_model)
    ifd0.add(50710, _BYTE, [0, 1, 2])
    ifd0.add(50711, _SHORT, 1)
    ifd0.add(50713, _SHORT, [2, 2])
    ifd0.add(50714, _LONG, [int(b) for b in black_levels])
    ifd0.add(50717, _LONG, int(white_level))
    ifd0.add_rationals(50721, [v for row in color_matrix for v in row], signed=True)
    ifd0.add_rationals(50728, list(as_shot_neutral))
    ifd0.add(50778, _SHORT, 21)  # D65
    # Offsets: header | image data | IFD0 | EXIF IFD. Placeholders first, sizes fixed.
    ifd0.add(273, _LONG, 0)
    ifd0.add(34665, _LONG, 0)
    data_offset = 8
    ifd0_offset = data_offset + len(data)
    ifd0_offset += ifd0_offset & 1
    exif_offset = ifd0_offset + ifd0.size()
    exif_offset += exif_offset & 1
    ifd0.add(273, _LONG, data_offset)
    ifd0.add(34665, _LONG, exif_offset)

    blob = bytearray(b"II*\0" + struct.pack("<I", ifd0_offset))
    blob += data
    blob += b"\0" * (ifd0_offset - len(blob))
    blob += ifd0.pack(ifd0_offset)
    blob += b"\0" * (exif_offset - len(blob))
    blob += exif.pack(exif_offset)
    return bytes(blob)


def write_dng(
    path: str | os.PathLike,
    mosaic: np.ndarray,
    *,
    cfa_pattern: str = "RGGB",
    black_levels: tuple[int, int, int, int] = (512, 512, 512, 512),
    white_level: int = 16383,
    exposure: DngExposure = DngExposure(),
    color_matrix=DEFAULT_COLOR_MATRIX,
    as_shot_neutral: tuple[float, float, float] = (0.5, 1.0, 0.7),
    camera_model: str = "swatchlab synthetic",
) -> Path:
    """Write `mosaic` (uint16, H x W, even sizes) as an uncompressed DNG; atomic (temp + rename).

    `black_levels` are per CFA position in row-major order of the 2x2 repeat
    (BlackLevelRepeatDim 2x2), `white_level` the saturation value.
    """
    mosaic = np.asarray(mosaic)
    if mosaic.ndim != 2 or mosaic.shape[0] % 2 or mosaic.shape[1] % 2:
        raise ValueError(f"mosaic: expected an H x W array with even sizes, got shape {mosaic.shape}")
    if mosaic.dtype != np.uint16:
        raise ValueError(f"mosaic: expected uint16, got {mosaic.dtype}")
    height, width = mosaic.shape
    pattern = cfa_channel_map(cfa_pattern).ravel().tolist()
    data = np.ascontiguousarray(mosaic, dtype="<u2").tobytes()

    blob = _dng_bytes(data, width, height, pattern, black_levels=black_levels, white_level=white_level,
                      exposure=exposure, color_matrix=color_matrix, as_shot_neutral=as_shot_neutral,
                      camera_model=camera_model)  # fmt: skip

    target = Path(path)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as handle:
        handle.write(blob)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, target)
    return target
