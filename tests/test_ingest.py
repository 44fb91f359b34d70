"""`swatchlab ingest` end to end: real DNGs in, normalised images and catalogue rows out."""

import json
import os
import sqlite3

import numpy as np
import pytest
from conftest import REFERENCE, capture, gradient_scene, run_cli, sample_shot

from catalog import Workspace
from ingest import IngestSettings, ingest_session, load_session
from ingest.dng_writer import DngExposure, write_dng

# One scene at five exposures; each lands the sensor inside its range.
EXPOSURES = [
    DngExposure(100, 0.01, 8.0),
    DngExposure(200, 0.005, 8.0),
    DngExposure(400, 0.01, 16.0),
    DngExposure(50, 0.02, 8.0),
    DngExposure(800, 1 / 400, 11.0),
]


def ingest_json(session_dir, workspace_dir, *extra):
    result = run_cli("ingest", str(session_dir), "--workspace", str(workspace_dir), "--json", *extra)
    return result.returncode, json.loads(result.stdout) if result.stdout.strip() else None, result.stderr


@pytest.mark.parametrize("demosaic", ["half", "full"])
def test_five_exposures_normalise_to_the_same_linear_values(session_folder, workspace_dir, demosaic):
    scene = gradient_scene()
    for i, exposure in enumerate(EXPOSURES):
        session_folder.add_dng(f"shot{i}.dng", scene, exposure)
    session = load_session(session_folder.write())
    with Workspace(workspace_dir) as workspace:
        report = ingest_session(session, workspace, IngestSettings(demosaic=demosaic))
        images = [workspace.objects.get(outcome.image)["RGB"] for outcome in report.shots]
    assert [o.status for o in report.shots] == ["ingested"] * 5
    reference = images[0]
    interior = (slice(4, -4), slice(4, -4))  # away from the demosaic's border handling
    for image, exposure in zip(images[1:], EXPOSURES[1:], strict=True):
        ratio = image[interior].mean(axis=(0, 1)) / reference[interior].mean(axis=(0, 1))
        np.testing.assert_allclose(ratio, 1.0, atol=0.005, err_msg=f"{exposure}")
        per_pixel = np.abs(image[interior] / reference[interior] - 1)
        assert np.median(per_pixel) < 0.005
    # And the reference exposure itself reproduces the scene's known values (scene 1.0 = 80% of range).
    expected = 0.8 * (16000 - 530) / (16000 - 500)
    half_scene = scene[::2, ::2] if demosaic == "half" else scene
    np.testing.assert_allclose(
        reference[interior].mean(axis=(0, 1)) / half_scene[interior].mean(axis=(0, 1)), expected, rtol=0.01
    )


def test_json_report_and_catalogue_rows(session_folder, workspace_dir):
    session_folder.add_dng("a.dng")
    session_folder.add_dng("b.dng", exposure=DngExposure(200, 0.01, 8.0))
    code, report, _ = ingest_json(session_folder.write(), workspace_dir, "--demosaic", "half")
    assert code == 0
    assert report["session"] == "test-session"
    a, b = report["shots"]
    assert set(a) >= {"file", "status", "image", "image_path", "scale", "clipped_fraction", "error"}
    assert a["status"] == "ingested" and a["error"] is None and a["scale"] == pytest.approx(1.0, rel=1e-6)
    assert b["scale"] == pytest.approx(0.5, rel=1e-6)
    assert os.path.isfile(a["image_path"]) and a["image"] in a["image_path"].replace("/", "")
    db = sqlite3.connect(workspace_dir / "catalog.sqlite")
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    rows = db.execute("SELECT object_sha256, iso, exposure_s, f_number, scale, width, height FROM images").fetchall()
    assert sorted(r[0] for r in rows) == sorted([a["image"], b["image"]])
    assert {r[1] for r in rows} == {100.0, 200.0}
    assert {(r[5], r[6]) for r in rows} == {(48, 32)}


def test_reingest_is_a_noop_and_a_changed_file_is_a_new_version(session_folder, workspace_dir):
    session_folder.add_dng("a.dng")
    session_folder.add_dng("b.dng")
    root = session_folder.write()
    code, first, _ = ingest_json(root, workspace_dir)
    assert code == 0 and {s["status"] for s in first["shots"]} == {"ingested"}
    code, second, _ = ingest_json(root, workspace_dir)
    assert code == 0 and {s["status"] for s in second["shots"]} == {"unchanged"}
    assert [s["image"] for s in second["shots"]] == [s["image"] for s in first["shots"]]

    write_dng(root / "b.dng", capture(gradient_scene(peak=0.3)), black_levels=(500, 510, 520, 530), white_level=16000)
    code, third, _ = ingest_json(root, workspace_dir)
    a, b = third["shots"]
    assert a["status"] == "unchanged" and not a["changed"]
    assert b["status"] == "ingested" and b["changed"] and b["image"] != first["shots"][1]["image"]
    with Workspace(workspace_dir) as workspace:
        assert workspace.database.execute("SELECT COUNT(*) FROM images").fetchone()[0] == 3
        # The old version is kept, never overwritten.
        assert workspace.objects.exists(first["shots"][1]["image"])
        # The table says so to a person too.
    table = run_cli("ingest", str(root), "--workspace", str(workspace_dir)).stdout
    assert "unchanged" in table


