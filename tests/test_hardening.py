"""Hardening: bad metadata and levels in real DNGs, files that are not regular, paths outside the session
folder, one-line errors instead of tracebacks, `check` on a damaged catalogue, the gallery of a read-only
workspace, and input errors that no executor retries."""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import BLACK, WHITE, base_manifest, capture, gradient_scene, run_cli, sample_shot, to_toml

from catalog import ObjectStore, RenderRecord, Workspace
from ingest import IngestSettings, ManifestError, ingest_session, load_session, parse_session
from ingest.dng_writer import DngExposure, TagRational, write_dng
from swatchlab.executors import InProcess, JobFailed, JobInputError

GOOD_MOSAIC = capture(gradient_scene())


def ingest_json(session_dir, workspace_dir, *extra):
    result = run_cli("ingest", str(session_dir), "--workspace", str(workspace_dir), "--json", *extra)
    return result.returncode, json.loads(result.stdout) if result.stdout.strip() else None, result.stderr


def one_line_error(result: subprocess.CompletedProcess) -> str:
    """The stderr of a command that failed with one line and no traceback."""
    assert "Traceback" not in result.stderr, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    return lines[0]


# -- 1. exposure metadata ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("exposure", "field"),
    [
        (DngExposure(100, TagRational(-1, 100, signed=True), 8.0), "ExposureTime -1/100"),
        (DngExposure(100, TagRational(1, 0), 8.0), "ExposureTime 1/0"),
        (DngExposure(100, 0.01, TagRational(8, 0)), "FNumber 8/0"),
        (DngExposure(100, TagRational(0, 0), 8.0), "ExposureTime 0/0"),
    ],
    ids=["negative", "time-over-zero", "f-number-over-zero", "zero-over-zero"],
)
def test_bad_exposure_metadata_fails_the_shot_naming_the_field(session_folder, workspace_dir, exposure, field):
    session_folder.add_dng("good.dng", mosaic=GOOD_MOSAIC)
    session_folder.add_dng("bad.dng", mosaic=GOOD_MOSAIC, exposure=exposure)
    code, report, stderr = ingest_json(session_folder.write(), workspace_dir, "--demosaic", "half")
    good, bad = report["shots"]
    assert code == 1 and good["status"] == "ingested" and bad["status"] == "failed", report
    assert field in bad["error"] and "[shots.exposure]" in bad["error"] and "\n" not in bad["error"]
    assert f"ingest: bad.dng: {bad['error']}" in stderr


def test_the_manifest_stands_in_for_a_bad_exposure_value(session_folder, workspace_dir):
    session_folder.add_dng("good.dng", mosaic=GOOD_MOSAIC)
    session_folder.add_dng("bad.dng", mosaic=GOOD_MOSAIC, exposure=DngExposure(100, TagRational(1, 0), 8.0),
                           shot=sample_shot("bad.dng", exposure={"exposure_s": 0.01}))  # fmt: skip
    code, report, _ = ingest_json(session_folder.write(), workspace_dir, "--demosaic", "half")
    good, bad = report["shots"]
    assert code == 0 and bad["status"] == "ingested" and bad["scale"] == pytest.approx(1.0)
    assert "ExposureTime 1/0" in bad["warning"] and good["warning"] is None
    with Workspace(workspace_dir) as workspace:
        np.testing.assert_allclose(workspace.objects.get(bad["image"])["RGB"], workspace.objects.get(good["image"])["RGB"],
                                   rtol=1e-5)  # fmt: skip


