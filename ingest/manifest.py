"""Read and validate a capture session's `session.toml` into a `CaptureSession`.

Every problem is collected before anything is written, and each message names
the manifest, the field (`shot 4 (IMG_0004.CR2).camera.fov_deg`: shots counted
from 1, as the file reads, with their file) and what was expected.
Unknown keys are errors: a typo must not pass silently.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

from configuration import (
    FIBER_PARAMETER_DOMAIN,
    MATERIAL_PRESETS,
    Camera,
    CameraIntrinsics,
    ChartPlacement,
    Configuration,
    Light,
    MaterialSpec,
    SamplePlacement,
    Spectrum,
)
from configuration.vocabulary import SPLITS
from ingest.hdr_merge import SensorNoise

MANIFEST_NAME = "session.toml"
ROLES = ("chart", "sample", "dark", "flat")
CHART_REFERENCES = ("BabelColor Average", "ColorChecker N Ohta", "ISO 17321-1")  # colour-science's spectral sets
# The classic 24-patch ColorChecker: 11 x 8.5 inches.
CHART_SIZE_M = (0.2794, 0.2159)

_CAMERA_KEYS = ("position", "target", "up", "fov_deg", "focal_length_mm", "sensor_width_mm", "intrinsics")
_INTRINSIC_KEYS = ("fov_deg", "focal_length_mm", "sensor_width_mm", "intrinsics")
_LENS_KEYS = ("fx", "fy", "cx", "cy", "width_px", "height_px", "k1", "k2", "p1", "p2", "k3")
_LIGHT_KEYS = ("position", "spectrum", "intensity_w_sr")
_CHART_KEYS = ("center_m", "rotation_deg", "size_m", "reference", "corners_px")
_EXPOSURE_KEYS = ("iso", "exposure_s", "f_number")


class ManifestError(ValueError):
    """An invalid manifest; `problems` lists every fault found, one line each."""

    def __init__(self, path: Path, problems: list[str]) -> None:
        self.path = path
        self.problems = problems
        super().__init__("\n".join(f"{path}: {p}" for p in problems))


@dataclass(frozen=True)
class Exposure:
    """ISO, shutter time and aperture of a photograph."""

    iso: float
    exposure_s: float
    f_number: float

    @property
    def shutter(self) -> str:
        """The shutter time as a camera shows it: "1/60 s" below a second, else "2.5 s"."""
        return shutter_text(self.exposure_s)

    def describe(self) -> str:
        """"ISO 100, 1/60 s, f/8", for messages."""
        return f"ISO {self.iso:g}, {self.shutter}, f/{self.f_number:g}"


def shutter_text(exposure_s: float) -> str:
    """A shutter time as a camera shows it: "1/60 s", "1/1.3 s" below a second, else "2.5 s"."""
    if exposure_s >= 1:
        return f"{exposure_s:.3g} s"
    denominator = 1 / exposure_s
    return f"1/{denominator:.0f} s" if denominator >= 10 else f"1/{denominator:.2g} s"


@dataclass(frozen=True)
class ExposureOverride:
    """Exposure metadata from the manifest, for files that lack it; None where not given."""

    iso: float | None = None
    exposure_s: float | None = None
    f_number: float | None = None


@dataclass(frozen=True)
class Shot:
    """One photograph of the session and its resolved configuration (None for dark frames)."""

    index: int
    file: str
    role: str
    material: str | None
    split: str | None
    configuration: Configuration | None
    exposure: ExposureOverride
    # The camera a flat shot was taken with (chart and sample shots have theirs in `configuration`).
    flat_camera: Camera | None = None
    # The file of the flat shot this shot is divided by (named by `flat`, or the only flat of its camera).
    flat: str | None = None
    # The other exposures of this shot's configuration, merged with `file` into one HDR image.
    bracket: tuple[str, ...] = ()


@dataclass(frozen=True)
class CaptureSession:
    """A validated session manifest."""

    name: str
    root: Path
    manifest_path: Path
    text: str
    sha256: str
    reference_exposure: Exposure
    sample_size_m: tuple[float, float]
    materials: dict[str, MaterialSpec]
    shots: tuple[Shot, ...]
    sensor_noise: SensorNoise = field(default_factory=SensorNoise)  # `[sensor]`: what a bracket's merge weights by


class _Problems:
    def __init__(self) -> None:
        self.items: list[str] = []

    def add(self, where: str, message: str) -> None:
        self.items.append(f"{where}: {message}")


def _describe(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


class _Fields:
    """Typed access to one TOML table; records a problem and returns None on a bad value."""

    def __init__(self, table, where: str, allowed: tuple[str, ...], problems: _Problems) -> None:
        self.where = where
        self.problems = problems
        if not isinstance(table, dict):
            problems.add(where, f"expected a table, got {_describe(table)}")
            table = {}
        self.table = table
        for key in table:
            if key not in allowed:
                problems.add(f"{self._path(key)}", f"unknown key (expected one of: {', '.join(allowed)})")

    def _path(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def has(self, key: str) -> bool:
        return key in self.table

    def _bad(self, key: str, expected: str) -> None:
        self.problems.add(self._path(key), f"expected {expected}, got {_describe(self.table[key])}")

    def _missing(self, key: str, required: bool) -> bool:
        if key in self.table:
            return False
        if required:
            self.problems.add(self._path(key), "missing (required)")
        return True

    def text(self, key: str, *, required: bool = False, choices: tuple[str, ...] | None = None) -> str | None:
        if self._missing(key, required):
            return None
        value = self.table[key]
        if not isinstance(value, str) or not value.strip():
            self._bad(key, "a non-empty string")
            return None
        if choices is not None and value not in choices:
            self._bad(key, f"one of {', '.join(choices)}")
            return None
        return value

    def number(self, key: str, *, required: bool = False, low=None, high=None, open_low=False) -> float | None:
        if self._missing(key, required):
            return None
        value = self.table[key]
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            self._bad(key, "a number")
            return None
        too_low = low is not None and (value <= low if open_low else value < low)
        if too_low or (high is not None and value > high):
            bracket = "(" if open_low else "["
            self._bad(
                key,
                f"a number in {bracket}{low if low is not None else '-inf'}, {high if high is not None else 'inf'}]",
            )
            return None
        return float(value)

    def vector(self, key: str, length: int, *, required: bool = False, positive: bool = False) -> tuple | None:
        if self._missing(key, required):
            return None
        value = self.table[key]
        ok = (
            isinstance(value, list)
            and len(value) == length
            and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in value)
        )
        if ok and positive:
            ok = all(v > 0 for v in value)
        if not ok:
            self._bad(key, f"a list of {length} {'positive ' if positive else ''}numbers")
            return None
        return tuple(float(v) for v in value)

    def subtable(self, key: str) -> dict | None:
        if key not in self.table:
            return None
        value = self.table[key]
        if not isinstance(value, dict):
            self._bad(key, "a table")
            return None
        return value


def _session_file(value: str, where: str, root: Path, problems: _Problems, *, what: str = "file") -> Path | None:
    """`value` as a file of the session folder `root`, or None with the problem added: the one rule for every
    path a manifest names (shots, spectra, geometry, grids): relative, no `..`, and inside the folder once its
    links are resolved (a link out of it is refused too). Whether the file exists is the caller's matter."""
    relative = Path(value)
    if relative.is_absolute() or ".." in relative.parts:
        problems.add(where, f"expected a path inside the session folder, got {value!r}")
        return None
    try:
        folder = root.resolve()
        resolved = (root / relative).resolve()
    except (OSError, RuntimeError) as error:  # a link loop
        problems.add(where, f"{what} {value!r}: cannot resolve its links ({error})")
        return None
    if resolved != folder and folder not in resolved.parents:
        problems.add(where, f"expected a path inside the session folder, got {value!r}, a link to {resolved}")
        return None
    return root / relative


