"""The workspace: SQLite settings, forward migrations, the content-addressed EXR store, integrity checks."""

import sqlite3
import subprocess
import sys

import numpy as np
import pytest

from catalog import ObjectStore, Workspace, content_sha256, read_exr
from catalog.exr_io import write_exr
from catalog.schema import SCHEMA_VERSION
from catalog.workspace import ImageRecord


def test_sqlite_settings_and_schema_version(tmp_path):
    with Workspace(tmp_path / "ws") as workspace:
        assert workspace.db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert workspace.db.execute("PRAGMA foreign_keys").fetchone()[0] == 1
        assert workspace.db.execute("PRAGMA busy_timeout").fetchone()[0] > 0
        assert workspace.schema_version == SCHEMA_VERSION
    # Opening again does not migrate twice.
    with Workspace(tmp_path / "ws") as workspace:
        assert workspace.schema_version == SCHEMA_VERSION


def test_migrations_run_forward_from_an_older_catalogue(tmp_path, monkeypatch):
    from catalog import schema
    from catalog import workspace as workspace_module

    extra = "CREATE TABLE later_stage (id INTEGER PRIMARY KEY, note TEXT)"
    with Workspace(tmp_path / "ws") as workspace:
        workspace.record_manifest("s", "/x", "text", "sha")
    monkeypatch.setattr(workspace_module, "MIGRATIONS", (*schema.MIGRATIONS, extra))
    monkeypatch.setattr(workspace_module, "SCHEMA_VERSION", SCHEMA_VERSION + 1)
    with Workspace(tmp_path / "ws") as workspace:
        assert workspace.schema_version == SCHEMA_VERSION + 1
        assert workspace.db.execute("SELECT name FROM sessions").fetchone()[0] == "s"  # data kept
        workspace.db.execute("INSERT INTO later_stage(note) VALUES ('ok')")


def test_a_newer_catalogue_is_refused(tmp_path):
    Workspace(tmp_path / "ws").close()
    db = sqlite3.connect(tmp_path / "ws" / "catalog.sqlite")
    db.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 5}")
    db.close()
    with pytest.raises(RuntimeError, match="newer than this swatchlab understands"):
        Workspace(tmp_path / "ws")


def test_foreign_keys_are_enforced(tmp_path):
    with Workspace(tmp_path / "ws") as workspace, pytest.raises(sqlite3.IntegrityError):
        workspace.db.execute(
            "INSERT INTO shots(manifest_id, shot_index, file, role, configuration) VALUES (999, 0, 'a', 'dark', 'null')"
        )


def test_object_store_round_trip_and_content_address(tmp_path):
    store = ObjectStore(tmp_path / "objects")
    rgb = np.random.default_rng(0).random((5, 7, 3), dtype=np.float32)
    sha, size = store.put({"RGB": rgb})
    assert sha == content_sha256({"RGB": rgb})
    path = store.path(sha)
    assert path.parent.name == sha[:2] and path.name == sha[2:] + ".exr" and path.stat().st_size == size
    np.testing.assert_array_equal(store.get(sha)["RGB"], rgb)
    # The same content is the same object whatever the compression; nothing is rewritten.
    mtime = path.stat().st_mtime_ns
    assert store.put({"RGB": rgb}, compression="zip") == (sha, size)
    assert path.stat().st_mtime_ns == mtime
    # Any change of content, dtype or shape is another address.
    other = rgb.copy()
    other[0, 0, 0] += 1e-6
    assert content_sha256({"RGB": other}) != sha
    assert content_sha256({"RGB": rgb.astype(np.float16)}) != sha
    assert content_sha256({"RGB": rgb.reshape(7, 5, 3)}) != sha
    assert list(store.tmp_dir.iterdir()) == []


@pytest.mark.parametrize("compression", ["none", "zip", "zips", "piz"])
def test_exr_compressions_are_lossless_for_float32(tmp_path, compression):
    store = ObjectStore(tmp_path / "objects")
    rgb = np.random.default_rng(1).random((16, 16, 3), dtype=np.float32)
    sha, _ = store.put({"RGB": rgb}, compression=compression)
    np.testing.assert_array_equal(read_exr(store.path(sha))["RGB"], rgb)