@pytest.mark.parametrize(
    ("exposure", "expected"),
    [
        (DngExposure(65535, TagRational(1, 1_000_000), TagRational(7, 10)), ("ISO 65535", "exposure time", "f/0.7")),
        (DngExposure(100, 36000.0, 4000.0), ("exposure time 3.6e+04 s", "f/4000")),
    ],
    ids=["iso-65535-1us-f0.7", "10-hours-f4000"],
)
def test_implausible_exposures_are_ingested_with_a_warning(session_folder, workspace_dir, exposure, expected):
    session_folder.add_dng("odd.dng", mosaic=GOOD_MOSAIC, exposure=exposure)
    root = session_folder.write()
    code, report, _ = ingest_json(root, workspace_dir, "--demosaic", "half")
    (odd,) = report["shots"]
    assert code == 0 and odd["status"] == "ingested"
    for text in expected:
        assert text in odd["warning"], odd["warning"]
    table = run_cli("ingest", str(root), "--workspace", str(workspace_dir), "--demosaic", "half")
    assert table.returncode == 0 and "warning: " in table.stdout and expected[0] in table.stdout


# -- 2. white level at or below black ---------------------------------------------------------------------


@pytest.mark.parametrize("demosaic", ["half", "full"])
@pytest.mark.parametrize("white", [500, 400], ids=["white-equals-black", "white-below-black"])
def test_a_white_level_at_or_below_black_fails_that_shot_alone(session_folder, workspace_dir, demosaic, white):
    session_folder.add_dng("good.dng", mosaic=GOOD_MOSAIC)
    write_dng(session_folder.root / "levels.dng", np.clip(GOOD_MOSAIC, 0, white).astype(np.uint16),
              black_levels=BLACK, white_level=white)  # fmt: skip
    session_folder.manifest["shots"].append(sample_shot("levels.dng"))
    session_folder.add_dng("after.dng", mosaic=GOOD_MOSAIC)
    with Workspace(workspace_dir) as workspace:
        report = ingest_session(load_session(session_folder.write()), workspace, IngestSettings(demosaic=demosaic))
        assert [o.status for o in report.shots] == ["ingested", "failed", "ingested"]
        error = report.shots[1].error
        assert f"white level {white}" in error and "black level" in error and "530" in error and "\n" not in error
        assert workspace.database.execute("SELECT COUNT(*) FROM images").fetchone()[0] == 2


# -- 3. files that are not regular ------------------------------------------------------------------------


def test_a_fifo_named_as_a_shot_is_refused_without_opening_it(session_folder, workspace_dir):
    session_folder.add_dng("good.dng", mosaic=GOOD_MOSAIC)
    os.mkfifo(session_folder.root / "pipe.dng")
    session_folder.manifest["shots"].append(sample_shot("pipe.dng"))
    root = session_folder.write()
    result = subprocess.run([sys.executable, "-m", "swatchlab", "ingest", str(root), "--workspace", str(workspace_dir),
                             "--json", "--demosaic", "half"], capture_output=True, text=True, timeout=60)  # fmt: skip
    good, pipe = json.loads(result.stdout)["shots"]
    assert result.returncode == 1 and good["status"] == "ingested"
    assert pipe["status"] == "failed" and "not a regular file" in pipe["error"] and "FIFO" in pipe["error"]


# -- 4. one path rule for every path in a manifest --------------------------------------------------------


def _manifest_problems(root: Path, manifest: dict) -> str:
    (root / "session.toml").write_text(to_toml(manifest))
    with pytest.raises(ManifestError) as raised:
        load_session(root)
    return str(raised.value)


@pytest.mark.parametrize("outside", ["/etc/passwd", "../../../../../../etc/passwd", "link.csv"])
def test_a_spectrum_outside_the_session_folder_is_refused_unread(tmp_path, outside):
    root = tmp_path / "session"
    root.mkdir()
    (root / "link.csv").symlink_to("/etc/passwd")
    manifest = base_manifest(light={"position": [0.2, 0.0, 0.4], "spectrum": outside})
    manifest["shots"] = [sample_shot("a.dng")]
    problems = _manifest_problems(root, manifest)
    assert "light.spectrum" in problems and "inside the session folder" in problems
    assert "root:" not in problems  # nothing of the foreign file is quoted


