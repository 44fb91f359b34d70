"""The workspace: a SQLite catalogue and a content-addressed store of linear float32 OpenEXR images."""

from catalog.exr_io import read_exr, write_exr
from catalog.integrity import VerifyReport
from catalog.object_store import ObjectStore, content_sha256
from catalog.records import (
    ComparisonRecord,
    EvaluationRecord,
    FitRecord,
    ImageRecord,
    MetricMeans,
    RenderRecord,
    ShotImage,
    ShotRender,
    StoredCalibration,
    StoredComparison,
    StoredEvaluation,
    StoredFit,
    StoredImage,
    StoredManifest,
    StoredRender,
)
from catalog.workspace import Workspace, default_workspace_path

__all__ = [
    "ComparisonRecord",
    "EvaluationRecord",
    "FitRecord",
    "ImageRecord",
    "MetricMeans",
    "ObjectStore",
    "RenderRecord",
    "ShotImage",
    "ShotRender",
    "StoredCalibration",
    "StoredComparison",
    "StoredEvaluation",
    "StoredFit",
    "StoredImage",
    "StoredManifest",
    "StoredRender",
    "VerifyReport",
    "Workspace",
    "content_sha256",
    "default_workspace_path",
    "read_exr",
    "write_exr",
]
