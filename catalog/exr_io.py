"""Linear float32 OpenEXR reading and writing, one scanline part, named channels."""

from __future__ import annotations

import os

import numpy as np
import OpenEXR

COMPRESSIONS = {
    "none": OpenEXR.NO_COMPRESSION,
    "zip": OpenEXR.ZIP_COMPRESSION,
    "zips": OpenEXR.ZIPS_COMPRESSION,
    "piz": OpenEXR.PIZ_COMPRESSION,
}


def write_exr(path: str | os.PathLike, channels: dict[str, np.ndarray], *, compression: str = "none",
              attributes: dict[str, str] | None = None) -> None:  # fmt: skip
    """Write `channels` (name -> H x W or H x W x 3 float32/float16 array) to `path`, with `attributes` as
    string attributes of the header (names not OpenEXR's own).

    An H x W x 3 array under the name "RGB" becomes the channels R, G, B.
    The write is not atomic; `ObjectStore` makes it so.
    """
    if compression not in COMPRESSIONS:
        raise ValueError(f"EXR compression {compression!r}: expected one of {', '.join(COMPRESSIONS)}")
    for name, array in channels.items():
        if array.dtype not in (np.float32, np.float16):
            raise ValueError(f"EXR channel {name!r}: expected float32 or float16, got {array.dtype}")
        if not array.flags.c_contiguous:
            raise ValueError(f"EXR channel {name!r}: expected a C-contiguous array")
    header = {"compression": COMPRESSIONS[compression], "type": OpenEXR.scanlineimage}
    for name, value in (attributes or {}).items():
        if name in header or not isinstance(value, str):
            raise ValueError(f"EXR attribute {name!r}: expected a string under a name of its own")
        header[name] = value
    # OpenEXR.File replaces the values of the dict it is given with Channel
    # objects; a copy keeps the caller's arrays (which another thread may be hashing).
    with OpenEXR.File(header, dict(channels)) as handle:
        handle.write(os.fspath(path))


def read_exr(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """The channels of an EXR file; R, G, B come back together as "RGB" (H x W x 3)."""
    with OpenEXR.File(os.fspath(path), separate_channels=False) as handle:
        return {name: np.ascontiguousarray(channel.pixels) for name, channel in handle.channels().items()}