@pytest.mark.parametrize("key", ["geometry", "density_grid", "orientation_grid"])
@pytest.mark.parametrize("outside", ["/etc/hosts.npz", "../elsewhere.npz"])
def test_material_files_outside_the_session_folder_are_refused(tmp_path, key, outside):
    root = tmp_path / "session"
    root.mkdir()
    (tmp_path / "elsewhere.npz").write_bytes(b"x")
    material = {"density_grid": "grid.npz", "fiber_radius_m": 1e-5} if key != "geometry" else {}
    (root / "grid.npz").write_bytes(b"x")
    material[key] = outside
    if key == "orientation_grid":
        material["density_grid"] = "grid.vol"
        (root / "grid.vol").write_bytes(b"x")
    manifest = base_manifest(materials={"m": material})
    manifest["shots"] = [sample_shot("a.dng", material="m")]
    problems = _manifest_problems(root, manifest)
    assert f"materials.m.{key}: expected a path inside the session folder" in problems, problems


def test_a_shot_linked_outside_the_session_folder_is_refused(tmp_path, workspace_dir):
    root = tmp_path / "session"
    root.mkdir()
    write_dng(tmp_path / "outside.dng", GOOD_MOSAIC, black_levels=BLACK, white_level=WHITE)
    (root / "outside.dng").symlink_to(tmp_path / "outside.dng")
    (root / "sub").mkdir()
    write_dng(root / "sub" / "inside.dng", GOOD_MOSAIC, black_levels=BLACK, white_level=WHITE)
    (root / "inside.dng").symlink_to(root / "sub" / "inside.dng")  # a link inside the folder is fine
    manifest = base_manifest()
    manifest["shots"] = [sample_shot("inside.dng"), sample_shot("outside.dng")]
    problems = _manifest_problems(root, manifest)
    assert "shot 2 (outside.dng).file" in problems and "shot 1 " not in problems
    result = run_cli("ingest", str(root), "--workspace", str(workspace_dir))
    assert result.returncode == 2 and "shot 2 (outside.dng).file" in result.stderr


def test_paths_inside_the_session_folder_still_parse(tmp_path):
    root = tmp_path / "session"
    (root / "spectra").mkdir(parents=True)
    (root / "spectra" / "led.csv").write_text("wavelength_nm,value\n400,0.5\n700,1.0\n")
    manifest = base_manifest(light={"position": [0.2, 0.0, 0.4], "spectrum": "spectra/led.csv"})
    manifest["shots"] = [sample_shot("a.dng")]
    session = parse_session(to_toml(manifest).encode(), root)
    assert session.shots[0].configuration.light.spectrum.kind == "tabulated"


# -- 5. one-line errors instead of tracebacks -------------------------------------------------------------


def _unshare_available() -> bool:
    if shutil.which("unshare") is None:
        return False
    probe = subprocess.run(["unshare", "--user", "true"], capture_output=True)
    return probe.returncode == 0


needs_unshare = pytest.mark.skipif(not _unshare_available(), reason="needs `unshare --user` (a non-root process)")


def test_a_workspace_that_is_a_file_or_under_a_file_is_one_line(session_folder, tmp_path):
    session_folder.add_dng("a.dng", mosaic=GOOD_MOSAIC)
    root = session_folder.write()
    (tmp_path / "file").write_text("not a folder")
    for workspace in (tmp_path / "file", tmp_path / "file" / "ws"):
        result = run_cli("ingest", str(root), "--workspace", str(workspace))
        assert result.returncode == 1 and str(workspace) in one_line_error(result)
    assert "is a file, not a folder" in run_cli("check", "--workspace", str(tmp_path / "file")).stderr


@needs_unshare
def test_a_workspace_in_a_folder_this_user_cannot_write_is_one_line(session_folder, tmp_path):
    session_folder.add_dng("a.dng", mosaic=GOOD_MOSAIC)
    root = session_folder.write()
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    tmp_path.chmod(0o755)
    result = subprocess.run(["unshare", "--user", sys.executable, "-m", "swatchlab", "ingest", str(root),
                             "--workspace", str(locked / "ws")], capture_output=True, text=True, timeout=120)  # fmt: skip
    line = one_line_error(result)
    assert result.returncode == 1 and "Permission denied" in line and str(locked / "ws") in line


