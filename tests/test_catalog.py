"""The workspace: SQLite settings, forward migrations, the content-addressed EXR store, integrity checks, typed
reads and the one aggregate of comparison metrics."""

import math
import sqlite3
import subprocess
import sys

import numpy as np
import pytest

from catalog import ComparisonRecord, ImageRecord, ObjectStore, RenderRecord, Workspace, content_sha256, read_exr
from catalog.exr_io import write_exr
from catalog.records import COMPARISON_IMAGES
from catalog.schema import SCHEMA_VERSION
from configuration import Configuration
from configuration.vocabulary import METRIC_NAMES


def test_sqlite_settings_and_schema_version(tmp_path):
    with Workspace(tmp_path / "ws") as workspace:
        assert workspace.database.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert workspace.database.execute("PRAGMA foreign_keys").fetchone()[0] == 1
        assert workspace.database.execute("PRAGMA busy_timeout").fetchone()[0] > 0
        assert workspace.schema_version == SCHEMA_VERSION
    # Opening again does not migrate twice.
    with Workspace(tmp_path / "ws") as workspace:
        assert workspace.schema_version == SCHEMA_VERSION


def test_migrations_run_forward_from_an_older_catalogue(tmp_path, monkeypatch):
    from catalog import database, schema

    extra = "CREATE TABLE later_stage (id INTEGER PRIMARY KEY, note TEXT)"
    with Workspace(tmp_path / "ws") as workspace:
        workspace.images.add_manifest("s", "/x", "text", "sha")
    monkeypatch.setattr(database, "MIGRATIONS", (*schema.MIGRATIONS, extra))
    monkeypatch.setattr(database, "SCHEMA_VERSION", SCHEMA_VERSION + 1)
    with Workspace(tmp_path / "ws") as workspace:
        assert workspace.schema_version == SCHEMA_VERSION + 1
        assert workspace.database.execute("SELECT name FROM sessions").fetchone()[0] == "s"  # data kept
        workspace.database.execute("INSERT INTO later_stage(note) VALUES ('ok')")


def test_a_newer_catalogue_is_refused(tmp_path):
    Workspace(tmp_path / "ws").close()
    db = sqlite3.connect(tmp_path / "ws" / "catalog.sqlite")
    db.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 5}")
    db.close()
    with pytest.raises(RuntimeError, match="newer than this swatchlab understands"):
        Workspace(tmp_path / "ws")


def test_foreign_keys_are_enforced(tmp_path):
    with Workspace(tmp_path / "ws") as workspace, pytest.raises(sqlite3.IntegrityError):
        workspace.database.execute(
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
        _, manifest_id = workspace.images.add_manifest("s", "/x", "text", "sha")
        shot_id = workspace.images.add_shot(
            manifest_id, 0, file="a", role="sample", material="m", split="fit", configuration=None
        )
        with pytest.raises(RuntimeError, match="not in the store"):
            workspace.images.add(_record(shot_id, "a" * 64))
        assert workspace.database.execute("SELECT COUNT(*) FROM images").fetchone()[0] == 0

        kept, _ = workspace.objects.put({"RGB": np.ones((2, 2, 3), np.float32)})
        workspace.images.add(_record(shot_id, kept))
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


def _configuration(azimuth: float) -> Configuration:
    from configuration.configuration import Camera, Light, SamplePlacement, Spectrum

    light = Light(position=(math.cos(azimuth), math.sin(azimuth), 1.0), spectrum=Spectrum("d65"), intensity_w_sr=2.0)
    camera = Camera(position=(0.0, -0.3, 0.4), target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0), fov_deg=20.0)
    return Configuration(camera=camera, light=light, sample=SamplePlacement(size_m=(0.05, 0.04)))


def _render_record(shot_id: int, image_id: int, model: str, sha: str) -> RenderRecord:
    return RenderRecord(shot_id=shot_id, image_id=image_id, model=model, parameters={"c_r": [0.5, 0.4, 0.3]},
                        quality="preview", spp=4, seed=0, width=2, height=2, seconds=0.0, noise=0.1, fibers_kept=1,
                        control_points=4, variant="scalar_rgb", object_sha256=sha, object_bytes=1)  # fmt: skip


