"""Fabric geometry: fibers as B-spline curves, procedurally from a weave or loaded from traced files.

The procedural model is yarn-level: yarn centrelines follow a weave (plain,
twill, satin; cut pile for velvet; loose felted fibers for fleece), plies twist
about the yarn axis, fibers twist about their ply with radial migration, and a
few fibers fly away. Everything is in the sample's own frame (metres, the
sample in z = 0 centred at the origin, warp along x, weft along y) and only
inside a requested `Region`, so a scene holds only the fibers it needs.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

WEAVES = ("plain", "twill", "satin", "pile", "felt")
# Mitsuba 3.9.1 reads past the last segment of the last curve; a far-away dummy curve absorbs it.
_DUMMY_CURVE = np.array([[1e4, 1e4, 1e4], [1e4 + 1, 1e4, 1e4], [1e4 + 2, 1e4, 1e4], [1e4 + 3, 1e4, 1e4]])


@dataclass(frozen=True)
class Region:
    """An axis-aligned rectangle of the sample's frame (metres)."""

    x0: float
    x1: float
    y0: float
    y1: float

    @property
    def area_m2(self) -> float:
        return max(self.x1 - self.x0, 0.0) * max(self.y1 - self.y0, 0.0)

    def grown(self, margin_m: float) -> Region:
        return Region(self.x0 - margin_m, self.x1 + margin_m, self.y0 - margin_m, self.y1 + margin_m)

    def intersection(self, other: Region) -> Region:
        return Region(max(self.x0, other.x0), min(self.x1, other.x1), max(self.y0, other.y0), min(self.y1, other.y1))


@dataclass(frozen=True)
class Fibers:
    """Fiber centrelines: control points (P x 3, m), radii (P, m), and fiber f's points at offsets[f]:offsets[f+1]."""

    points: np.ndarray
    radii: np.ndarray
    offsets: np.ndarray

    @property
    def count(self) -> int:
        return len(self.offsets) - 1

    @classmethod
    def from_polylines(cls, polylines: list[np.ndarray], radii: list[np.ndarray]) -> Fibers:
        kept = [(p, r) for p, r in zip(polylines, radii, strict=True) if len(p) >= 4]
        if not kept:
            return cls(np.zeros((0, 3)), np.zeros(0), np.zeros(1, dtype=np.int64))
        lengths = [len(p) for p, _ in kept]
        return cls(
            points=np.concatenate([p for p, _ in kept]),
            radii=np.concatenate([r for _, r in kept]),
            offsets=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
        )

    def polylines(self) -> list[np.ndarray]:
        return [self.points[a:b] for a, b in zip(self.offsets[:-1], self.offsets[1:], strict=True)]

    def clipped(self, region: Region) -> Fibers:
        """Only the runs of each fiber whose control points lie in `region` (runs of >= 4 points)."""
        inside = (
            (self.points[:, 0] >= region.x0)
            & (self.points[:, 0] <= region.x1)
            & (self.points[:, 1] >= region.y0)
            & (self.points[:, 1] <= region.y1)
        )
        polylines, radii = [], []
        for a, b in zip(self.offsets[:-1], self.offsets[1:], strict=True):
            mask = inside[a:b]
            if not mask.any():
                continue
            edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
            for start, stop in zip(edges[::2], edges[1::2], strict=True):
                polylines.append(self.points[a + start : a + stop])
                radii.append(self.radii[a + start : a + stop])
        return Fibers.from_polylines(polylines, radii)

    def rotated(self, rotation_deg: float) -> Fibers:
        """Rotated about z (the sample turned on the apparatus)."""
        angle = math.radians(rotation_deg)
        c, s = math.cos(angle), math.sin(angle)
        rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return replace(self, points=self.points @ rotation.T)

    def write(self, path: str | os.PathLike, *, mitsuba_padding: bool = False) -> Path:
        """The fiber text format ('x y z radius' per control point, a blank line between fibers; the
        format `load_fibers` reads and Mitsuba's curve shapes load), written atomically, every value with
        7 significant digits. With `mitsuba_padding`, a far-away dummy curve follows, which Mitsuba 3.9.1
        needs."""
        target = Path(path)
        points, radii, offsets = self.points, self.radii, self.offsets
        if mitsuba_padding:
            points = np.concatenate([points, _DUMMY_CURVE])
            radii = np.concatenate([radii, np.full(len(_DUMMY_CURVE), 1e-3)])
            offsets = np.concatenate([offsets, [offsets[-1] + len(_DUMMY_CURVE)]])
        rows = _scientific_text(np.column_stack([points, radii]))  # (P, 4, width) characters
        count, _, width = rows.shape
        line = np.full((count, 4 * (width + 1)), ord(" "), dtype=np.uint8)
        for column in range(4):
            line[:, column * (width + 1) : column * (width + 1) + width] = rows[:, column]
        line[:, -1] = ord("\n")
        # A blank line between fibers: one more newline after each fiber's last point but the last fiber's.
        body = np.insert(line.ravel(), offsets[1:-1] * line.shape[1], ord("\n")).tobytes()
        tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
        tmp.write_bytes(body)
        tmp.replace(target)
        return target


