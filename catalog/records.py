"""The catalogue's records: what a write takes (`...Record`) and what a read returns (`Stored...`, `Shot...`),
frozen, with every JSON column already decoded (a shot's configuration as a `Configuration`).

Reads build their records from `sqlite3.Row`s here, so no caller parses a column's JSON text.
"""

from __future__ import annotations

import json
import sqlite3
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

import numpy as np

from configuration import Configuration
from configuration.vocabulary import ERROR_IMAGES, METRIC_NAMES

# The images a comparison stores beside its metrics, each in a `<name>_sha256` column.
COMPARISON_IMAGES: tuple[str, ...] = ("photo", *ERROR_IMAGES)


def _from_row(cls, row: sqlite3.Row, **decoded: Any):
    """A `cls` of `row`'s columns of the same names, with `decoded` ones given instead."""
    return cls(**{f.name: decoded[f.name] if f.name in decoded else row[f.name] for f in fields(cls)})


class _FromRow:
    """A read record built from a row's columns of the same names (a record with JSON columns decodes them
    in its own `from_row`)."""

    @classmethod
    def from_row(cls, row: sqlite3.Row):
        return _from_row(cls, row)


def decode_configuration(text: str) -> Configuration | None:
    """A shot's configuration column as a `Configuration` (None for a shot without one: a dark frame)."""
    data = json.loads(text)
    return None if data is None else Configuration.from_dict(data)


# -- writes --------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ImageRecord:
    """One ingested image version, as it crosses from ingest into the catalogue."""

    shot_id: int
    raw_sha256: str
    raw_bytes: int
    recipe: dict
    object_sha256: str
    object_bytes: int
    mask_sha256: str | None
    mask_bytes: int
    width: int
    height: int
    iso: float
    exposure_s: float
    f_number: float
    scale: float
    clipped_fraction: float
    dark_image_id: int | None
    seconds: float
    flat_image_id: int | None = None  # the flat field it was divided by (its recipe's `flat` says which file)


@dataclass(frozen=True)
class RenderRecord:
    """One render of a shot's configuration, as it crosses into the catalogue."""

    shot_id: int
    image_id: int
    model: str
    parameters: dict
    quality: str
    spp: int
    seed: int
    width: int
    height: int
    seconds: float
    noise: float
    fibers_kept: int
    control_points: int
    variant: str
    object_sha256: str
    object_bytes: int
    fit_id: int | None = None  # the fit whose parameters it rendered, if any
    job_key: str | None = None  # the content address of its inputs (`swatchlab.jobs.RenderJob.key`)
    target_noise: float | None = None  # the noise it rendered to; None: a fixed spp


@dataclass(frozen=True)
class FitRecord:
    """A fit of one material's parameters, as it crosses into the catalogue."""

    session: str
    material: str
    model: str
    calibration_id: int | None
    parameters: dict
    initial: dict
    settings: dict
    history: dict  # losses and parameter trajectories per iteration
    loss: float
    iterations: int
    seconds: float
    variant: str
    plot: str | None


@dataclass(frozen=True)
class EvaluationRecord:
    """A fit's render of one shot and its error against the calibrated photograph."""

    render: RenderRecord
    split: str
    loss: float
    rmse: float
    pixels: int


