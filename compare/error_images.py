"""Error images of a comparison, stored as objects beside its metrics.

- `relative`: |render - photo| / (photo + epsilon m) per channel, linear (the
  viewer's exposure control scales it like any linear image);
- `false_colour`: the signed relative error of luminance through a diverging
  map, blue = render darker, red = render brighter, saturating at ±50%;
- `flip`: the HDR-FLIP map through magma.

The last two are display-referred (sRGB-encoded values): the viewer shows them
as they are, without exposure.
"""

from __future__ import annotations

import numpy as np

from configuration.vocabulary import ERROR_IMAGE_SCALES, REC709_LUMINANCE

FALSE_COLOUR, FLIP = ERROR_IMAGE_SCALES["false_colour"], ERROR_IMAGE_SCALES["flip"]  # their maps and ranges
FALSE_COLOUR_RANGE = FALSE_COLOUR.high
_LUMINANCE = np.array(REC709_LUMINANCE)


def _colormap(name: str, values: np.ndarray) -> np.ndarray:
    import matplotlib

    return np.asarray(matplotlib.colormaps[name](np.clip(values, 0.0, 1.0))[..., :3], dtype=np.float32)


def error_images(photo: np.ndarray, render: np.ndarray, usable: np.ndarray, flip_error: np.ndarray,
                 *, epsilon: float) -> dict[str, np.ndarray]:  # fmt: skip
    """name -> H x W x 3 float32 image; pixels outside `usable` are 0 (black)."""
    photo, render = np.asarray(photo, dtype=np.float64), np.asarray(render, dtype=np.float64)
    floor = max(epsilon * float(np.abs(photo[usable]).mean()), 1e-30) if usable.any() else 1e-30
    relative = np.abs(render - photo) / (np.abs(photo) + floor)
    lum_photo, lum_render = photo @ _LUMINANCE, render @ _LUMINANCE
    signed = (lum_render - lum_photo) / (np.abs(lum_photo) + floor)
    false_colour = _colormap(FALSE_COLOUR.colormap, (signed - FALSE_COLOUR.low) / (FALSE_COLOUR.high - FALSE_COLOUR.low))
    flip = _colormap(FLIP.colormap, (flip_error - FLIP.low) / (FLIP.high - FLIP.low))
    mask = usable[..., None]
    return {
        "relative": np.ascontiguousarray(np.where(mask, relative, 0.0), dtype=np.float32),
        "false_colour": np.ascontiguousarray(np.where(mask, false_colour, 0.0), dtype=np.float32),
        "flip": np.ascontiguousarray(np.where(mask, flip, 0.0), dtype=np.float32),
    }
