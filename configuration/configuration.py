"""The configuration of a shot: the geometry and light that a photograph and its renderings share.

Conventions: metres, a right-handed world with the apparatus' sample lying in
the z = 0 plane centred at the origin; angles in degrees at this edge (the
numerics convert to radians). Pixel coordinates are OpenCV's wherever a camera
matrix appears (x right, y down, pixel (0, 0)'s centre at (0, 0)); swatchlab's
projections into images (`render_backend.chart_scene.project_points`) put a
pixel's corner at 0, its centre at +0.5.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class CameraIntrinsics:
    """A lens as OpenCV's camera calibration models it, stated at a resolution (`width_px` x `height_px`):
    focal lengths `fx`, `fy` and principal point `cx`, `cy` in pixels (OpenCV's convention: pixel (0, 0)'s
    centre at (0, 0)), radial `k1 k2 k3` and tangential `p1 p2` distortion (OpenCV's order k1 k2 p1 p2 k3).

    Photographs are undistorted at ingest into the ideal pinhole of `undistorted_matrix`: the same principal
    point, square pixels of focal length `fx` (Mitsuba's perspective sensor has square pixels), no
    distortion. That pinhole is what renders and projections use."""

    fx: float
    fy: float
    cx: float
    cy: float
    width_px: int
    height_px: int
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0

    def __post_init__(self) -> None:
        problems = []
        if not (self.width_px >= 1 and self.height_px >= 1):
            problems.append(f"width_px x height_px {self.width_px} x {self.height_px}: expected at least 1 x 1")
        if not (self.fx > 0 and self.fy > 0):
            problems.append(f"fx {self.fx}, fy {self.fy}: focal lengths must be > 0 pixels")
        elif not 0.5 <= self.fy / self.fx <= 2.0:
            problems.append(f"fy / fx = {self.fy / self.fx:.3g}: a pixel aspect outside [0.5, 2] is no camera's")
        if not (-0.5 <= self.cx <= self.width_px - 0.5 and -0.5 <= self.cy <= self.height_px - 0.5):
            problems.append(f"principal point ({self.cx}, {self.cy}) lies off the {self.width_px} x"
                            f" {self.height_px} sensor")  # fmt: skip
        if problems:
            raise ValueError("; ".join(problems))

    @property
    def distortion(self) -> np.ndarray:
        """OpenCV's distortion vector (k1, k2, p1, p2, k3)."""
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3])

    @property
    def is_distorted(self) -> bool:
        """Whether photographs need resampling at ingest: a distortion coefficient, or non-square pixels."""
        return bool(np.any(self.distortion != 0.0) or self.fy != self.fx)

    def lens_matrix(self, resolution: tuple[int, int]) -> np.ndarray:
        """The lens's 3x3 camera matrix (fx, fy, cx, cy) for images of `resolution` (width, height): scaled
        from the stated resolution, pixel corners kept (a half-size image's pixel covers 2 x 2)."""
        sx, sy = resolution[0] / self.width_px, resolution[1] / self.height_px
        return np.array([[self.fx * sx, 0.0, (self.cx + 0.5) * sx - 0.5],
                         [0.0, self.fy * sy, (self.cy + 0.5) * sy - 0.5], [0.0, 0.0, 1.0]])  # fmt: skip

    def undistorted_matrix(self, resolution: tuple[int, int]) -> np.ndarray:
        """The camera matrix of the undistorted photograph (and of renders) at `resolution`: fy = fx."""
        matrix = self.lens_matrix(resolution)
        matrix[1, 1] = matrix[0, 0] * (resolution[1] / self.height_px) / (resolution[0] / self.width_px)
        return matrix

    def fov_deg(self) -> float:
        """The horizontal field of view of the undistorted pinhole."""
        return math.degrees(2.0 * math.atan(self.width_px / (2.0 * self.fx)))


