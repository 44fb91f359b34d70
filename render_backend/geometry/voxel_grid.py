"""Fibers as voxel grids for the volume models: extinction, fiber volume fraction, and orientation per voxel.

`voxelise(fibers, voxel_size_m)` walks every fiber's centreline (the polyline
through its control points) in steps of at most a quarter voxel and adds, to
the voxel each step falls in,

- its projected cross-section at normal incidence, 2 r ds: the grid's
  `sigma_t` is that sum over the voxel's volume (1/m). A ray crossing the
  voxel at angle theta to a fiber meets 2 r ds sin(theta) of it, so the volume
  models scale `sigma_t` by sqrt(1 - (w.t)^2) (the microflake mechanism);
- its volume, pi r^2 ds: `volume_fraction` (informational, and what CT scans
  give; `from_density` converts back);
- its direction's outer product, weighted by 2 r ds: the voxel's orientation
  is the principal eigenvector of that tensor (sign-free: t and -t count alike).

A voxel no fiber crosses has sigma_t 0 and orientation (0, 0, 0); the volume
models then use an isotropic phase function there (it scatters nothing anyway,
but CT grids can hold density without a usable direction).

Arrays are indexed [z, y, x] (x fastest in memory), as Mitsuba's grids are.

Scanned grids (`ScannedFabric`, a material's `density_grid` in the manifest)
are in the sample's own frame, like traced fibers: metres, the sample centred
at the origin with its top near z = 0. A render keeps only the voxels over the
part of the sample the camera sees (`VoxelGrid.cropped`) and turns the box
with the sample (`VoxelGrid.rotated`); the scan keeps its own voxel size.
"""

from __future__ import annotations

import math
import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from render_backend.geometry.fabric_geometry import Fibers, Region

_STEP_PER_VOXEL = 4


@dataclass(frozen=True)
class VoxelGrid:
    """A box of voxels: `origin` (its min corner, m), cubic voxels of `voxel_size_m`, and per voxel
    sigma_t (1/m at normal incidence), the fiber volume fraction, and a unit orientation (or 0). The box
    is turned by `rotation_deg` about the world's z axis (a scan on a rotated sample); orientations are
    world directions."""

    origin: np.ndarray
    voxel_size_m: float
    sigma_t: np.ndarray  # (Z, Y, X) float32
    volume_fraction: np.ndarray  # (Z, Y, X) float32
    orientation: np.ndarray  # (Z, Y, X, 3) float32
    rotation_deg: float = 0.0

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.sigma_t.shape)

    @property
    def extent_m(self) -> np.ndarray:
        """The box's size (x, y, z) in metres."""
        z, y, x = self.shape
        return np.array([x, y, z], dtype=np.float64) * self.voxel_size_m

    @property
    def nbytes(self) -> int:
        return self.sigma_t.nbytes + self.volume_fraction.nbytes + self.orientation.nbytes

    @property
    def occupied(self) -> int:
        return int((self.sigma_t > 0).sum())

    def cropped(self, region: Region) -> VoxelGrid:
        """The voxels whose x-y footprint meets `region` (the unrotated box's frame); at least one voxel
        remains (empty when nothing overlaps), so the result is always a grid."""
        _, y, x = self.shape
        lo = np.floor((np.array([region.x0, region.y0]) - self.origin[:2]) / self.voxel_size_m).astype(int)
        hi = np.ceil((np.array([region.x1, region.y1]) - self.origin[:2]) / self.voxel_size_m).astype(int)
        x0, y0 = (int(v) for v in np.clip(lo, 0, [x - 1, y - 1]))
        x1, y1 = (max(int(h), start + 1) for h, start in zip(np.clip(hi, 1, [x, y]), (x0, y0), strict=True))
        window = (slice(None), slice(y0, y1), slice(x0, x1))
        origin = self.origin + np.array([x0, y0, 0]) * self.voxel_size_m
        return VoxelGrid(origin, self.voxel_size_m, self.sigma_t[window].copy(), self.volume_fraction[window].copy(),
                         self.orientation[window].copy(), self.rotation_deg)  # fmt: skip

    def rotated(self, rotation_deg: float) -> VoxelGrid:
        """Turned about z with its fibers (the sample rotated on the apparatus), as `Fibers.rotated`."""
        angle = math.radians(rotation_deg)
        c, s = math.cos(angle), math.sin(angle)
        turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=np.float32)
        return VoxelGrid(self.origin, self.voxel_size_m, self.sigma_t, self.volume_fraction,
                         np.ascontiguousarray(self.orientation @ turn.T), self.rotation_deg + rotation_deg)  # fmt: skip

    @classmethod
    def from_density(cls, volume_fraction: np.ndarray, orientation: np.ndarray, *, origin, voxel_size_m: float,
                     fiber_radius_m: float) -> VoxelGrid:  # fmt: skip
        """A grid from scanned data (a CT's fiber volume fraction and direction per voxel, [z, y, x]):
        sigma_t = 2 f / (pi r) for fibers of radius r. Directions are normalised; zero stays zero."""
        density = np.asarray(volume_fraction, dtype=np.float64)
        directions = np.asarray(orientation, dtype=np.float64)
        if density.ndim != 3:
            raise ValueError(f"density grid: expected 3 dimensions [z, y, x], got shape {density.shape}")
        if directions.shape != (*density.shape, 3):
            raise ValueError(f"orientation grid: expected shape {(*density.shape, 3)}, got {directions.shape}")
        if not np.isfinite(density).all() or (density < 0).any():
            raise ValueError("density grid: values must be finite and >= 0")
        if not (fiber_radius_m > 0 and voxel_size_m > 0):
            raise ValueError("fiber radius and voxel size must be > 0")
        norm = np.linalg.norm(directions, axis=-1, keepdims=True)
        unit = np.where(norm > 1e-12, directions / np.maximum(norm, 1e-12), 0.0)
        return cls(np.asarray(origin, dtype=np.float64), float(voxel_size_m),
                   (2.0 * density / (math.pi * fiber_radius_m)).astype(np.float32), density.astype(np.float32),
                   unit.astype(np.float32))  # fmt: skip


