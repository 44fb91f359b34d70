"""Exposure normalisation: scale every photograph to the session's reference exposure.

k = (ISO_ref / ISO) * (t_ref / t) * (N / N_ref)^2: sensor signal is proportional
to ISO gain, shutter time, and the aperture's area (1 / N^2).
"""

from __future__ import annotations

from ingest.manifest import Exposure, ExposureOverride
from ingest.raw_decode import RawExposure


def exposure_scale(exposure: Exposure, reference: Exposure) -> float:
    """The factor that brings a photograph taken at `exposure` to `reference`."""
    return (
        (reference.iso / exposure.iso)
        * (reference.exposure_s / exposure.exposure_s)
        * (exposure.f_number / reference.f_number) ** 2
    )


def resolve_exposure(from_file: RawExposure, from_manifest: ExposureOverride) -> Exposure:
    """The file's metadata, completed by the manifest; ValueError names what neither gives."""
    resolved = {}
    missing = []
    for key in ("iso", "exposure_s", "f_number"):
        value = getattr(from_file, key) or getattr(from_manifest, key)
        if value is None:
            missing.append(key)
        resolved[key] = value
    if missing:
        raise ValueError(
            f"no {', '.join(missing)} in the file's metadata; add them under the shot's [shots.exposure] in session.toml"
        )
    return Exposure(**resolved)