def _read_spectrum(value, where: str, root: Path, problems: _Problems) -> Spectrum | None:
    if not isinstance(value, str):
        problems.add(where, f"expected 'D65', 'blackbody:KELVIN' or a CSV file name, got {_describe(value)}")
        return None
    if value.upper() == "D65":
        return Spectrum(kind="d65")
    if value.lower().startswith("blackbody:"):
        try:
            kelvin = float(value.split(":", 1)[1])
        except ValueError:
            kelvin = math.nan
        if not (1000.0 <= kelvin <= 25000.0):
            problems.add(where, f"expected blackbody:KELVIN with KELVIN in [1000, 25000], got {value!r}")
            return None
        return Spectrum(kind="blackbody", kelvin=kelvin)
    path = _session_file(value, where, root, problems, what="spectrum file")
    if path is None:
        return None
    if not path.is_file():
        problems.add(where, f"spectrum file {value!r} not found in {root} (or use 'D65' or 'blackbody:KELVIN')")
        return None
    wavelengths, values = [], []
    with open(path, newline="") as handle:
        for line_number, row in enumerate(csv.reader(handle), start=1):
            if not row or row[0].strip().startswith("#"):
                continue
            try:
                nm, power = float(row[0]), float(row[1])
            except (ValueError, IndexError):
                if line_number == 1 and not wavelengths:
                    continue  # a header line
                problems.add(where, f"{value}:{line_number}: expected 'wavelength_nm,value', got {','.join(row)!r}")
                return None
            wavelengths.append(nm)
            values.append(power)
    if len(wavelengths) < 2 or any(b <= a for a, b in itertools.pairwise(wavelengths)):
        problems.add(where, f"{value}: expected at least two rows with strictly increasing wavelength_nm")
        return None
    if any(v < 0 or not math.isfinite(v) for v in values):
        problems.add(where, f"{value}: spectral values must be finite and >= 0")
        return None
    return Spectrum(kind="tabulated", wavelengths_nm=tuple(wavelengths), values=tuple(values))