@dataclass(frozen=True)
class ComparisonRecord:
    """A comparison of one render with its calibrated photograph, as it crosses into the catalogue (its
    images, photo and error images, go beside it as objects)."""

    render_id: int
    image_id: int
    shot_id: int
    calibration_id: int | None
    model: str
    split: str
    aligned: bool
    shift_y: float
    shift_x: float
    rmse: float
    relative_mse: float
    relative_epsilon: float
    ssim: float
    ssim_exposure: float
    flip: float
    delta_e: float
    pixels: int
    seconds: float
    # The metrics at the scale a procedural fabric can match (`compare.texture`) and the yarn period in pixels
    # they were computed at: None in a comparison made before them (catalogue schema 6) or where not defined
    # (a black photograph; no frequency band above the yarn scale).
    yarn_scale_px: float | None = field(default=None, kw_only=True)
    yarn_scale_error: float | None = field(default=None, kw_only=True)
    histogram_distance: float | None = field(default=None, kw_only=True)
    spectrum_distance: float | None = field(default=None, kw_only=True)
    # Whether the spectrum distance took the render's noise out (`compare.texture`); None in a
    # comparison made before (catalogue schema 8).
    spectrum_noise_removed: bool | None = field(default=None, kw_only=True)
    # The weave's period in pixels in the photograph and in the render (`compare.texture.weave_period`): does
    # the render show the weave at its period? None before (catalogue schema 9), or where neither shows one.
    # Both along `weave_direction_deg`, the photograph's strongest frequency's (None before schema 11, when the
    # periods were each image's radially averaged spectrum's peak).
    photo_period_px: float | None = field(default=None, kw_only=True)
    render_period_px: float | None = field(default=None, kw_only=True)
    weave_direction_deg: float | None = field(default=None, kw_only=True)
    # The version of the metrics' definitions that computed it (`compare.metrics.METRICS_VERSION`); None before
    # schema 11. A comparison at an older version is made again.
    metrics_version: int | None = field(default=None, kw_only=True)

    @property
    def metrics(self) -> dict[str, float]:
        """The metrics by their vocabulary names (`configuration.vocabulary.METRIC_NAMES`)."""
        return {name: getattr(self, name) for name in METRIC_NAMES}


@dataclass(frozen=True, kw_only=True)
class _Stored:
    """A read record that is the write record it was stored from (`RECORD`), plus its id and time."""

    RECORD: ClassVar[type]
    id: int
    created_at: str

    def as_record(self, **changes: Any):
        """The `RECORD` to catalogue this again (the same objects for another shot), with `changes`."""
        return self.RECORD(**{**{f.name: getattr(self, f.name) for f in fields(self.RECORD)}, **changes})


# -- reads ---------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StoredManifest(_FromRow):
    """One version of a session's manifest: its text and the folder its files were read from."""

    id: int
    session_id: int
    sha256: str
    root: str
    text: str
    created_at: str



@dataclass(frozen=True, kw_only=True)
class StoredImage(_Stored, ImageRecord):
    """One ingested image version: the record it was written from (`recipe` decoded, the objects' sizes as the
    catalogue holds them), with its id and time."""

    RECORD = ImageRecord

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> StoredImage:
        """From a row of `images.*` with its objects' sizes (`IMAGE_COLUMNS`)."""
        return _from_row(cls, row, recipe=json.loads(row["recipe"]))



# What a read of images selects: every column, and its objects' sizes (joined from `objects`; no mask: 0).
IMAGE_COLUMNS = "images.*, image_object.bytes AS object_bytes, COALESCE(mask_object.bytes, 0) AS mask_bytes"
IMAGE_OBJECTS = ("JOIN objects AS image_object ON image_object.sha256 = images.object_sha256"
                 " LEFT JOIN objects AS mask_object ON mask_object.sha256 = images.mask_sha256")  # fmt: skip


@dataclass(frozen=True)
class ShotImage:
    """A shot of a session's newest manifest with its newest image: what the later stages work from."""

    shot_id: int
    shot_index: int
    file: str
    role: str  # chart | sample | dark
    material: str | None
    split: str | None  # fit | holdout (samples)
    configuration: Configuration | None
    image_id: int
    object_sha256: str
    mask_sha256: str | None
    width: int
    height: int
    scale: float
    clipped_fraction: float

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> ShotImage:
        """Of a row of the shot's columns and its image's (`image_id` for the image's `id`)."""
        return _from_row(cls, row, configuration=decode_configuration(row["configuration"]))


@dataclass(frozen=True, kw_only=True)
class StoredRender(_Stored, RenderRecord):
    """One catalogued render: the record it was written from (`parameters` decoded, `object_bytes` its
    object's size as the catalogue holds it), with its id and time."""

    RECORD = RenderRecord

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> StoredRender:
        """From a row of `renders.*` with the object's size as `object_bytes` (`RENDER_COLUMNS`)."""
        return _from_row(cls, row, parameters=json.loads(row["parameters"]))



