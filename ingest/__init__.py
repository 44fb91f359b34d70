"""Ingest: the session manifest, linear raw decoding, exposure/ISO normalisation, into the workspace."""

from ingest.exposure import exposure_scale, resolve_exposure
from ingest.manifest import CaptureSession, Exposure, ManifestError, Shot, load_session, parse_session
from ingest.pipeline import IngestReport, IngestSettings, ShotOutcome, ingest_session
from ingest.raw_decode import DEMOSAIC_MODES, LinearImage, RawDecodeError, RawFile

__all__ = [
    "DEMOSAIC_MODES",
    "CaptureSession",
    "Exposure",
    "IngestReport",
    "IngestSettings",
    "LinearImage",
    "ManifestError",
    "RawDecodeError",
    "RawFile",
    "Shot",
    "ShotOutcome",
    "exposure_scale",
    "ingest_session",
    "load_session",
    "parse_session",
    "resolve_exposure",
]
