"""The exposure tags of a TIFF-based raw file (DNG, CR2, NEF, ARW, PEF, ...) as the file writes them.

LibRaw reads a rational with a zero denominator as its numerator (ExposureTime
1/0 becomes 1 s, FNumber 8/0 f/8), so ingest reads the three tags itself to
tell such a value from a real one: ExposureTime (33434), FNumber (33437) and
ISOSpeedRatings (34855), from the EXIF sub-IFD (34665), else from IFD0. A file
that is not TIFF-structured, or whose directories are damaged, gives nothing
here, and LibRaw's reading stands alone.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

_EXIF_IFD = 34665
TAGS = {33434: "ExposureTime", 33437: "FNumber", 34855: "ISO"}
# TIFF field types: (struct format, bytes per value); rationals are two 4-byte integers.
_TYPES = {3: ("H", 2), 4: ("I", 4), 5: ("II", 8), 8: ("h", 2), 9: ("i", 4), 10: ("ii", 8), 11: ("f", 4), 12: ("d", 8),
          13: ("I", 4)}  # fmt: skip
_MAX_ENTRIES = 4096  # a sane directory; more is damage


@dataclass(frozen=True)
class TagValue:
    """One tag's first value as written: `text` ("1/0", "-1/100", "65535") and its number (None: a zero
    denominator, which has none)."""

    name: str
    text: str
    value: float | None

    @property
    def usable(self) -> bool:
        return self.value is not None and math.isfinite(self.value) and self.value > 0


def _entries(data: bytes, order: str, offset: int) -> dict[int, tuple[int, int, int]]:
    """tag -> (type, count, the offset of its value) of the directory at `offset`."""
    (count,) = struct.unpack_from(order + "H", data, offset)
    if count > _MAX_ENTRIES:
        raise ValueError("implausible directory")
    entries = {}
    for index in range(count):
        tag, kind, number, _ = struct.unpack_from(order + "HHII", data, offset + 2 + 12 * index)
        if kind not in _TYPES or number < 1:
            continue
        size = _TYPES[kind][1] * number
        value_at = offset + 2 + 12 * index + 8
        if size > 4:
            (value_at,) = struct.unpack_from(order + "I", data, value_at)
        entries[tag] = (kind, number, value_at)
    return entries


def _first_value(data: bytes, order: str, name: str, kind: int, at: int) -> TagValue:
    fmt, _ = _TYPES[kind]
    values = struct.unpack_from(order + fmt, data, at)
    if kind in (5, 10):
        numerator, denominator = values
        return TagValue(name, f"{numerator}/{denominator}", numerator / denominator if denominator else None)
    number = values[0]
    return TagValue(name, f"{number:g}", float(number))


def exposure_tags(data: bytes) -> dict[str, TagValue]:
    """ExposureTime, FNumber and ISO as the file writes them (the EXIF sub-IFD's over IFD0's), by name; empty
    when the file is not TIFF-structured or its directories cannot be followed."""
    order = {b"II": "<", b"MM": ">"}.get(data[:2])
    if order is None or len(data) < 8 or struct.unpack_from(order + "H", data, 2)[0] != 42:
        return {}
    found: dict[str, TagValue] = {}
    try:
        (ifd0,) = struct.unpack_from(order + "I", data, 4)
        directories = [_entries(data, order, ifd0)]
        pointer = directories[0].get(_EXIF_IFD)
        if pointer is not None:
            (exif,) = struct.unpack_from(order + "I", data, pointer[2])
            directories.append(_entries(data, order, exif))
        for entries in directories:  # the EXIF sub-IFD last, so that its values win
            for tag, name in TAGS.items():
                if tag in entries:
                    kind, _, at = entries[tag]
                    found[name] = _first_value(data, order, name, kind, at)
    except (struct.error, ValueError):
        return {}
    return found