def _scientific_text(values: np.ndarray) -> np.ndarray:
    """Each value as the 13 ASCII characters of '%+.6e' (7 significant digits), vectorised: Python's own
    formatting costs seconds per million fibers' control points, most of a preview scene's building."""
    magnitude = np.abs(values.astype(np.float64))
    zero = magnitude < 1e-99
    exponent = np.floor(np.log10(np.where(zero, 1.0, magnitude))).astype(np.int64)
    mantissa = np.rint(magnitude / 10.0**exponent * 1e6).astype(np.int64)
    carry = mantissa >= 10_000_000  # 9.9999995 rounds up to 10.00000: one more decade
    exponent[carry] += 1
    mantissa[carry] = np.rint(magnitude[carry] / 10.0 ** exponent[carry] * 1e6).astype(np.int64)
    mantissa[zero], exponent[zero] = 0, 0
    if np.abs(exponent).max(initial=0) > 99:
        raise ValueError("fiber coordinates and radii must lie within 1e-99 and 1e99")
    text = np.empty((*values.shape, 13), dtype=np.uint8)
    rest = mantissa.astype(np.int32)
    for position in (8, 7, 6, 5, 4, 3, 1):  # the mantissa's digits, last first
        rest, digit = np.divmod(rest, 10)
        text[..., position] = digit + ord("0")
    text[..., 0] = np.where(values < 0, ord("-"), ord("+"))
    text[..., 2] = ord(".")
    text[..., 9] = ord("e")
    text[..., 10] = np.where(exponent < 0, ord("-"), ord("+"))
    text[..., 11] = np.abs(exponent) // 10 + ord("0")
    text[..., 12] = np.abs(exponent) % 10 + ord("0")
    return text


def load_fibers(path: str | os.PathLike) -> Fibers:
    """Traced fibers from a text file: one 'x y z radius' line per point (metres), a blank line
    between fibers, '#' comments. Fibers with fewer than 4 points are resampled to 4."""
    path = Path(path)
    polylines, radii, current = [], [], []

    def close() -> None:
        if not current:
            return
        block = np.array(current, dtype=float)
        if len(block) < 2:
            raise ValueError(f"{path}: a fiber needs at least 2 points, one has {len(block)}")
        if len(block) < 4:
            t = np.linspace(0, len(block) - 1, 4)
            block = np.column_stack([np.interp(t, np.arange(len(block)), block[:, k]) for k in range(4)])
        polylines.append(block[:, :3])
        radii.append(block[:, 3])
        current.clear()

    with open(path) as handle:
        for line_number, line in enumerate(handle, start=1):
            text = line.split("#", 1)[0].strip()
            if not text:
                close()
                continue
            fields = text.split()
            try:
                values = [float(v) for v in fields]
            except ValueError:
                values = []
            if len(values) != 4 or not all(math.isfinite(v) for v in values) or values[3] <= 0:
                raise ValueError(f"{path}:{line_number}: expected 'x y z radius' (metres, radius > 0), got {text!r}")
            current.append(values)
    close()
    if not polylines:
        raise ValueError(f"{path}: no fibers found")
    return Fibers.from_polylines(polylines, radii)


@dataclass(frozen=True)
class WeaveSpec:
    """A procedural fabric: weave, yarn and fiber structure. Lengths in metres, twists in turns per metre."""

    weave: str
    yarn_spacing_m: float
    yarn_radius_m: float
    plies: int
    fibers_per_ply: int
    fiber_radius_m: float
    ply_twist_per_m: float
    fiber_twist_per_m: float
    crimp_m: float
    migration: float = 0.3
    flyaway_fraction: float = 0.02
    pile_height_m: float = 0.0
    felt_fibers_per_mm2: float = 0.0

    @property
    def thickness_m(self) -> float:
        return 2 * (self.crimp_m + self.yarn_radius_m) + self.pile_height_m