def _comparison(render_id: int, image_id: int, shot_id: int, model: str, split: str, metrics: dict) -> ComparisonRecord:
    return ComparisonRecord(render_id=render_id, image_id=image_id, shot_id=shot_id, calibration_id=None, model=model,
                            split=split, aligned=False, shift_y=0.0, shift_x=0.0, relative_epsilon=0.01,
                            ssim_exposure=1.0, pixels=4, seconds=0.0, **metrics)  # fmt: skip


def _session_with_comparisons(workspace: Workspace, rng) -> dict[int, tuple]:
    """Two materials, fit and held-out shots, two models; some metrics infinite, shot 4 compared twice.
    Returns every comparison written: id -> (material, model, split, metrics)."""
    sha, size = workspace.objects.put({"RGB": np.ones((2, 2, 3), np.float32)})
    objects = {name: (sha, size) for name in COMPARISON_IMAGES}
    _, manifest_id = workspace.images.add_manifest("s", "/x", "text", "sha")
    written = {}
    for index in range(10):
        material, split = ("wool", "silk")[index % 2], ("fit", "fit", "holdout")[index % 3]
        shot_id = workspace.images.add_shot(manifest_id, index, file=f"{index}.dng", role="sample", material=material,
                                            split=split, configuration=_configuration(index).to_dict())  # fmt: skip
        image_id = workspace.images.add(_record(shot_id, sha))
        for model in ("fiber", "microflake"):
            render_id = workspace.renders.add(_render_record(shot_id, image_id, model, sha))
            for attempt in range(2 if index == 4 else 1):
                metrics = {name: float(rng.random()) for name in METRIC_NAMES}
                if (index + attempt) % 4 == 0:
                    metrics["flip"] = math.inf  # not finite: left out of the mean
                if (material, model, split) == ("silk", "microflake", "holdout"):
                    metrics["ssim"] = -math.inf  # no finite value in the whole group: a None mean
                record = _comparison(render_id, image_id, shot_id, model, split, metrics)
                written[workspace.comparisons.add(record, objects)] = (material, model, split, metrics)
    return written


def _plain_means(written: dict[int, tuple], ids) -> dict[tuple, tuple[int, dict]]:
    """(shots, mean of each metric's finite values or None) per (material, model, split), in plain Python."""
    groups: dict[tuple, list[dict]] = {}
    for comparison_id in ids:
        material, model, split, metrics = written[comparison_id]
        groups.setdefault((material, model, split), []).append(metrics)
    means = {}
    for key, members in groups.items():
        values = {name: [m[name] for m in members if math.isfinite(m[name])] for name in METRIC_NAMES}
        means[key] = (len(members), {name: sum(v) / len(v) if v else None for name, v in values.items()})
    return means


def _assert_same_means(aggregated, plain) -> None:
    assert [(m.material, m.model, m.split) for m in aggregated] == sorted(plain)
    for means in aggregated:
        shots, expected = plain[means.material, means.model, means.split]
        assert means.shots == shots and means.means == pytest.approx(expected), (means, expected)