def _merge(defaults: dict | None, override: dict | None, intrinsic_keys: tuple[str, ...] = ()) -> dict:
    merged = dict(defaults or {})
    if override:
        if any(k in override for k in intrinsic_keys):
            for k in intrinsic_keys:
                merged.pop(k, None)
        merged.update(override)
    return merged


def _read_camera(table: dict, where: str, problems: _Problems) -> Camera | None:
    fields = _Fields(table, where, _CAMERA_KEYS, problems)
    position = fields.vector("position", 3, required=True)
    target = fields.vector("target", 3, required=True)
    up = fields.vector("up", 3) if fields.has("up") else (0.0, 0.0, 1.0)
    fov = intrinsics = None
    if fields.has("intrinsics"):
        if any(fields.has(key) for key in ("fov_deg", "focal_length_mm", "sensor_width_mm")):
            problems.add(where, "give [camera.intrinsics], fov_deg, or focal_length_mm with sensor_width_mm: one")
        intrinsics = _read_intrinsics(fields.subtable("intrinsics"), f"{where}.intrinsics", problems)
        fov = intrinsics.fov_deg() if intrinsics else None
    elif fields.has("fov_deg"):
        if fields.has("focal_length_mm") or fields.has("sensor_width_mm"):
            problems.add(where, "give fov_deg, or focal_length_mm with sensor_width_mm, not both")
        fov = fields.number("fov_deg", low=0.0, high=179.0, open_low=True)
    elif fields.has("focal_length_mm") or fields.has("sensor_width_mm"):
        focal = fields.number("focal_length_mm", required=True, low=0.0, open_low=True)
        width = fields.number("sensor_width_mm", required=True, low=0.0, open_low=True)
        if focal is not None and width is not None:
            fov = Camera.fov_from_focal_length(focal, width)
    else:
        problems.add(where, "missing intrinsics: give fov_deg, or focal_length_mm with sensor_width_mm")
    if position is None or target is None or up is None or fov is None:
        return None
    view = [t - p for t, p in zip(target, position, strict=True)]
    view_length = math.sqrt(sum(v * v for v in view))
    if view_length == 0.0:
        problems.add(where, "position and target are the same point")
        return None
    up_length = math.sqrt(sum(u * u for u in up))
    cosine = sum(v * u for v, u in zip(view, up, strict=True)) / (view_length * up_length) if up_length else 1.0
    if abs(cosine) > 0.9999:
        problems.add(f"{where}.up", "must not be parallel to the viewing direction (target - position)")
        return None
    return Camera(position=position, target=target, up=up, fov_deg=fov, intrinsics=intrinsics)