def test_a_newer_catalogue_is_one_line(session_folder, workspace_dir):
    session_folder.add_dng("a.dng", mosaic=GOOD_MOSAIC)
    root = session_folder.write()
    assert run_cli("ingest", str(root), "--workspace", str(workspace_dir), "--demosaic", "half").returncode == 0
    db = sqlite3.connect(workspace_dir / "catalog.sqlite")
    db.execute("PRAGMA user_version = 999")
    db.close()
    for args in (("ingest", str(root)), ("check",), ("compare", "test-session")):
        result = run_cli(*args, "--workspace", str(workspace_dir))
        assert result.returncode == 1 and "newer" in one_line_error(result), args


def test_a_seed_past_64_bits_is_one_line_before_anything_renders(session_folder, workspace_dir):
    result = run_cli("render", "test-session", "--seed", "18446744073709551621", "--workspace", str(workspace_dir))
    line = one_line_error(result)
    assert result.returncode == 1 and "seed 18446744073709551621" in line and "nothing was done" in line
    assert not workspace_dir.exists()


def _fake_render(workspace: Workspace, file: str, value: float = 0.2) -> None:
    """A render row for shot `file`'s image, without rendering: a constant image of its size."""
    row = next(r for r in workspace.images.of_session("test-session") if r.file == file)
    sha, size = workspace.objects.put({"RGB": np.full((row.height, row.width, 3), value, np.float32)})
    workspace.renders.add(RenderRecord(shot_id=row.shot_id, image_id=row.image_id, model="fiber", parameters={},
                                       quality="preview", spp=2, seed=0, width=row.width, height=row.height,
                                       seconds=0.0, noise=0.0, fibers_kept=0, control_points=0, variant="test",
                                       object_sha256=sha, object_bytes=size))  # fmt: skip


@pytest.fixture
def compare_workspace(session_folder, workspace_dir):
    """Ingested: a good shot, a black one (the sensor at its black level, read noise only), a clipped one;
    each with a constant 'render'."""
    rng = np.random.default_rng(3)
    session_folder.add_dng("good.dng", mosaic=GOOD_MOSAIC)
    session_folder.add_dng("black.dng", mosaic=capture(np.zeros((64, 96, 3)), read_noise_dn=2.0, rng=rng))
    session_folder.add_dng("clipped.dng", mosaic=capture(gradient_scene(peak=2.0) + 2.0))
    root = session_folder.write()
    assert run_cli("ingest", str(root), "--workspace", str(workspace_dir), "--demosaic", "half").returncode == 0
    with Workspace(workspace_dir) as workspace:
        for file in ("good.dng", "black.dng", "clipped.dng"):
            _fake_render(workspace, file)
    return workspace_dir


def test_a_black_photograph_or_no_usable_pixel_is_refused_once_not_retried(compare_workspace):
    result = run_cli("compare", "test-session", "--uncalibrated", "--json", "--workspace", str(compare_workspace))
    assert result.returncode == 1
    by_file = {c["file"]: c for c in json.loads(result.stdout)["comparisons"]}
    assert by_file["good.dng"]["status"] == "compared"
    black, clipped = by_file["black.dng"], by_file["clipped.dng"]
    assert black["status"] == "failed" and "black" in black["error"] and black["relative_mse"] is None
    assert clipped["status"] == "failed" and "no usable pixel" in clipped["error"]
    for failed in (black, clipped):
        assert failed["error"].endswith("(after 1 attempt)"), failed["error"]
        assert f"compare: {failed['file']} (fiber) failed: {failed['error']}" in result.stderr


# -- 8. check: SQLite's own checks, stale temporaries, every writer sweeps ---------------------------------


@pytest.fixture
def ingested(session_folder, workspace_dir) -> Path:
    for index in range(3):
        session_folder.add_dng(f"s{index}.dng", mosaic=capture(gradient_scene(peak=0.2 + 0.1 * index)))
    result = run_cli("ingest", str(session_folder.write()), "--workspace", str(workspace_dir), "--demosaic", "half")
    assert result.returncode == 0, result.stderr
    return workspace_dir