def test_writing_leaves_the_callers_channels_untouched(tmp_path):
    """OpenEXR.File swaps a dict's arrays for Channel objects; the store hashes the caller's dict meanwhile."""
    rgb = np.ones((8, 8, 3), dtype=np.float32)
    channels = {"RGB": rgb}
    write_exr(tmp_path / "a.exr", channels, compression="zips")
    assert channels["RGB"] is rgb


def test_rejects_bad_object_ids_and_bad_channels(tmp_path):
    store = ObjectStore(tmp_path / "objects")
    for bad in ("../../etc/passwd", "ab", "G" * 64):
        with pytest.raises(ValueError, match="64 lowercase hex"):
            store.path(bad)
    with pytest.raises(ValueError, match="float32 or float16"):
        store.put({"RGB": np.zeros((2, 2, 3), dtype=np.float64)})
    assert list(store.tmp_dir.iterdir()) == []


def test_a_failed_write_leaves_no_file(tmp_path, monkeypatch):
    from catalog import object_store

    def explode(path, channels, compression):
        with open(path, "wb") as handle:
            handle.write(b"half an exr")
        raise OSError("disk full")

    monkeypatch.setattr(object_store, "write_exr", explode)
    store = ObjectStore(tmp_path / "objects")
    with pytest.raises(OSError, match="disk full"):
        store.put({"RGB": np.zeros((2, 2, 3), np.float32)})
    assert store.all_ids() == set() and list(store.tmp_dir.iterdir()) == []


def test_temporaries_of_dead_writers_are_swept_and_live_ones_kept(tmp_path):
    store = ObjectStore(tmp_path / "objects")
    dead = store.tmp_dir / "999999999-abc.exr"
    dead.write_bytes(b"partial")
    alive = store.tmp_dir / "1-def.exr"
    alive.write_bytes(b"in flight")
    # A writer in another process holds its temp file's lock until it finishes or dies.
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import fcntl, os, sys, time; fd = os.open(sys.argv[1], os.O_RDONLY);"
            " fcntl.flock(fd, fcntl.LOCK_EX); print('locked', flush=True); time.sleep(60)",
            str(alive),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        assert store.sweep_temporaries() == [dead]
        assert alive.exists() and not dead.exists()
    finally:
        holder.kill()
        holder.wait()
    assert store.sweep_temporaries() == [alive]


def _record(shot_id: int, sha: str) -> ImageRecord:
    return ImageRecord(
        shot_id=shot_id,
        raw_sha256="r" * 64,
        raw_bytes=1,
        recipe={"v": 1},
        object_sha256=sha,
        object_bytes=1,
        mask_sha256=None,
        mask_bytes=0,
        width=2,
        height=2,
        iso=100,
        exposure_s=0.01,
        f_number=8,
        scale=1.0,
        clipped_fraction=0.0,
        dark_image_id=None,
        seconds=0.0,
    )


def test_rows_need_their_objects_and_verify_finds_every_fault(tmp_path):
    with Workspace(tmp_path / "ws") as workspace:
        _, manifest_id = workspace.record_manifest("s", "/x", "text", "sha")
        shot_id = workspace.record_shot(
            manifest_id, 0, file="a", role="sample", material="m", split="fit", configuration={}
        )
        with pytest.raises(RuntimeError, match="not in the store"):
            workspace.add_image(_record(shot_id, "a" * 64))
        assert workspace.db.execute("SELECT COUNT(*) FROM images").fetchone()[0] == 0

        kept, _ = workspace.objects.put({"RGB": np.ones((2, 2, 3), np.float32)})
        workspace.add_image(_record(shot_id, kept))
        assert workspace.verify(rehash=True).ok

        orphan, _ = workspace.objects.put({"RGB": np.zeros((2, 2, 3), np.float32)})
        (workspace.objects.tmp_dir / "1-x.exr").write_bytes(b"")
        path = workspace.objects.path(kept)
        path.write_bytes(path.read_bytes()[:100])  # truncated behind the store's back
        report = workspace.verify(rehash=True)
        assert report.orphaned == [orphan]
        assert report.corrupt == [kept]
        assert report.temporaries and not report.ok
        path.unlink()
        assert workspace.verify().missing == [kept]