@dataclass(frozen=True)
class Camera:
    """A pinhole camera: pose by position/target/up, horizontal field of view; optionally a calibrated lens
    (`intrinsics`: focal lengths, principal point, distortion), whose pinhole then sets the view."""

    position: Vec3
    target: Vec3
    up: Vec3
    fov_deg: float
    intrinsics: CameraIntrinsics | None = None

    def pinhole_matrix(self, resolution: tuple[int, int]) -> np.ndarray:
        """The 3x3 camera matrix (OpenCV's pixel convention) that renders and projections use at `resolution`:
        the intrinsics' undistorted pinhole, else the field of view with the principal point centred."""
        if self.intrinsics is not None:
            return self.intrinsics.undistorted_matrix(resolution)
        width, height = resolution
        focal = width / (2.0 * math.tan(math.radians(self.fov_deg) / 2.0))
        return np.array([[focal, 0.0, width / 2 - 0.5], [0.0, focal, height / 2 - 0.5], [0.0, 0.0, 1.0]])

    def ray_directions(self, resolution: tuple[int, int], pixels_px: np.ndarray) -> np.ndarray:
        """Unit world directions (... x 3) of the rays through image points `pixels_px` (... x 2, x right, y
        down, a pixel's corner at 0 and its centre at +0.5) of the pinhole at `resolution`."""
        matrix = self.pinhole_matrix(resolution)
        pixels = np.asarray(pixels_px, float)
        camera = np.stack([(pixels[..., 0] - 0.5 - matrix[0, 2]) / matrix[0, 0],
                           (pixels[..., 1] - 0.5 - matrix[1, 2]) / matrix[1, 1], np.ones(pixels.shape[:-1])], axis=-1)  # fmt: skip
        rotation, _ = self.world_to_camera()
        directions = camera @ rotation
        return directions / np.linalg.norm(directions, axis=-1, keepdims=True)

    def world_to_camera(self) -> tuple[np.ndarray, np.ndarray]:
        """(R, t) with x_camera = R @ x_world + t in OpenCV's camera frame (x right, y down, z forward)."""
        position, forward, right, up = self.basis()
        rotation = np.array([right, -up, forward])
        return rotation, -rotation @ position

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

    @property
    def back_lit(self) -> bool:
        """The light stands under the sample's plane (z < 0): the camera sees the light the fabric transmits."""
        return self.light.position[2] < 0

    def pixel_footprint_m(self, width: int) -> float:
        """The width one pixel of an image `width` pixels wide sees at the sample's centre (the origin), across
        the line of sight: distance x 2 tan(fov / 2) / width, the field of view horizontal. Along a tilted
        sample's slope a pixel sees more (by 1 / cos of the tilt), so a yarn spans fewer pixels there; the yarn
        scale takes the larger count (it averages the fibers away along both axes, and its spectrum band then
        reaches down to either period)."""
        distance = math.dist(self.camera.position, (0.0, 0.0, 0.0))
        return distance * 2.0 * math.tan(math.radians(self.camera.fov_deg) / 2.0) / width

    def yarn_period_px(self, width: int, spacing_m: float) -> float:
        """One yarn period (`spacing_m`) in pixels of an image `width` pixels wide, at the sample's centre: the
        scale of the fit's yarn-scale loss and of the comparison's yarn-scale metrics."""
        return spacing_m / self.pixel_footprint_m(width)

    def to_dict(self) -> dict:
        data = asdict(self)
        if self.camera.intrinsics is None:
            del data["camera"]["intrinsics"]  # as before intrinsics existed: the render jobs' keys stay
        return data

    @classmethod
    def from_dict(cls, data: dict) -> Configuration:
        def vec(v):
            return tuple(float(x) for x in v)

        camera_data = dict(data["camera"])
        intrinsics = camera_data.pop("intrinsics", None)
        camera = Camera(**{k: vec(v) if isinstance(v, list | tuple) else v for k, v in camera_data.items()},
                        intrinsics=CameraIntrinsics(**intrinsics) if intrinsics else None)  # fmt: skip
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