def _read_intrinsics(table, where: str, problems: _Problems) -> CameraIntrinsics | None:
    """[camera.intrinsics]: OpenCV's camera matrix at a stated resolution and its distortion (as `swatchlab
    intrinsics` prints them); fx fy cx cy width_px height_px required, k1 k2 p1 p2 k3 default 0."""
    fields = _Fields(table if table is not None else {}, where, _LENS_KEYS, problems)
    values = {key: fields.number(key, required=True, low=0.0, open_low=True) for key in ("fx", "fy")}
    values |= {key: fields.number(key, required=True) for key in ("cx", "cy")}
    for key in ("width_px", "height_px"):
        size = fields.number(key, required=True, low=1.0)
        if size is not None and size != int(size):
            problems.add(f"{where}.{key}", f"expected a whole number of pixels, got {size:g}")
            size = None
        values[key] = None if size is None else int(size)
    values |= {key: fields.number(key) if fields.has(key) else 0.0 for key in ("k1", "k2", "p1", "p2", "k3")}
    if any(value is None for value in values.values()):
        return None
    try:
        return CameraIntrinsics(**values)
    except ValueError as error:  # the principal point off the sensor, an implausible pixel aspect
        problems.add(where, f"{error} (as `swatchlab intrinsics` measures them, at width_px x height_px)")
        return None


def _read_light(table: dict, where: str, root: Path, problems: _Problems) -> Light | None:
    fields = _Fields(table, where, _LIGHT_KEYS, problems)
    position = fields.vector("position", 3, required=True)
    spectrum = (
        _read_spectrum(table["spectrum"], f"{where}.spectrum", root, problems)
        if fields.has("spectrum")
        else Spectrum("d65")
    )
    intensity = fields.number("intensity_w_sr", low=0.0, open_low=True) if fields.has("intensity_w_sr") else 1.0
    if position is None or spectrum is None or intensity is None:
        return None
    return Light(position=position, spectrum=spectrum, intensity_w_sr=intensity)


def _read_chart(table: dict, where: str, problems: _Problems) -> ChartPlacement | None:
    fields = _Fields(table, where, _CHART_KEYS, problems)
    center = fields.vector("center_m", 3) if fields.has("center_m") else (0.0, 0.0, 0.0)
    rotation = fields.number("rotation_deg", low=-360.0, high=360.0) if fields.has("rotation_deg") else 0.0
    size = fields.vector("size_m", 2, positive=True) if fields.has("size_m") else CHART_SIZE_M
    reference = fields.text("reference", choices=CHART_REFERENCES) if fields.has("reference") else CHART_REFERENCES[0]
    corners = None
    if fields.has("corners_px"):
        value = table["corners_px"]
        ok = (
            isinstance(value, list)
            and len(value) == 4
            and all(
                isinstance(c, list)
                and len(c) == 2
                and all(isinstance(v, int | float) and not isinstance(v, bool) for v in c)
                for c in value
            )
        )
        if not ok:
            problems.add(f"{where}.corners_px", f"expected 4 [x, y] pixel pairs, got {_describe(value)}")
            return None
        corners = tuple((float(x), float(y)) for x, y in value)
    if center is None or rotation is None or size is None or reference is None:
        return None
    return ChartPlacement(center_m=center, rotation_deg=rotation, size_m=size, reference=reference, corners_px=corners)


_GRID_SUFFIXES = (".vol", ".npz")