def _segments(fibers: Fibers) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(start, end, radius) of every centreline segment between consecutive control points of a fiber."""
    if len(fibers.points) < 2:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    keep = np.ones(len(fibers.points) - 1, dtype=bool)
    keep[(fibers.offsets[1:-1] - 1)] = False  # a fiber's last point does not join the next fiber's first
    first = np.flatnonzero(keep)
    radius = 0.5 * (fibers.radii[first] + fibers.radii[first + 1])
    return fibers.points[first], fibers.points[first + 1], radius


def voxelise(fibers: Fibers, voxel_size_m: float, *, bounds: tuple[np.ndarray, np.ndarray] | None = None) -> VoxelGrid:
    """The fibers' grid at `voxel_size_m`, over `bounds` (min, max corners) or the fibers' own box."""
    if not voxel_size_m > 0:
        raise ValueError(f"voxel size {voxel_size_m}: expected > 0")
    start, end, radius = _segments(fibers)
    length = np.linalg.norm(end - start, axis=1)
    valid = length > 0
    start, end, radius, length = start[valid], end[valid], radius[valid], length[valid]
    if bounds is None:
        if len(start) == 0:
            lo = hi = np.zeros(3)
        else:
            pad = radius.max() if len(radius) else 0.0
            lo = np.minimum(start.min(axis=0), end.min(axis=0)) - pad
            hi = np.maximum(start.max(axis=0), end.max(axis=0)) + pad
    else:
        lo, hi = (np.asarray(b, dtype=np.float64) for b in bounds)
    counts = np.maximum(1, np.ceil((hi - lo) / voxel_size_m).astype(int))  # x, y, z
    nx, ny, nz = (int(c) for c in counts)
    total = nx * ny * nz
    steps = np.maximum(1, np.ceil(length * _STEP_PER_VOXEL / voxel_size_m).astype(np.int64))
    owner = np.repeat(np.arange(len(start)), steps)
    within = (np.arange(len(owner)) - np.repeat(np.cumsum(steps) - steps, steps) + 0.5) / steps[owner]
    direction = (end - start) / np.maximum(length, 1e-30)[:, None]
    positions = start[owner] + within[:, None] * (end - start)[owner]
    ds = (length / steps)[owner]
    cell = np.floor((positions - lo) / voxel_size_m).astype(np.int64)
    inside = np.all((cell >= 0) & (cell < counts), axis=1)
    cell, owner, ds = cell[inside], owner[inside], ds[inside]
    flat = (cell[:, 2] * ny + cell[:, 1]) * nx + cell[:, 0]
    r = radius[owner]
    cross = 2.0 * r * ds
    volume = voxel_size_m**3

    def accumulate(weights):
        return np.bincount(flat, weights=weights, minlength=total)

    sigma_t = accumulate(cross) / volume
    fraction = accumulate(math.pi * r * r * ds) / volume
    t = direction[owner]
    pairs = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
    tensor_parts = [accumulate(cross * t[:, i] * t[:, j]) for i, j in pairs]
    orientation = np.zeros((total, 3))
    occupied = np.flatnonzero(sigma_t > 0)
    if len(occupied):
        xx, yy, zz, xy, xz, yz = (part[occupied] for part in tensor_parts)
        tensors = np.stack([np.stack([xx, xy, xz], -1), np.stack([xy, yy, yz], -1), np.stack([xz, yz, zz], -1)], -2)
        _, vectors = np.linalg.eigh(tensors)
        orientation[occupied] = vectors[:, :, -1]  # the largest eigenvalue's vector
    shape = (nz, ny, nx)
    return VoxelGrid(
        origin=lo,
        voxel_size_m=float(voxel_size_m),
        sigma_t=sigma_t.reshape(shape).astype(np.float32),
        volume_fraction=fraction.reshape(shape).astype(np.float32),
        orientation=orientation.reshape((*shape, 3)).astype(np.float32),
    )


# -- Mitsuba's .vol grid files ---------------------------------------------------------------

_VOL_HEADER = struct.Struct("<3sBiiiii6f")


def write_vol(path: str | os.PathLike, data: np.ndarray, origin, voxel_size_m: float) -> Path:
    """A [z, y, x(, c)] float32 grid as Mitsuba's binary .vol (version 3, float32, its bounding box)."""
    data = np.asarray(data, dtype=np.float32)
    if data.ndim == 3:
        data = data[..., None]
    nz, ny, nx, channels = data.shape
    lo = np.asarray(origin, dtype=np.float64)
    hi = lo + np.array([nx, ny, nz]) * voxel_size_m
    target = Path(path)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as handle:
        handle.write(_VOL_HEADER.pack(b"VOL", 3, 1, nx, ny, nz, channels, *lo, *hi))
        handle.write(np.ascontiguousarray(data).tobytes())
    tmp.replace(target)
    return target