def test_check_runs_sqlites_integrity_check_on_overwritten_pages(ingested):
    path = ingested / "catalog.sqlite"
    db = sqlite3.connect(path)
    page_size = db.execute("PRAGMA page_size").fetchone()[0]
    # The root page of the shots table: a table `verify` never reads itself.
    root_page = db.execute("SELECT rootpage FROM sqlite_master WHERE name = 'shots'").fetchone()[0]
    db.close()
    with open(path, "r+b") as handle:
        handle.seek((root_page - 1) * page_size + 8)
        handle.write(os.urandom(page_size - 8))
    result = run_cli("check", "--workspace", str(ingested))
    assert result.returncode == 1 and "workspace is consistent" not in result.stdout
    assert "integrity: " in result.stdout and "workspace has problems" in result.stdout
    report = json.loads(run_cli("check", "--json", "--workspace", str(ingested)).stdout)
    assert report["integrity"] and not report["ok"]


def test_check_reports_foreign_keys_that_point_nowhere(ingested):
    db = sqlite3.connect(ingested / "catalog.sqlite")  # foreign keys are off in a plain connection
    db.execute("UPDATE images SET shot_id = 9999 WHERE id = 1")
    db.commit()
    db.close()
    result = run_cli("check", "--workspace", str(ingested))
    assert result.returncode == 1 and "foreign key: images row 1: shot_id -> shots (missing)" in result.stdout


def _hold_lock(path: Path) -> subprocess.Popen:
    holder = subprocess.Popen([sys.executable, "-c", "import fcntl, os, sys, time; fd = os.open(sys.argv[1], os.O_RDONLY);"
                               " fcntl.flock(fd, fcntl.LOCK_EX); print('locked', flush=True); time.sleep(600)", str(path)],
                              stdout=subprocess.PIPE, text=True)  # fmt: skip
    assert holder.stdout.readline().strip() == "locked"
    return holder


def test_check_names_stale_temporaries_and_every_writing_command_sweeps_them(ingested, session_folder):
    tmp_dir = ingested / "objects" / "tmp"
    alive = tmp_dir / "1-alive.exr"
    alive.write_bytes(b"in flight")
    holder = _hold_lock(alive)
    try:
        for command in ("calibrate", "render", "fit", "compare", "ingest"):
            stale = tmp_dir / f"999-{command}.exr"
            stale.write_bytes(b"partial")
            checked = run_cli("check", "--workspace", str(ingested))
            assert checked.returncode == 1 and f"stale temporary: {stale}" in checked.stdout
            assert f"in flight: {alive}" in checked.stdout and stale.exists()  # check only reads
            # ingest reads its manifest before it opens the workspace: it sweeps when given a valid session
            target = str(session_folder.root) if command == "ingest" else "no-such-session"
            extra = ("--material", "m") if command == "fit" else ()
            run_cli(command, target, *extra, "--workspace", str(ingested))
            assert not stale.exists(), command
            assert alive.exists()
        assert run_cli("check", "--workspace", str(ingested)).returncode == 0  # a live writer is no problem
    finally:
        holder.kill()
        holder.wait()


def test_a_temporary_swept_before_its_writer_locks_it_is_not_lost(tmp_path, monkeypatch):
    """A sweeper may take a temp file's lock in the instant between its creation and its writer's lock, and
    remove it: the writer must then write into a file it holds locked, not an unlocked one that the next
    sweep removes under it."""
    from catalog import object_store

    store = ObjectStore(tmp_path / "objects")
    real_flock, real_write = object_store.fcntl.flock, object_store.write_exr
    swept = []

    def sweep_first(fd, operation):
        if not swept and operation == object_store.fcntl.LOCK_EX:
            swept.append(store.sweep_temporaries())
        return real_flock(fd, operation)

    def write_then_sweep(path, channels, compression):
        real_write(path, channels, compression=compression)
        swept.append(store.sweep_temporaries())  # another command opening the workspace meanwhile

    monkeypatch.setattr(object_store.fcntl, "flock", sweep_first)
    monkeypatch.setattr(object_store, "write_exr", write_then_sweep)
    sha, _ = store.put({"RGB": np.ones((4, 4, 3), np.float32)})
    assert len(swept[0]) == 1 and swept[1] == []  # the first file went; the one written into was held
    assert store.exists(sha) and not list(store.tmp_dir.iterdir())