def _read_material(name: str, table, where: str, root: Path, problems: _Problems) -> MaterialSpec | None:
    fields = _Fields(table, where, ("preset", "geometry", "parameters", "density_grid", "orientation_grid",
                                    "fiber_radius_m"), problems)  # fmt: skip
    preset = fields.text("preset", choices=MATERIAL_PRESETS)
    geometry = fields.text("geometry")
    if not any(fields.has(key) for key in ("preset", "geometry", "density_grid")):
        problems.add(where, f"give a preset (one of {', '.join(MATERIAL_PRESETS)}), a geometry file, or a density_grid")
    if geometry is not None:
        path = _session_file(geometry, f"{where}.geometry", root, problems)
        if path is not None and not path.is_file():
            problems.add(f"{where}.geometry", f"file {geometry!r} not found in {root}")
    density, orientation, radius = _read_scan(fields, where, root, problems)
    if geometry is not None and density is not None:
        problems.add(where, "give a geometry file or a density_grid, not both (traced fibers or a scan)")
    parameters = {}
    raw = fields.subtable("parameters")
    if raw is not None:
        pfields = _Fields(raw, f"{where}.parameters", tuple(FIBER_PARAMETER_DOMAIN), problems)
        for key, (low, high, is_rgb) in FIBER_PARAMETER_DOMAIN.items():
            if not pfields.has(key):
                continue
            if is_rgb:
                value = pfields.vector(key, 3)
                if value is not None and not all(low <= v <= high for v in value):
                    problems.add(
                        f"{where}.parameters.{key}", f"expected 3 values in [{low}, {high}], got {list(value)}"
                    )
                    value = None
            else:
                value = pfields.number(key, low=low, high=high)
            if value is not None:
                parameters[key] = value
    return MaterialSpec(name=name, preset=preset, geometry_file=geometry, parameters=parameters,
                        density_grid=density, orientation_grid=orientation, fiber_radius_m=radius)  # fmt: skip


def _read_scan(fields: _Fields, where: str, root: Path, problems: _Problems):
    """(density_grid, orientation_grid, fiber_radius_m) of a scanned material, or Nones."""
    density = fields.text("density_grid")
    orientation = fields.text("orientation_grid")
    if density is None:
        for key in ("orientation_grid", "fiber_radius_m"):
            if fields.has(key):
                problems.add(f"{where}.{key}", "only applies with a density_grid (a scanned material)")
        return None, None, None
    radius = fields.number("fiber_radius_m", required=True, low=0.0, high=1e-3, open_low=True)
    for key, file in (("density_grid", density), ("orientation_grid", orientation)):
        if file is None:
            continue
        path = _session_file(file, f"{where}.{key}", root, problems)
        if path is None:
            continue
        if path.suffix not in _GRID_SUFFIXES:
            problems.add(f"{where}.{key}", f"{file!r}: expected a Mitsuba .vol grid or a .npz of NumPy arrays")
        elif not path.is_file():
            problems.add(f"{where}.{key}", f"file {file!r} not found in {root}")
    if density.endswith(".vol") and orientation is None:
        problems.add(f"{where}.orientation_grid", "missing (required with a .vol density_grid: a 3-channel .vol)")
    if density.endswith(".npz") and orientation not in (None, density):
        problems.add(f"{where}.orientation_grid", "a .npz density_grid holds the orientation itself; leave this out")
    return density, orientation, radius


def _read_exposure(table, where: str, problems: _Problems, *, required: bool) -> dict:
    fields = _Fields(table, where, _EXPOSURE_KEYS, problems)
    return {
        "iso": fields.number("iso", required=required, low=0.0, open_low=True),
        "exposure_s": fields.number("exposure_s", required=required, low=0.0, open_low=True),
        "f_number": fields.number("f_number", required=required, low=0.0, open_low=True),
    }


@dataclass(frozen=True)
class _SessionDefaults:
    """What every shot of a manifest inherits: the session folder, the materials, the sample's size, and the
    session-level camera, light and chart tables."""

    root: Path
    materials: dict
    sample_size: tuple | None
    camera: dict | None
    light: dict | None
    chart: dict | None


