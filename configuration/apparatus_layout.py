"""A gonioreflectometer's layout of shots: where the light and the camera stand for each configuration of a
material, in the apparatus' angles over the sample's centre (degrees; a negative light elevation lies under the
sample, which is then seen through it: transmission).

Each split (fit, held-out) is its own stratified sequence: light elevations uniform in solid angle over the
front-lit band, then over the back-lit band (`BACK_LIT_SHARE` of the shots), azimuths along the golden angle,
the camera's elevations taken in turn; the held-out azimuths start `HOLDOUT_AZIMUTH_OFFSET_DEG` further round, so
no held-out light repeats a fit one. The truth-recovery benchmark and the demo session both lay their shots out so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

FRONT_LIT_ELEVATIONS_DEG = (80.0, 10.0)  # (from, to): the band above the sample, its lowest light grazing
BACK_LIT_ELEVATIONS_DEG = (-10.0, -70.0)  # the band under it
BACK_LIT_SHARE = 1.0 / 3.0
GOLDEN_ANGLE_DEG = 180.0 * (3.0 - math.sqrt(5.0))
HOLDOUT_AZIMUTH_OFFSET_DEG = 45.0


@dataclass(frozen=True)
class ApparatusShot:
    """One configuration of the layout: the camera's elevation (its azimuth is the apparatus' fixed arm) and the
    light's azimuth and elevation, degrees."""

    camera_elevation_deg: float
    light_azimuth_deg: float
    light_elevation_deg: float

    @property
    def back_lit(self) -> bool:
        return self.light_elevation_deg < 0

    def light_position(self, distance_m: float) -> tuple[float, float, float]:
        """The light `distance_m` from the sample's centre (x towards azimuth 0, z up)."""
        return direction(self.light_azimuth_deg, self.light_elevation_deg, distance_m)


def direction(azimuth_deg: float, elevation_deg: float, length: float = 1.0) -> tuple[float, float, float]:
    """The vector of `length` at `azimuth_deg` round z from x and `elevation_deg` above the x-y plane.

    >>> [round(v, 6) for v in direction(90.0, 30.0, 2.0)]
    [0.0, 1.732051, 1.0]
    """
    a, b = math.radians(azimuth_deg), math.radians(elevation_deg)
    return (length * math.cos(b) * math.cos(a), length * math.cos(b) * math.sin(a), length * math.sin(b))


def _split(count: int, azimuth_offset_deg: float, camera_elevations_deg: tuple[float, ...]) -> list[ApparatusShot]:
    shots = []
    for k in range(count):
        u = (k + 0.5) / count
        front = u < 1.0 - BACK_LIT_SHARE
        start, end = FRONT_LIT_ELEVATIONS_DEG if front else BACK_LIT_ELEVATIONS_DEG
        t = u / (1.0 - BACK_LIT_SHARE) if front else (u - (1.0 - BACK_LIT_SHARE)) / BACK_LIT_SHARE
        s_start, s_end = math.sin(math.radians(start)), math.sin(math.radians(end))
        elevation = math.degrees(math.asin(s_start + t * (s_end - s_start)))  # uniform in sin: equal solid angle
        azimuth = (azimuth_offset_deg + k * GOLDEN_ANGLE_DEG) % 360.0
        camera = camera_elevations_deg[k % len(camera_elevations_deg)]
        shots.append(ApparatusShot(camera, round(azimuth, 3), round(elevation, 3)))
    return shots


def gonioreflectometer_layout(fit_shots: int, holdout_shots: int,
                              camera_elevations_deg: tuple[float, ...]) -> dict[str, list[ApparatusShot]]:  # fmt: skip
    """{"fit": shots, "holdout": shots}, deterministic: each split on its own stratified sequence (so each has
    back-lit shots and every camera elevation once it has as many shots), the held-out azimuths turned by
    HOLDOUT_AZIMUTH_OFFSET_DEG from the fit's."""
    for name, count in (("fit", fit_shots), ("holdout", holdout_shots)):
        if count < 2:
            raise ValueError(f"{name} shots {count}: expected at least 2 (one lit from above, one from below)")
    if not camera_elevations_deg or not all(0.0 < e < 90.0 for e in camera_elevations_deg):
        raise ValueError(f"camera elevations {camera_elevations_deg}: expected one or more in (0, 90) degrees")
    return {"fit": _split(fit_shots, 0.0, camera_elevations_deg),
            "holdout": _split(holdout_shots, HOLDOUT_AZIMUTH_OFFSET_DEG, camera_elevations_deg)}  # fmt: skip
