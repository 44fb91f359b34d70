"""The workspace: a SQLite catalogue and a content-addressed store of linear float32 OpenEXR images."""

from catalog.exr_io import read_exr, write_exr
from catalog.object_store import ObjectStore, content_sha256
from catalog.workspace import Workspace, default_workspace_path

__all__ = [
    "ObjectStore",
    "Workspace",
    "content_sha256",
    "default_workspace_path",
    "read_exr",
    "write_exr",
]