def test_the_aggregate_query_gives_the_plain_mean_of_the_finite_values(tmp_path):
    with Workspace(tmp_path / "ws") as workspace:
        written = _session_with_comparisons(workspace, np.random.default_rng(0))
        newest = [c.id for c in workspace.comparisons.of_session("s")]
        assert len(newest) == 20 and len(written) == 22  # shot 4's older comparisons are superseded
        plain = _plain_means(written, newest)
        _assert_same_means(workspace.comparisons.means_of_session("s"), plain)
        assert plain["silk", "microflake", "holdout"][1]["ssim"] is None
        assert any(m["flip"] == math.inf for *_, m in written.values())
        # Over chosen comparisons (a compare run's), an older one among them.
        chosen = [min(written), *newest[::3]]
        _assert_same_means(workspace.comparisons.means_of(chosen), _plain_means(written, set(chosen)))
        # NaN never reaches the catalogue: SQLite stores it as NULL, which the metric columns refuse.
        c = workspace.comparisons.of_session("s")[0]
        nan = {name: math.nan if name == "rmse" else 0.5 for name in METRIC_NAMES}
        with pytest.raises(sqlite3.IntegrityError, match="NOT NULL"):
            workspace.comparisons.add(_comparison(c.render_id, c.image_id, c.shot_id, c.model, c.split, nan),
                                      {name: (c.photo_sha256, 1) for name in COMPARISON_IMAGES})
    # The gallery shows the same aggregate, None where a model has no comparison of a material's split.
    from web import gallery_data

    with Workspace(tmp_path / "ws", read_only=True) as workspace:
        materials = {m["name"]: m for m in gallery_data.materials(workspace, "s")["materials"]}
    for (material, model, split), (_, expected) in plain.items():
        assert materials[material]["errors"][model][split] == pytest.approx(expected)


def test_reads_return_records_with_their_json_decoded(tmp_path):
    with Workspace(tmp_path / "ws") as workspace:
        _session_with_comparisons(workspace, np.random.default_rng(1))
        shots = workspace.images.of_session("s")
        assert [s.shot_index for s in shots] == list(range(10))
        assert isinstance(shots[3].configuration, Configuration) and shots[3].configuration == _configuration(3)
        assert (shots[3].file, shots[3].role, shots[3].material, shots[3].split) == ("3.dng", "sample", "silk", "fit")
        image = workspace.images.get(shots[3].image_id)
        assert image.recipe == {"v": 1} and image.object_sha256 == shots[3].object_sha256
        (render, *_) = workspace.renders.of_session("s")
        assert render.configuration == _configuration(0) and render.render.parameters == {"c_r": [0.5, 0.4, 0.3]}
        assert workspace.renders.newest(render.render.image_id, "fiber") == render.render
        comparison = workspace.comparisons.of_session("s")[0]
        assert comparison.aligned is False and set(comparison.metrics) == set(METRIC_NAMES)
        assert comparison.render_sha256 == render.render.object_sha256
        report = {"matrix": [[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]], "anchor_index": 18,
                  "white_residual": 0.0, "delta_e": {"mean": 0.7}, "verdict": "good"}  # fmt: skip
        workspace.calibrations.add(shot_id=shots[0].shot_id, image_id=shots[0].image_id, report=report, spp=1,
                                   seconds=0.0)  # fmt: skip
        calibration = workspace.calibrations.newest("s")
        np.testing.assert_array_equal(calibration.matrix, 2 * np.eye(3))
        assert calibration.report == report and calibration.mean_delta_e == 0.7
        assert workspace.calibrations.newest("nope") is None and workspace.images.newest_manifest("nope") is None
        assert workspace.images.newest_manifest("s").text == "text" and workspace.images.sessions() == ["s"]
        assert workspace.database.knows_object(shots[0].object_sha256) and workspace.verify(rehash=True).ok