def _warp_over(weave: str, i: int, j: int) -> bool:
    """Whether warp yarn j lies over weft yarn i at their crossing."""
    if weave in ("plain", "pile", "felt"):
        return (i + j) % 2 == 0
    if weave == "twill":  # 2/1 twill: a diagonal rib
        return (i + j) % 3 != 0
    if weave == "satin":  # 5-harness satin: long warp floats, scattered interlacings
        return (i + 2 * j) % 5 != 0
    raise ValueError(f"weave {weave!r}: expected one of {', '.join(WEAVES)}")


def _local_rng(*keys: int) -> np.random.Generator:
    """A generator determined by integer keys (negative ones too): the same place, the same fibers."""
    return np.random.default_rng([k + (1 << 40) for k in keys])


def _yarn_fibers(spec: WeaveSpec, axis_points: np.ndarray, tangent_axis: int, rng, density: float):
    """Plies twisted about one yarn's centreline, fibers twisted about each ply, with migration and flyaways."""
    s = axis_points[:, tangent_axis]
    side_axis = 1 - tangent_axis
    count = max(1, round(spec.fibers_per_ply * density))
    radius = spec.fiber_radius_m / density
    ply_radius = spec.yarn_radius_m / (1.0 + (spec.plies > 1))
    ply_offset = spec.yarn_radius_m - ply_radius if spec.plies > 1 else 0.0
    polylines, radii = [], []
    for ply in range(spec.plies):
        ply_angle = 2 * math.pi * (spec.ply_twist_per_m * s + ply / spec.plies)
        ply_side, ply_up = ply_offset * np.cos(ply_angle), ply_offset * np.sin(ply_angle)
        for _ in range(count):
            rho = ply_radius * math.sqrt(rng.random())
            phase = rng.random() * 2 * math.pi
            migration_period = 1.0 / max(spec.fiber_twist_per_m, 1.0) * (2 + 3 * rng.random())
            r = rho * (1 + spec.migration * np.sin(2 * math.pi * s / migration_period + phase))
            r = np.clip(r, 0.0, ply_radius)
            angle = 2 * math.pi * spec.fiber_twist_per_m * s + phase
            points = axis_points.copy()
            points[:, side_axis] += ply_side + r * np.cos(angle)
            points[:, 2] += ply_up + r * np.sin(angle)
            if rng.random() < spec.flyaway_fraction:
                # Loops off the yarn every 20 yarn spacings, placed along the yarn by this fiber's phase
                # (in metres, not in samples, so the same loops appear whatever region is generated).
                period = 20 * spec.yarn_spacing_m
                distance = (s - phase / (2 * math.pi) * period + period / 2) % period - period / 2
                bump = np.exp(-0.5 * (distance / (1.5 * spec.yarn_spacing_m)) ** 2)
                points[:, 2] += bump * spec.yarn_radius_m * (2 + 3 * rng.random())
            polylines.append(points)
            radii.append(np.full(len(points), radius))
    return polylines, radii


def generate_fabric(spec: WeaveSpec, region: Region, *, seed: int = 0, density: float = 1.0) -> Fibers:
    """The fibers of `spec` inside `region` (sample frame). `density` in (0, 1] keeps that share of the
    fibers and widens them by 1/density: the projected area the fibers cover is kept (their volume is not),
    but not their radiance. Measured (fiber model, cotton, front-lit, `benchmarks/trade_curves.py`): at
    density 0.25 the sample region's mean radiance is x1.46 density 1's, x1.12 when widened by
    1/sqrt(density) and x0.90 not widened, so no quality preset thins (`render_backend.quality`)."""
    if not 0 < density <= 1:
        raise ValueError(f"fiber density {density}: expected a value in (0, 1]")
    if spec.weave not in WEAVES:
        raise ValueError(f"weave {spec.weave!r}: expected one of {', '.join(WEAVES)}")
    pitch = spec.yarn_spacing_m
    # Control points: 6 per fiber twist, 2 per yarn spacing (4 per crimp period).
    step = min(pitch / 2, 1.0 / (6 * max(spec.fiber_twist_per_m, spec.ply_twist_per_m, 1.0)))
    polylines, radii = [], []
    for tangent_axis in (0, 1):  # warp along x (yarns at fixed y), then weft along y
        lo, hi = (region.x0, region.x1) if tangent_axis == 0 else (region.y0, region.y1)
        across_lo, across_hi = (region.y0, region.y1) if tangent_axis == 0 else (region.x0, region.x1)
        s = np.arange(math.floor(lo / step) - 1, math.ceil(hi / step) + 2) * step  # one global grid of samples
        crossings = np.round(s / pitch).astype(int)
        for index in range(math.floor(across_lo / pitch), math.ceil(across_hi / pitch) + 1):
            yarn_rng = _local_rng(seed, tangent_axis, index)  # the same yarn whatever the region
            # Height: +crimp where this yarn is over the crossing yarn, -crimp under, smooth between.
            over = np.array(
                [
                    _warp_over(spec.weave, c, index) if tangent_axis == 0 else not _warp_over(spec.weave, index, c)
                    for c in range(crossings.min() - 1, crossings.max() + 2)
                ]
            )
            knots = (np.arange(crossings.min() - 1, crossings.max() + 2)) * pitch
            height = spec.crimp_m * np.interp(s, knots, np.where(over, 1.0, -1.0))
            axis_points = np.zeros((len(s), 3))
            axis_points[:, tangent_axis] = s
            axis_points[:, 1 - tangent_axis] = index * pitch
            axis_points[:, 2] = height
            yarn_polylines, yarn_radii = _yarn_fibers(spec, axis_points, tangent_axis, yarn_rng, density)
            polylines += yarn_polylines
            radii += yarn_radii
    if spec.weave == "pile":
        _add_pile(spec, region, seed, density, polylines, radii)
    if spec.weave == "felt":
        _add_felt(spec, region, seed, density, polylines, radii)
    return Fibers.from_polylines(polylines, radii).clipped(region)


