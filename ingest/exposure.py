"""Exposure normalisation: scale every photograph to the session's reference exposure.

k = (ISO_ref / ISO) * (t_ref / t) * (N / N_ref)^2: sensor signal is proportional
to ISO gain, shutter time, and the aperture's area (1 / N^2).

The exposure comes from the file's metadata, completed by the shot's
`[shots.exposure]`; a file's value that is no number > 0 (a negative SRATIONAL,
a zero denominator) is not used: the manifest's stands in for it, or the shot
fails naming the tag. A value outside what cameras do (`PLAUSIBLE`) is used,
with a warning.
"""

from __future__ import annotations

from ingest.manifest import Exposure, ExposureOverride
from ingest.raw_decode import RawExposure

# What cameras and lenses do (wider than any lab needs); outside it a value is used, with a warning.
PLAUSIBLE = {"iso": (25.0, 102400.0), "exposure_s": (1 / 32000, 3600.0), "f_number": (0.95, 128.0)}
_ISO_TAG_MAXIMUM = 65535  # EXIF ISOSpeedRatings is a SHORT: cameras write 65535 when the ISO does not fit
_KEYS = ("iso", "exposure_s", "f_number")


def exposure_scale(exposure: Exposure, reference: Exposure) -> float:
    """The factor that brings a photograph taken at `exposure` to `reference`."""
    return (
        (reference.iso / exposure.iso)
        * (reference.exposure_s / exposure.exposure_s)
        * (exposure.f_number / reference.f_number) ** 2
    )


def resolve_exposure(from_file: RawExposure, from_manifest: ExposureOverride) -> Exposure:
    """The file's metadata, completed by the manifest; ValueError names what neither gives."""
    return checked_exposure(from_file, from_manifest)[0]


def checked_exposure(from_file: RawExposure, from_manifest: ExposureOverride) -> tuple[Exposure, tuple[str, ...]]:
    """(the exposure, its warnings): the file's values, completed by the manifest's, which also stands in for
    a file's value that is unusable. ValueError, one line, names each field neither gives usably."""
    invalid = dict(from_file.invalid)
    resolved, missing, unusable, notes = {}, [], [], []
    for key in _KEYS:
        value = getattr(from_file, key) or getattr(from_manifest, key)
        if key in invalid:
            if value is None:
                unusable.append(
                    f"the file's {invalid[key]}: give {key} under the shot's [shots.exposure] in session.toml"
                )
            else:
                notes.append(f"the file's {invalid[key]}: [shots.exposure] {key} used")
        elif value is None:
            missing.append(key)
        resolved[key] = value
    if missing:
        unusable.append(f"no {', '.join(missing)} in the file's metadata; add them under the shot's [shots.exposure]"
                        " in session.toml")  # fmt: skip
    if unusable:
        raise ValueError("; ".join(unusable))
    exposure = Exposure(**resolved)
    return exposure, (*notes, *implausible(exposure))


def implausible(exposure: Exposure) -> list[str]:
    """What of `exposure` lies outside what cameras do (`PLAUSIBLE`), one phrase each."""
    shown = {"iso": f"ISO {exposure.iso:g}", "exposure_s": f"exposure time {exposure.exposure_s:.3g} s",
             "f_number": f"f/{exposure.f_number:g}"}  # fmt: skip
    ranges = {"iso": "ISO {:g} to {:g}", "exposure_s": "{:.3g} s to {:g} s", "f_number": "f/{:g} to f/{:g}"}
    found = []
    for key in _KEYS:
        low, high = PLAUSIBLE[key]
        value = getattr(exposure, key)
        if key == "iso" and value == _ISO_TAG_MAXIMUM:
            found.append(
                f"ISO {value:g} is the EXIF tag's largest value, which cameras write when the ISO does not fit"
            )
        elif not low <= value <= high:
            found.append(f"{shown[key]} is outside the plausible {ranges[key].format(low, high)}")
    return found