def test_a_schema_6_catalogue_migrates_and_its_old_comparisons_lack_the_new_metrics(tmp_path, monkeypatch):
    """A workspace made by the schema of before the yarn-scale metrics (6 migrations) opens; its comparisons read
    back with those metrics None (missing, not an error) in the records, the aggregate, the gallery's data and
    pages, and a comparison made after the migration has them."""
    from starlette.testclient import TestClient

    from catalog import database, schema
    from web import create_app, gallery_data

    new = ("yarn_scale_error", "histogram_distance", "spectrum_distance")
    old = {"rmse": 0.1, "relative_mse": 0.2, "ssim": 0.7, "flip": 0.3, "delta_e": 2.0}
    assert set(METRIC_NAMES) == {*old, *new}
    root = tmp_path / "ws"
    with monkeypatch.context() as patch:
        patch.setattr(database, "MIGRATIONS", schema.MIGRATIONS[:6])
        patch.setattr(database, "SCHEMA_VERSION", 6)
        with Workspace(root) as workspace:
            assert workspace.schema_version == 6
            columns = {row["name"] for row in workspace.database.all("PRAGMA table_info(comparisons)")}
            assert not columns & {*new, "yarn_scale_px"}
            sha, _ = workspace.objects.put({"RGB": np.ones((2, 2, 3), np.float32)})
            _, manifest_id = workspace.images.add_manifest("s", "/x", "text", "sha")
            shot_id = workspace.images.add_shot(manifest_id, 0, file="0.dng", role="sample", material="wool",
                                                split="fit", configuration=_configuration(0).to_dict())  # fmt: skip
            # An image row as schema 6 has it (this swatchlab's ImageRecord has columns added since: flat_image_id).
            image = {k: v for k, v in vars(_record(shot_id, sha)).items() if k not in ("object_bytes", "mask_bytes",
                                                                                        "flat_image_id")}  # fmt: skip
            with workspace.database.transaction():
                workspace.database.register_objects([(sha, 1)])
                image_id = workspace.database.insert("images", {**image, "recipe": "{}", "created_at": "2024-01-01"})
            render_id = workspace.renders.add(_render_record(shot_id, image_id, "fiber", sha))
            row = {"render_id": render_id, "image_id": image_id, "shot_id": shot_id, "calibration_id": None,
                   "model": "fiber", "split": "fit", "aligned": 0, "shift_y": 0.0, "shift_x": 0.0,
                   "relative_epsilon": 0.01, "ssim_exposure": 1.0, "pixels": 4, "seconds": 0.0,
                   "created_at": "2024-01-01T00:00:00Z", **old,
                   **{f"{name}_sha256": sha for name in COMPARISON_IMAGES}}  # fmt: skip
            with workspace.database.transaction():
                workspace.database.insert("comparisons", row)

    with Workspace(root) as workspace:  # migrated forward on open
        assert workspace.schema_version == SCHEMA_VERSION
        (stored,) = workspace.comparisons.of_session("s")
        assert stored.metrics == {**old, **dict.fromkeys(new)} and stored.yarn_scale_px is None
        (means,) = workspace.comparisons.means_of_session("s")
        assert means.means == pytest.approx({**old, **dict.fromkeys(new)})
        # A comparison made now has them; the aggregate averages the values there are.
        record = _comparison(render_id, image_id, shot_id, "fiber", "fit",
                             {**{k: 2 * v for k, v in old.items()}, **dict.fromkeys(new, 0.5)})  # fmt: skip
        workspace.comparisons.add(record, {name: (stored.photo_sha256, 1) for name in COMPARISON_IMAGES})
        (means,) = workspace.comparisons.means_of([stored.id, stored.id + 1])
        assert means.means == pytest.approx({**{k: 1.5 * v for k, v in old.items()}, **dict.fromkeys(new, 0.5)})
        workspace.database.execute("DELETE FROM comparisons WHERE id = ?", (stored.id + 1,))

    with Workspace(root, read_only=True) as workspace:
        shot = gallery_data.shot(workspace, "s", shot_id)
        assert shot["panes"][1]["metrics"] == {**old, **dict.fromkeys(new)}
        for name in new:  # sortable, the missing value last
            listed = gallery_data.configurations(workspace, "s", "wool", sort=name, model="fiber")
            assert listed["items"][0]["metrics"]["fiber"][name] is None
        session = gallery_data.materials(workspace, "s")
        assert session["materials"][0]["errors"]["fiber"]["fit"] == pytest.approx({**old, **dict.fromkeys(new)})
    client = TestClient(create_app(root))
    page = client.get(f"/s/s/shot/{shot_id}")
    assert page.status_code == 200
    for name in new:
        assert f'data-metric="{name}"' in page.text and f">{gallery_data.METRIC_INFO[name]['label']}<" in page.text
    row = page.text.split('id="shot-metrics"')[1].split("<tbody>")[1].split("</tr>")[0]
    assert row.count("<td>–</td>") == len(new) + 3  # the new metrics, the fit, the yarn scale, the weave period: missing
    assert client.get("/s/s/m/wool?sort=spectrum_distance").status_code == 200
    assert client.get("/s/s").status_code == 200