def _add_pile(spec, region, seed, density, polylines, radii) -> None:
    """Cut pile: tufts standing from each crossing, leaning a little, to pile_height_m."""
    pitch = spec.yarn_spacing_m
    per_tuft = max(1, round(spec.fibers_per_ply * density))
    radius = spec.fiber_radius_m / density
    heights = np.linspace(0.0, 1.0, 12)
    for i in range(math.floor(region.x0 / pitch), math.ceil(region.x1 / pitch) + 1):
        for j in range(math.floor(region.y0 / pitch), math.ceil(region.y1 / pitch) + 1):
            tuft_rng = _local_rng(seed, 2, i, j)
            for _ in range(per_tuft):
                base = np.array([i * pitch, j * pitch, 0.0]) + np.append(tuft_rng.normal(0, pitch / 6, 2), 0.0)
                lean = tuft_rng.normal(0, 0.15, 2)
                h = spec.pile_height_m * (0.85 + 0.3 * tuft_rng.random())
                points = np.column_stack(
                    [
                        base[0] + lean[0] * h * heights**2,
                        base[1] + lean[1] * h * heights**2,
                        spec.yarn_radius_m + h * heights,
                    ]
                )
                polylines.append(points)
                radii.append(np.full(len(points), radius))


def _add_felt(spec, region, seed, density, polylines, radii) -> None:
    """Loose felted fibers: curly random walks in a layer above the base weave, seeded per 1 mm cell
    so that any region holds the same fibers where it overlaps another."""
    cell = 1e-3
    length_steps, step = 40, spec.yarn_spacing_m / 4
    reach = length_steps * step  # a fiber starting this far outside can still enter the region
    radius = spec.fiber_radius_m / density
    for ix in range(math.floor((region.x0 - reach) / cell), math.ceil((region.x1 + reach) / cell)):
        for iy in range(math.floor((region.y0 - reach) / cell), math.ceil((region.y1 + reach) / cell)):
            cell_rng = _local_rng(seed, 3, ix, iy)
            count = cell_rng.poisson(spec.felt_fibers_per_mm2 * (cell * 1e3) ** 2 * density)
            for _ in range(count):
                position = np.array(
                    [
                        (ix + cell_rng.random()) * cell,
                        (iy + cell_rng.random()) * cell,
                        spec.yarn_radius_m + cell_rng.uniform(0, spec.pile_height_m),
                    ]
                )
                heading, climb = cell_rng.uniform(0, 2 * math.pi), 0.0
                points = [position.copy()]
                for _ in range(length_steps):
                    heading += cell_rng.normal(0, 0.5)
                    climb = float(np.clip(climb + cell_rng.normal(0, 0.2), -0.6, 0.6))
                    position = position + step * np.array([math.cos(heading), math.sin(heading), climb])
                    position[2] = np.clip(position[2], spec.yarn_radius_m, spec.yarn_radius_m + spec.pile_height_m)
                    points.append(position.copy())
                polylines.append(np.array(points))
                radii.append(np.full(len(points), radius))