def _check_shot_fields(fields: _Fields, where: str, role, material, split, file, defaults: _SessionDefaults,
                       seen_files: dict[str, int], index: int, problems: _Problems) -> None:  # fmt: skip
    """The rules between a shot's fields: unique files inside the folder, what each role has and lacks."""
    if file is not None:
        if file in seen_files:
            problems.add(f"{where}.file", f"{file!r} is already shot {seen_files[file] + 1}")
        seen_files[file] = index
        _session_file(file, f"{where}.file", defaults.root, problems)
    if role == "sample":
        if material is None and not fields.has("material"):
            problems.add(f"{where}.material", "missing (required for a sample shot)")
        elif material is not None and material not in defaults.materials:
            known = ", ".join(sorted(defaults.materials)) or "none defined"
            problems.add(f"{where}.material", f"{material!r} is not in [materials] ({known})")
        if split is None and not fields.has("split"):
            problems.add(f"{where}.split", "missing (required for a sample shot: fit or holdout)")
    else:
        for key in ("material", "split", "sample"):
            if fields.has(key):
                problems.add(f"{where}.{key}", f"only sample shots have a {key}")
    if role != "chart" and fields.has("chart"):
        problems.add(f"{where}.chart", "only chart shots have a chart placement")
    if role == "dark":
        for key in ("camera", "light"):
            if fields.has(key):
                problems.add(f"{where}.{key}", "dark frames have no configuration")
    if role == "flat" and fields.has("light"):
        problems.add(f"{where}.light", "a flat has a camera only (a uniformly lit white target)")
    if role in ("dark", "flat"):
        for key in ("flat", "bracket"):
            if fields.has(key):
                problems.add(f"{where}.{key}", f"only chart and sample shots have a {key}")


def _read_shot_configuration(fields: _Fields, where: str, role: str, defaults: _SessionDefaults,
                             problems: _Problems) -> Configuration | None:  # fmt: skip
    """A chart or sample shot's configuration: the session's camera, light (and chart) with the shot's
    overrides; None for a dark frame or when a part of it is at fault (the fault is in `problems`)."""
    if role not in ("chart", "sample"):
        return None
    camera_table = _merge(defaults.camera, fields.subtable("camera"), _INTRINSIC_KEYS)
    light_table = _merge(defaults.light, fields.subtable("light"))
    # A fault in an inherited default is reported where it was written, once.
    camera = _read_camera(camera_table, f"{where}.camera" if fields.has("camera") else "camera", problems)
    light = _read_light(light_table, f"{where}.light" if fields.has("light") else "light", defaults.root, problems)
    sample = chart = None
    if role == "sample":
        sample_fields = _Fields(fields.subtable("sample") or {}, f"{where}.sample", ("rotation_deg",), problems)
        rotation = sample_fields.number("rotation_deg", low=-360.0, high=360.0) if sample_fields.has("rotation_deg") else 0.0
        if defaults.sample_size is not None and rotation is not None:
            sample = SamplePlacement(size_m=defaults.sample_size, rotation_deg=rotation)
    else:
        chart = _read_chart(_merge(defaults.chart, fields.subtable("chart")), f"{where}.chart", problems)
    if camera and light and (sample or chart):
        return Configuration(camera=camera, light=light, sample=sample, chart=chart)
    return None


def shot_label(index: int, file=None) -> str:
    """How messages name the `index`-th [[shots]] entry (from 0): as the file counts them, from 1, with its
    file when it has one: "shot 4 (IMG_0004.CR2)"."""
    return f"shot {index + 1} ({file})" if isinstance(file, str) and file else f"shot {index + 1}"