# What a read of renders selects: every column, and its object's size (joined from `objects`).
RENDER_COLUMNS = "renders.*, objects.bytes AS object_bytes"
RENDER_OBJECTS = "JOIN objects ON objects.sha256 = renders.object_sha256"


@dataclass(frozen=True)
class ShotRender:
    """The newest render of one model of a sample shot's newest image, with the shot it renders."""

    render: StoredRender
    shot_index: int
    file: str
    material: str
    split: str
    configuration: Configuration

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> ShotRender:
        return cls(render=StoredRender.from_row(row), shot_index=row["shot_index"], file=row["file"],
                   material=row["material"], split=row["split"],
                   configuration=decode_configuration(row["configuration"]))  # fmt: skip


@dataclass(frozen=True, eq=False)
class StoredCalibration:
    """One colour calibration of a chart shot: its 3 x 3 matrix (read-only numpy) and the whole `calib` report."""

    id: int
    shot_id: int
    image_id: int
    matrix: np.ndarray
    anchor_index: int
    white_residual: float
    mean_delta_e: float
    verdict: str
    report: dict
    spp: int
    seconds: float
    created_at: str

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> StoredCalibration:
        matrix = np.array(json.loads(row["matrix"]), dtype=np.float64)
        matrix.setflags(write=False)
        return _from_row(cls, row, matrix=matrix, report=json.loads(row["report"]))


@dataclass(frozen=True)
class StoredFit:
    """One fit of a material (`parameters`, `initial`, `settings` and `history` decoded)."""

    id: int
    session_id: int
    material: str
    model: str
    calibration_id: int | None
    parameters: dict
    initial: dict
    settings: dict
    history: dict
    loss: float
    iterations: int
    seconds: float
    variant: str
    plot: str | None
    created_at: str

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> StoredFit:
        decoded = {name: json.loads(row[name]) for name in ("parameters", "initial", "settings", "history")}
        return _from_row(cls, row, **decoded)


@dataclass(frozen=True)
class StoredEvaluation(_FromRow):
    """A fit's error on one shot, with the shot's file and the evaluation render's object."""

    id: int
    fit_id: int
    shot_id: int
    render_id: int
    split: str
    loss: float
    rmse: float
    pixels: int
    file: str
    render_sha256: str



@dataclass(frozen=True)
class StoredComparison(ComparisonRecord):
    """One catalogued comparison (the record it was written from, and its id, images and time), with its shot
    (file, material, index) and its render (object, fit, quality)."""

    id: int
    photo_sha256: str
    relative_sha256: str
    false_colour_sha256: str
    flip_sha256: str
    created_at: str
    file: str
    material: str
    shot_index: int
    render_sha256: str
    fit_id: int | None
    quality: str
    spp: int
    render_noise: float  # the render's relative noise per value (`render_backend.noise.relative_noise`)

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> StoredComparison:
        removed = row["spectrum_noise_removed"]
        return _from_row(cls, row, aligned=bool(row["aligned"]),
                         spectrum_noise_removed=None if removed is None else bool(removed))  # fmt: skip

    @property
    def images(self) -> dict[str, str]:
        """The object of each of its images (`COMPARISON_IMAGES`: the photo, then the error images)."""
        return {name: getattr(self, f"{name}_sha256") for name in COMPARISON_IMAGES}


@dataclass(frozen=True)
class MetricMeans:
    """The mean of each metric over a group of comparisons of one material, model and split; a metric with no
    finite value in the group is None. `shots`: how many comparisons the group holds."""

    material: str
    model: str
    split: str
    shots: int
    means: dict[str, float | None]

    def as_dict(self) -> dict:
        """{material, model, split, shots, <metric>: mean, ...}, as the compare report prints it."""
        return {"material": self.material, "model": self.model, "split": self.split, "shots": self.shots,
                **self.means}  # fmt: skip