def read_vol(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(data [z, y, x, c] float32, bbox min, bbox max) of a Mitsuba .vol file (float32 encoding)."""
    raw = Path(path).read_bytes()
    if len(raw) < _VOL_HEADER.size:
        raise ValueError(f"{path}: too short for a .vol header")
    magic, version, encoding, nx, ny, nz, channels, *box = _VOL_HEADER.unpack_from(raw)
    if magic != b"VOL" or version != 3:
        raise ValueError(f"{path}: not a Mitsuba .vol file (version 3)")
    if encoding != 1:
        raise ValueError(f"{path}: encoding {encoding}; only float32 (1) is read")
    expected = nx * ny * nz * channels * 4
    body = raw[_VOL_HEADER.size :]
    if len(body) != expected:
        raise ValueError(f"{path}: {len(body)} bytes of data, the header says {nx}x{ny}x{nz}x{channels} floats")
    data = np.frombuffer(body, dtype="<f4").reshape(nz, ny, nx, channels)
    return data, np.array(box[:3]), np.array(box[3:])


def load_grids(density_path: str | os.PathLike, orientation_path: str | os.PathLike, *,
               fiber_radius_m: float) -> VoxelGrid:  # fmt: skip
    """A scanned grid from files: two Mitsuba .vol files (1 and 3 channels on the same box), or one .npz
    holding `density` [z, y, x], `orientation` [z, y, x, 3], `origin` (m) and `voxel_size_m` (NumPy arrays
    carry no box, so bare .npy files would lose where the scan lies)."""
    density_path, orientation_path = Path(density_path), Path(orientation_path)
    if density_path.suffix == ".npz":
        with np.load(density_path) as archive:
            return VoxelGrid.from_density(archive["density"], archive["orientation"], origin=archive["origin"],
                                          voxel_size_m=float(archive["voxel_size_m"]),
                                          fiber_radius_m=fiber_radius_m)  # fmt: skip
    density, lo, hi = read_vol(density_path)
    orientation, lo2, hi2 = read_vol(orientation_path)
    if density.shape[3] != 1 or orientation.shape[3] != 3 or density.shape[:3] != orientation.shape[:3]:
        raise ValueError(f"{density_path} / {orientation_path}: expected 1 and 3 channels on the same grid")
    if not (np.allclose(lo, lo2) and np.allclose(hi, hi2)):
        raise ValueError(f"{density_path} / {orientation_path}: the grids' boxes differ")
    sizes = (hi - lo) / np.array(density.shape[2::-1])
    if not np.allclose(sizes, sizes[0], rtol=1e-4):
        raise ValueError(f"{density_path}: voxels are not cubes ({sizes.tolist()} m)")
    return VoxelGrid.from_density(density[..., 0], orientation, origin=lo, voxel_size_m=float(sizes[0]),
                                  fiber_radius_m=fiber_radius_m)  # fmt: skip


@dataclass(frozen=True)
class ScannedFabric:
    """A material measured as voxel grids (CT): fiber volume fraction and fiber direction per voxel, in the
    sample's frame, from .vol files or one .npz (see `load_grids`), for fibers of `fiber_radius_m`."""

    density: Path
    orientation: Path
    fiber_radius_m: float

    def load(self) -> VoxelGrid:
        """The grid; a file that cannot be read raises ValueError naming it."""
        try:
            return load_grids(self.density, self.orientation, fiber_radius_m=self.fiber_radius_m)
        except (OSError, KeyError, ValueError) as error:
            raise ValueError(f"scanned grid {self.density}: {error}") from error