def _read_shot(index: int, table, defaults: _SessionDefaults, seen_files: dict[str, int], problems: _Problems) -> Shot:
    """One [[shots]] entry (`index` from 0), its problems added to `problems`."""
    where = shot_label(index, table.get("file") if isinstance(table, dict) else None)
    fields = _Fields(table, where, ("file", "role", "material", "split", "camera", "light", "chart", "sample", "exposure",
                                    "flat", "bracket"), problems)  # fmt: skip
    file = fields.text("file", required=True)
    role = fields.text("role", required=True, choices=ROLES)
    material = fields.text("material")
    split = fields.text("split", choices=SPLITS)
    _check_shot_fields(fields, where, role, material, split, file, defaults, seen_files, index, problems)
    exposure = _read_exposure(fields.subtable("exposure") or {}, f"{where}.exposure", problems, required=False)
    flat_camera = None
    if role == "flat":
        camera_table = _merge(defaults.camera, fields.subtable("camera"), _INTRINSIC_KEYS)
        flat_camera = _read_camera(camera_table, f"{where}.camera" if fields.has("camera") else "camera", problems)
    return Shot(
        index=index,
        file=file or "",
        role=role or "",
        material=material if role == "sample" else None,
        split=split if role == "sample" else None,
        configuration=_read_shot_configuration(fields, where, role, defaults, problems),
        exposure=ExposureOverride(**exposure),
        flat_camera=flat_camera,
        flat=fields.text("flat") if role in ("chart", "sample") else None,
        bracket=_read_bracket(fields, where, file, defaults.root, problems) if role in ("chart", "sample") else (),
    )


def _read_bracket(fields: _Fields, where: str, file, root: Path, problems: _Problems) -> tuple[str, ...]:
    """A shot's `bracket`: the other exposures of its configuration, files of the session folder, each once."""
    if not fields.has("bracket"):
        return ()
    value = fields.table["bracket"]
    if not (isinstance(value, list) and value and all(isinstance(v, str) and v.strip() for v in value)):
        fields._bad("bracket", "a non-empty list of file names (the shot's other exposures)")
        return ()
    for member in value:
        if member == file:
            problems.add(f"{where}.bracket", f"{member!r} is the shot's own file; list only its other exposures")
        _session_file(member, f"{where}.bracket", root, problems)
    for member in sorted({m for m in value if value.count(m) > 1}):
        problems.add(f"{where}.bracket", f"{member!r} is listed twice; each exposure once")
    return tuple(value)


def _resolve_flats_and_brackets(shots: list[Shot], problems: _Problems) -> list[Shot]:
    """Each chart and sample shot with the flat that applies to it: the one it names (which must be a flat
    shot of the same camera), or else the only flat shot taken with its camera; and every bracket's files
    checked against the other shots' (a file is one shot's exposure only)."""
    flats = {shot.file: shot for shot in shots if shot.role == "flat"}
    owners: dict[str, str] = {shot.file: shot_label(shot.index, shot.file) for shot in shots}
    resolved = []
    for shot in shots:
        where = shot_label(shot.index, shot.file)
        for member in shot.bracket:
            if member in owners and owners[member] != where:
                problems.add(f"{where}.bracket", f"{member!r} is already {owners[member]}'s exposure")
            owners.setdefault(member, where)
        camera = shot.configuration.camera if shot.configuration else None
        if shot.role not in ("chart", "sample") or camera is None:
            resolved.append(shot)
            continue
        flat = shot.flat
        if flat is not None:
            if flat not in flats:
                known = ", ".join(sorted(flats)) or "none"
                problems.add(f"{where}.flat", f"{flat!r} is not a flat shot of this session (role = \"flat\"; "
                                              f"flats: {known})")  # fmt: skip
            elif flats[flat].flat_camera is not None and flats[flat].flat_camera != camera:
                problems.add(f"{where}.flat", f"{flat!r} was shot with another camera setting (position, target, up "
                                              "or field of view differ): shoot a flat with this shot's camera")  # fmt: skip
        else:
            same_camera = [name for name, f in flats.items() if f.flat_camera == camera]
            if len(same_camera) > 1:
                problems.add(f"{where}.flat", f"missing: flats {', '.join(same_camera)} were all shot with this "
                                              "shot's camera; name the one that applies")  # fmt: skip
            flat = same_camera[0] if len(same_camera) == 1 else None
        resolved.append(replace(shot, flat=flat))
    return resolved