# -- 10. the gallery of a read-only workspace -------------------------------------------------------------

_GALLERY_SCRIPT = """
import json, sys
from starlette.testclient import TestClient
from web import create_app
client = TestClient(create_app(sys.argv[1]))
image = sys.argv[2]
codes = [client.get(path).status_code for path in ("/", "/api/sessions", "/s/test-session", "/api/s/test-session",
         "/api/s/test-session/m/silk", f"/objects/{image}.f16", f"/thumbs/{image}.png")]
print(json.dumps(codes))
"""


def _read_only_copy(ingested: Path, tmp_path: Path) -> tuple[Path, str]:
    copy = tmp_path / "read-only"
    shutil.copytree(ingested, copy, ignore=shutil.ignore_patterns("*-wal", "*-shm"))  # no writer: all in the file
    db = sqlite3.connect(f"{(copy / 'catalog.sqlite').as_uri()}?immutable=1", uri=True)
    image = db.execute("SELECT images.object_sha256 FROM images JOIN shots ON shots.id = images.shot_id"
                       " ORDER BY shots.shot_index, images.id DESC LIMIT 1").fetchone()[0]  # the first shot's
    db.close()
    for folder, _dirs, files in os.walk(copy):
        for name in files:
            os.chmod(os.path.join(folder, name), 0o444)
        os.chmod(folder, 0o555)
    tmp_path.chmod(0o755)
    return copy, image


def _catalogue_files(root: Path) -> set[str]:
    return {p.name for p in root.iterdir() if p.name.startswith("catalog.sqlite")}


@needs_unshare
def test_the_gallery_serves_a_read_only_workspace_as_another_user(ingested, tmp_path):
    copy, image = _read_only_copy(ingested, tmp_path)
    result = subprocess.run(["unshare", "--user", sys.executable, "-c", _GALLERY_SCRIPT, str(copy), image],
                            capture_output=True, text=True, timeout=120, cwd=Path(__file__).parent.parent)  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout) == [200] * 7
    assert _catalogue_files(copy) == {"catalog.sqlite"}  # no -wal, no -shm


def test_a_workspace_folder_that_cannot_be_written_is_opened_immutable(ingested, tmp_path, monkeypatch):
    """As root (who writes anything), the same path: the folder reported unwritable."""
    from catalog import database

    copy, image = _read_only_copy(ingested, tmp_path)
    monkeypatch.setattr(database, "_folder_writable", lambda folder: False)
    with Workspace(copy, read_only=True) as workspace:
        assert "immutable=1" in workspace.database.uri
        assert workspace.images.of_session("test-session")[0].object_sha256 == image
    from starlette.testclient import TestClient

    from web import create_app

    client = TestClient(create_app(copy))
    assert client.get("/api/s/test-session").status_code == 200
    assert client.get(f"/thumbs/{image}.png").status_code == 200
    assert _catalogue_files(copy) == {"catalog.sqlite"}


def test_a_writable_workspace_is_read_with_mode_ro_beside_a_writer(ingested):
    """A writer may be active where the folder is writable: immutable would miss its commits."""
    with Workspace(ingested) as writer, Workspace(ingested, read_only=True) as reader:
        assert "mode=ro" in reader.database.uri and "immutable" not in reader.database.uri
        before = len(reader.images.sessions())
        writer.images.add_manifest("second", "/x", "text", "sha")
        assert len(reader.images.sessions()) == before + 1


# -- 11. the gallery's details, and input errors no executor retries --------------------------------------


