"""The configuration of a shot: the geometry and light that a photograph and its renderings share.

Conventions: metres, a right-handed world with the apparatus' sample lying in
the z = 0 plane centred at the origin; angles in degrees at this edge (the
numerics convert to radians).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Camera:
    """A pinhole camera: pose by position/target/up, horizontal field of view."""

    position: Vec3
    target: Vec3
    up: Vec3
    fov_deg: float

    def basis(self):
        """(position, forward, right, up) as numpy vectors: the camera's orthonormal frame, right = forward x up."""
        position, target, up = (np.asarray(v, float) for v in (self.position, self.target, self.up))
        forward = (target - position) / np.linalg.norm(target - position)
        right = np.cross(forward, up)
        right /= np.linalg.norm(right)
        return position, forward, right, np.cross(right, forward)

    @staticmethod
    def fov_from_focal_length(focal_length_mm: float, sensor_width_mm: float) -> float:
        """Horizontal field of view of a lens on a sensor of this width."""
        return math.degrees(2.0 * math.atan(sensor_width_mm / (2.0 * focal_length_mm)))


@dataclass(frozen=True)
class Spectrum:
    """A light's spectral power distribution: 'd65', 'blackbody' at `kelvin`, or 'tabulated' samples."""

    kind: str
    kelvin: float | None = None
    wavelengths_nm: tuple[float, ...] = ()
    values: tuple[float, ...] = ()


@dataclass(frozen=True)
class Light:
    """A point light at `position` with radiant intensity `intensity_w_sr` and a spectrum."""

    position: Vec3
    spectrum: Spectrum
    intensity_w_sr: float = 1.0


@dataclass(frozen=True)
class SamplePlacement:
    """The fabric sample: a `size_m` rectangle in z = 0 centred at the origin, rotated about z."""

    size_m: tuple[float, float]
    rotation_deg: float = 0.0


@dataclass(frozen=True)
class ChartPlacement:
    """A ColorChecker on the apparatus: its centre, rotation about z, size, optional hand-placed corners."""

    center_m: Vec3
    rotation_deg: float
    size_m: tuple[float, float]
    reference: str
    corners_px: tuple[tuple[float, float], ...] | None = None


@dataclass(frozen=True)
class Configuration:
    """A shot's resolved camera, light and placement: what a render of the shot must reproduce."""

    camera: Camera
    light: Light
    sample: SamplePlacement | None = None
    chart: ChartPlacement | None = None

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> Configuration:
        def vec(v):
            return tuple(float(x) for x in v)

        camera = Camera(**{k: vec(v) if isinstance(v, list | tuple) else v for k, v in data["camera"].items()})
        light_data = data["light"]
        spectrum = light_data["spectrum"]
        light = Light(
            position=vec(light_data["position"]),
            spectrum=Spectrum(
                kind=spectrum["kind"],
                kelvin=spectrum["kelvin"],
                wavelengths_nm=vec(spectrum["wavelengths_nm"]),
                values=vec(spectrum["values"]),
            ),
            intensity_w_sr=light_data["intensity_w_sr"],
        )
        sample = data.get("sample")
        chart = data.get("chart")
        return cls(
            camera=camera,
            light=light,
            sample=SamplePlacement(size_m=vec(sample["size_m"]), rotation_deg=sample["rotation_deg"])
            if sample
            else None,
            chart=ChartPlacement(
                center_m=vec(chart["center_m"]),
                rotation_deg=chart["rotation_deg"],
                size_m=vec(chart["size_m"]),
                reference=chart["reference"],
                corners_px=tuple(vec(c) for c in chart["corners_px"]) if chart["corners_px"] else None,
            )
            if chart
            else None,
        )