def test_a_new_demosaic_recipe_is_a_new_image_and_an_edited_manifest_reuses_images(session_folder, workspace_dir):
    session_folder.add_dng("a.dng")
    root = session_folder.write()
    _, half, _ = ingest_json(root, workspace_dir, "--demosaic", "half")
    _, full, _ = ingest_json(root, workspace_dir, "--demosaic", "full")
    assert full["shots"][0]["status"] == "ingested" and full["shots"][0]["image"] != half["shots"][0]["image"]
    session_folder.manifest["light"]["position"] = [0.1, 0.1, 0.5]
    session_folder.write()
    _, edited, _ = ingest_json(root, workspace_dir, "--demosaic", "half")
    assert edited["shots"][0]["status"] == "unchanged"
    assert edited["shots"][0]["image"] == half["shots"][0]["image"]
    with Workspace(workspace_dir) as workspace:
        latest = workspace.images.of_session("test-session")
        assert len(latest) == 1 and latest[0].configuration.light.position == (0.1, 0.1, 0.5)


def test_bad_files_fail_alone_with_one_line_errors(session_folder, workspace_dir):
    session_folder.add_dng("good.dng")
    good = (session_folder.root / "good.dng").read_bytes()
    (session_folder.root / "empty.dng").write_bytes(b"")
    (session_folder.root / "cut.dng").write_bytes(good[: len(good) // 3])
    (session_folder.root / "picture.dng").write_bytes(b"\x89PNG\r\n\x1a\n" + os.urandom(2000))
    (session_folder.root / "folder.dng").mkdir()
    for name in ("empty.dng", "cut.dng", "picture.dng", "folder.dng", "absent.dng"):
        session_folder.manifest["shots"].append(sample_shot(name))
    code, report, _stderr = ingest_json(session_folder.write(), workspace_dir)
    assert code == 1
    by_file = {s["file"]: s for s in report["shots"]}
    assert by_file["good.dng"]["status"] == "ingested"
    expected = {
        "empty.dng": "empty file",
        "cut.dng": "not a raw file",
        "picture.dng": "not a raw file",
        "folder.dng": "not a regular file (a directory)",
        "absent.dng": "not found",
    }
    for name, message in expected.items():
        assert by_file[name]["status"] == "failed" and message in by_file[name]["error"], by_file[name]
        assert "\n" not in by_file[name]["error"]
        assert by_file[name]["image"] is None
    with Workspace(workspace_dir) as workspace:
        assert workspace.database.execute("SELECT COUNT(*) FROM images").fetchone()[0] == 1
        assert workspace.verify(rehash=True).ok
    # Without --json, each failure is one line naming the file on stderr.
    plain = run_cli("ingest", str(session_folder.root), "--workspace", str(workspace_dir))
    assert plain.returncode == 1
    assert "ingest: empty.dng: empty file (0 bytes)" in plain.stderr


def test_invalid_manifest_exits_2_and_writes_nothing(session_folder, workspace_dir):
    session_folder.add_dng("a.dng")
    session_folder.manifest["shots"][0]["split"] = "training"
    result = run_cli("ingest", str(session_folder.write()), "--workspace", str(workspace_dir))
    assert result.returncode == 2
    assert "shot 1 (a.dng).split: expected one of fit, holdout" in result.stderr
    assert "session.toml" in result.stderr
    assert not workspace_dir.exists()  # the manifest is checked before the workspace is made


def test_missing_exposure_metadata_names_the_file_and_the_manifest_fills_it(session_folder, workspace_dir):
    bare = DngExposure(iso=None, exposure_s=None, f_number=None)
    session_folder.add_dng("bare.dng", mosaic=capture(gradient_scene(), DngExposure(200, 0.01, 8.0)), exposure=bare)
    code, report, _ = ingest_json(session_folder.write(), workspace_dir)
    assert code == 1
    assert "no iso, exposure_s, f_number in the file's metadata" in report["shots"][0]["error"]
    session_folder.manifest["shots"][0]["exposure"] = {"iso": 200, "exposure_s": 0.01, "f_number": 8.0}
    code, report, _ = ingest_json(session_folder.write(), workspace_dir)
    assert code == 0 and report["shots"][0]["scale"] == pytest.approx(0.5)


def test_dark_frames_are_subtracted_from_matching_shots(session_folder, workspace_dir):
    rng = np.random.default_rng(5)
    hot_pixels = np.zeros((64, 96, 3))
    hot_pixels[rng.integers(0, 64, 40), rng.integers(0, 96, 40)] = 0.2
    dark_mosaic = capture(hot_pixels)
    lit_mosaic = capture(gradient_scene() + hot_pixels)
    clean_mosaic = capture(gradient_scene())
    session_folder.add_dng("dark.dng", mosaic=dark_mosaic, shot={"file": "dark.dng", "role": "dark"})
    session_folder.add_dng("lit.dng", mosaic=lit_mosaic)
    session_folder.add_dng(
        "clean.dng", mosaic=clean_mosaic, exposure=DngExposure(400, 0.01, 16.0), shot=sample_shot("clean.dng")
    )
    code, report, _ = ingest_json(session_folder.write(), workspace_dir, "--demosaic", "half")
    assert code == 0
    _dark, lit, clean = report["shots"]
    assert lit["dark"] == "dark.dng" and clean["dark"] is None  # ISO 400 does not match the ISO 100 dark
    with Workspace(workspace_dir) as workspace:
        lit_image = workspace.objects.get(lit["image"])["RGB"]
        reference = Workspace(workspace_dir).objects.get(clean["image"])["RGB"]
    # The clean shot at 4x ISO and 1/4 aperture area has the same normalised signal, without hot pixels.
    np.testing.assert_allclose(lit_image, reference, atol=2e-4)


def test_jobs_2_gives_the_same_images_as_jobs_1(session_folder, tmp_path):
    for i in range(4):
        session_folder.add_dng(f"s{i}.dng", gradient_scene(peak=0.2 + 0.1 * i))
    root = session_folder.write()
    _, one, _ = ingest_json(root, tmp_path / "w1")
    code, two, _ = ingest_json(root, tmp_path / "w2", "--jobs", "2")
    assert code == 0
    assert [s["image"] for s in one["shots"]] == [s["image"] for s in two["shots"]]


def test_default_workspace_from_environment_then_cwd(session_folder, tmp_path):
    session_folder.add_dng("a.dng")
    root = session_folder.write()
    env = {**os.environ, "SWATCHLAB_WORKSPACE": str(tmp_path / "from-env")}
    assert run_cli("ingest", str(root), env=env).returncode == 0
    assert (tmp_path / "from-env" / "catalog.sqlite").is_file()
    env.pop("SWATCHLAB_WORKSPACE")
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    assert run_cli("ingest", str(root), env=env, cwd=cwd).returncode == 0
    assert (cwd / "swatchlab-workspace" / "catalog.sqlite").is_file()


def test_reference_exposure_is_recorded_in_the_recipe(session_folder, workspace_dir):
    session_folder.add_dng("a.dng", exposure=DngExposure(200, 0.02, 8.0))
    ingest_json(session_folder.write(), workspace_dir)
    with Workspace(workspace_dir) as workspace:
        row = workspace.database.execute("SELECT recipe, scale FROM images").fetchone()
    recipe = json.loads(row["recipe"])
    assert recipe["reference_exposure"] == {
        "iso": REFERENCE.iso,
        "exposure_s": REFERENCE.exposure_s,
        "f_number": REFERENCE.f_number,
    }
    assert row["scale"] == pytest.approx(0.25, rel=1e-6)


def test_a_store_that_cannot_write_fails_the_shot_not_the_run(session_folder, workspace_dir, monkeypatch):
    from catalog import object_store

    session_folder.add_dng("a.dng")
    session_folder.add_dng("b.dng", gradient_scene(peak=0.3))
    real_write = object_store.write_exr
    calls = []

    def write_then_fail_once(path, channels, compression):
        calls.append(path)
        if len(calls) == 1:
            raise OSError(28, "No space left on device")
        real_write(path, channels, compression=compression)

    monkeypatch.setattr(object_store, "write_exr", write_then_fail_once)
    with Workspace(workspace_dir) as workspace:
        report = ingest_session(load_session(session_folder.write()), workspace, IngestSettings(demosaic="half"))
        assert [o.status for o in report.shots] == ["failed", "ingested"]
        assert "No space left on device" in report.shots[0].error
        assert workspace.verify(rehash=True).ok
