"""SIGKILL `swatchlab ingest` at random moments; the re-run must leave every shot catalogued once, nothing orphaned."""

import contextlib
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import capture, gradient_scene

from catalog import Workspace

# 20 kills took 109 s of a 2-worker suite (17 Dec). The runs' pattern (1 or 2 jobs, 1 or 2 kills in a row, the
# first at any moment or mid-work) repeats every 6 attempts, so 12 meet each twice.
KILLS = 12
SHOTS = 6


@pytest.fixture(scope="module")
def crash_session(tmp_path_factory):
    from conftest import SessionFolder, base_manifest

    root = tmp_path_factory.mktemp("crash") / "session"
    root.mkdir()
    folder = SessionFolder(root=root, manifest=base_manifest())
    for i in range(SHOTS):
        scene = gradient_scene(1000, 1500, peak=0.2 + 0.1 * i)
        folder.add_dng(f"shot{i}.dng", mosaic=capture(scene, read_noise_dn=3.0, rng=np.random.default_rng(i)))
    folder.add_dng("clipped.dng", mosaic=capture(gradient_scene(1000, 1500, peak=2.0)))
    return folder.write()


def _start(session, workspace, jobs: int) -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "swatchlab",
            "ingest",
            str(session),
            "--workspace",
            str(workspace),
            "--json",
            "--jobs",
            str(jobs),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )


def _catalogued_images(workspace) -> int:
    if not (workspace / "catalog.sqlite").exists():
        return 0
    with Workspace(workspace) as ws:
        return ws.database.execute("SELECT COUNT(*) FROM images").fetchone()[0]


def _wait_for_an_image(process: subprocess.Popen, workspace, timeout_s: float = 120.0) -> None:
    """Until the ingest has catalogued its first image (or has ended)."""
    deadline = time.monotonic() + timeout_s
    catalogue = workspace / "catalog.sqlite"
    while process.poll() is None and time.monotonic() < deadline:
        with contextlib.suppress(sqlite3.Error):  # read-only, beside the writer; no table yet while it is created
            if catalogue.exists():
                with contextlib.closing(sqlite3.connect(f"file:{catalogue}?mode=ro", uri=True, timeout=1)) as db:
                    if db.execute("SELECT COUNT(*) FROM images").fetchone()[0] > 0:
                        return
        time.sleep(0.02)


def _complete(session, workspace, jobs: int = 1) -> dict:
    process = _start(session, workspace, jobs)
    out, _ = process.communicate(timeout=300)
    assert process.returncode == 0
    return json.loads(out)


@pytest.mark.slow
def test_sigkill_at_random_moments_then_rerun(crash_session, tmp_path):
    started = time.perf_counter()
    clean = _complete(crash_session, tmp_path / "clean")
    full_run_s = time.perf_counter() - started
    expected = {shot["file"]: shot["image"] for shot in clean["shots"]}
    rng = np.random.default_rng(1234)
    mid_ingest = 0
    for attempt in range(KILLS):
        workspace = tmp_path / f"ws{attempt}"
        jobs = 1 + attempt % 2
        # One or two kills in a row, each at a random moment of a run, then a run to completion.
        for kill in range(1 + attempt % 3 // 2):
            process = _start(crash_session, workspace, jobs)
            if (attempt + kill) % 2:  # at any moment of the run, start-up included
                time.sleep(rng.uniform(0.0, full_run_s))
            else:  # in the middle of the work, whatever the machine's load: after the first image is catalogued
                _wait_for_an_image(process, workspace)
                time.sleep(rng.uniform(0.0, 0.5 * full_run_s))
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGKILL)
            process.wait()
            mid_ingest += 0 < _catalogued_images(workspace) < SHOTS + 1
        rerun = _complete(crash_session, workspace, jobs)
        assert {shot["file"]: shot["image"] for shot in rerun["shots"]} == expected
        with Workspace(workspace) as ws:
            counts = ws.database.execute(
                "SELECT shots.file, COUNT(images.id) FROM shots LEFT JOIN images ON images.shot_id = shots.id"
                " GROUP BY shots.id"
            ).fetchall()
            assert sorted(tuple(row) for row in counts) == sorted((file, 1) for file in expected)
            report = ws.verify(rehash=True)
            assert report.ok, report
    print(f"full run {full_run_s:.2f} s; {mid_ingest} kills landed between the first and the last image")
    # Enough kills must land in the middle of the work, not only during start-up or after the end.
    assert mid_ingest >= KILLS // 4, mid_ingest