@pytest.fixture
def gallery(ingested):
    from starlette.testclient import TestClient

    from web import create_app

    with Workspace(ingested, read_only=True) as workspace:
        row = workspace.images.of_session("test-session")[0]
    return TestClient(create_app(ingested)), row


def test_a_shot_id_of_any_length_is_404_not_500(gallery):
    client, row = gallery
    for path in ("/api/s/test-session/shot/", "/s/test-session/shot/"):
        assert client.get(f"{path}{row.shot_id}").status_code == 200
        for digits in ("9" * 20, "1" * 5000, "-1", "1e3"):
            assert client.get(f"{path}{digits}").status_code == 404, (path, digits[:30])


def test_every_response_carries_the_security_headers(gallery):
    client, row = gallery
    sha = row.object_sha256
    responses = {
        "page": client.get("/"),
        "json": client.get("/api/sessions"),
        "object": client.get(f"/objects/{sha}.f16"),
        "thumb": client.get(f"/thumbs/{sha}.png"),
        "static": client.get("/static/viewer.js"),
        "304": client.get(f"/objects/{sha}.f16", headers={"If-None-Match": f'"{sha}"'}),
        "404": client.get("/api/s/nope"),
        "404 unrouted": client.get("/nothing/here"),
        "400": client.get("/api/s/test-session/m/silk?sort=colour"),
        "405": client.post("/api/sessions"),
    }
    for name, response in responses.items():
        assert response.headers.get("x-content-type-options") == "nosniff", name
        assert "default-src 'self'" in response.headers.get("content-security-policy", ""), name
    assert [responses[n].status_code for n in ("304", "404", "400", "405")] == [304, 404, 400, 405]


def test_a_400_echoes_a_long_parameter_shortened(gallery):
    client, _ = gallery
    response = client.get("/api/s/test-session/m/silk", params={"sort": "x" * 60_000})  # the test client's most
    assert response.status_code == 400 and len(response.content) < 1000
    assert "sort 'xxxx" in response.text and "expected shot or one of" in response.text
    assert "60000 characters" in response.text
    session = client.get(f"/api/s/{'y' * 5000}")
    assert session.status_code == 404 and len(session.content) < 1000 and "5000 characters" in session.text
    short = client.get("/api/s/test-session/m/silk?sort=colour")
    assert short.text.startswith("sort 'colour': expected shot or one of rmse, ") and "…" not in short.text


def _refuse(job):
    raise JobInputError(f"job {job}: its input is at fault")


_CALLS: list = []


def _count_and_refuse(job):
    _CALLS.append(job)
    raise JobInputError(f"job {job}: its input is at fault")


def test_an_input_error_is_reported_at_once_not_retried():
    _CALLS.clear()
    results = dict(InProcess().run(_count_and_refuse, ["a", "b"], retries=2))
    assert results == {0: JobFailed("job a: its input is at fault", 1), 1: JobFailed("job b: its input is at fault", 1)}
    assert _CALLS == ["a", "b"]


@pytest.mark.slow
def test_a_pool_reports_an_input_error_at_once():
    from swatchlab.executors import LocalPool

    pool = LocalPool(1)
    try:
        started = time.perf_counter()
        results = dict(pool.run(_refuse, ["a"], retries=5))
    finally:
        pool.close()
    assert results == {0: JobFailed("job a: its input is at fault", 1)}, time.perf_counter() - started


def test_a_render_job_with_no_sample_placement_is_an_input_error():
    from configuration import Camera, Configuration, Light, Spectrum
    from render_backend.settings import RenderSettings
    from swatchlab.jobs import RenderJob, run_render_job

    configuration = Configuration(camera=Camera((0.0, -0.3, 0.3), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 20.0),
                                  light=Light((0.2, 0.0, 0.4), Spectrum("d65"), 1.0))  # fmt: skip
    job = RenderJob(configuration=configuration, model="fiber", parameters={}, settings=RenderSettings("preview"),
                    resolution=(8, 6), fabric="cotton")  # fmt: skip
    with pytest.raises(JobInputError, match="no sample placement"):
        run_render_job(job)