def load_session(session_dir: str | Path) -> CaptureSession:
    """Parse and validate SESSION_DIR/session.toml (`session_dir` may name the session.toml itself); raises
    ManifestError listing every problem."""
    root = Path(session_dir).resolve()
    if root.name == MANIFEST_NAME and root.is_file():
        root = root.parent
    elif root.is_file():
        raise ManifestError(root, [f"not a session folder: name the folder that holds {MANIFEST_NAME}, or that file"])
    manifest_path = root / MANIFEST_NAME
    if not root.is_dir():
        raise ManifestError(manifest_path, [f"session folder {root} does not exist"])
    try:
        if manifest_path.exists() and not manifest_path.is_file():
            raise ManifestError(manifest_path, ["not a regular file: session.toml must be a file"])
        raw_bytes = manifest_path.read_bytes()
    except FileNotFoundError:
        raise ManifestError(manifest_path, ["not found: a session folder needs a session.toml"]) from None
    except OSError as error:
        raise ManifestError(manifest_path, [f"cannot read: {error.strerror}"]) from None
    return parse_session(raw_bytes, root)


def parse_session(raw_bytes: bytes, root: str | Path) -> CaptureSession:
    """Validate a manifest's bytes as the session.toml of folder `root` (where its files are)."""
    root = Path(root)
    manifest_path = root / MANIFEST_NAME
    try:
        text = raw_bytes.decode("utf-8")
        data = tomllib.loads(text)
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise ManifestError(manifest_path, [f"not valid TOML: {error}"]) from None

    problems = _Problems()
    top = _Fields(
        data,
        "",
        ("name", "reference_exposure", "apparatus", "camera", "light", "chart", "materials", "shots", "sensor"),
        problems,
    )
    sensor_noise = _read_sensor(top.subtable("sensor") or {}, problems)
    name = top.text("name", required=True)
    reference = _read_exposure(data.get("reference_exposure", {}), "reference_exposure", problems, required=True)
    apparatus = _Fields(data.get("apparatus", {}), "apparatus", ("sample_size_m",), problems)
    sample_size = apparatus.vector("sample_size_m", 2, required=True, positive=True)

    materials: dict[str, MaterialSpec] = {}
    for material_name, table in (top.subtable("materials") or {}).items():
        spec = _read_material(material_name, table, f"materials.{material_name}", root, problems)
        if spec is not None:
            materials[material_name] = spec

    raw_shots = data.get("shots")
    if not isinstance(raw_shots, list) or not raw_shots:
        problems.add("shots", "expected at least one [[shots]] entry")
        raw_shots = []
    defaults = _SessionDefaults(root, materials, sample_size, top.subtable("camera"), top.subtable("light"),
                                top.subtable("chart"))  # fmt: skip
    seen_files: dict[str, int] = {}
    shots = [_read_shot(index, table, defaults, seen_files, problems) for index, table in enumerate(raw_shots)]
    shots = _resolve_flats_and_brackets(shots, problems)

    # A camera or light problem in the session defaults repeats for every shot: say it once.
    unique = list(dict.fromkeys(problems.items))
    if unique:
        raise ManifestError(manifest_path, unique)
    return CaptureSession(
        name=name,
        root=root,
        manifest_path=manifest_path,
        text=text,
        sha256=hashlib.sha256(raw_bytes).hexdigest(),
        reference_exposure=Exposure(**reference),
        sample_size_m=sample_size,
        materials=materials,
        shots=tuple(shots),
        sensor_noise=sensor_noise,
    )


def _read_sensor(table, problems: _Problems) -> SensorNoise:
    """`[sensor]`: the noise model a bracket's merge weights by; the defaults where a field is not given."""
    fields = _Fields(table, "sensor", ("electrons_per_dn", "read_noise_dn"), problems)
    values = {key: fields.number(key, low=0.0, open_low=True) for key in ("electrons_per_dn", "read_noise_dn")
              if fields.has(key)}  # fmt: skip
    return SensorNoise(**{key: value for key, value in values.items() if value is not None})
