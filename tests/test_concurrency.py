"""Two commands of one stage and session at once share the work: the second waits for the first (saying so on
stderr) and finds its results (`unchanged`); the workspace has one set of rows. Tested with real processes,
and the stage lock and the race-proof image insert on their own."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import (
    SessionFolder,
    base_manifest,
    capture,
    gradient_scene,
    ingested_cotton_session,
)

from catalog import ImageRecord, Workspace
from catalog.stage_locks import LOCKS_FOLDER, lock_path, stage_lock

REPO = Path(__file__).resolve().parent.parent


# -- the stage lock ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("session", ["demo", "../../etc", "a/b", ".hidden", "séance", "x" * 300, ""])
def test_every_session_name_gives_a_lock_file_inside_the_locks_folder(tmp_path, session):
    path = lock_path(tmp_path, session, "render")
    assert path.parent == tmp_path / LOCKS_FOLDER
    assert path.name.endswith(".render.lock") and "/" not in path.name and len(path.name) < 255
    assert lock_path(tmp_path, session, "ingest") != path
    with stage_lock(tmp_path, session, "render", on_wait=None):
        assert path.is_file()


def test_plain_names_are_themselves_and_distinct_names_never_share_a_lock(tmp_path):
    assert lock_path(tmp_path, "silk-2026-12", "ingest").name == "silk-2026-12.ingest.lock"
    names = ["a/b", "a_b", "a?b", "~a", "A", "a"]
    assert len({lock_path(tmp_path, name, "ingest") for name in names}) == len(names)


@pytest.mark.parametrize("stage", ["", "Render", "render/../x", "a b"])
def test_a_stage_that_is_no_plain_word_is_refused(tmp_path, stage):
    with pytest.raises(ValueError, match="stage"):
        lock_path(tmp_path, "demo", stage)


def test_a_second_holder_of_one_lock_waits_and_is_told_who_holds_it(tmp_path):
    waits, order = [], []
    first_holds, release = threading.Event(), threading.Event()

    def first() -> None:
        with stage_lock(tmp_path, "demo", "render", on_wait=None):
            first_holds.set()
            release.wait(30)
            order.append("first done")

    def second() -> None:
        with stage_lock(tmp_path, "demo", "render", on_wait=lambda *args: waits.append(args)):
            order.append("second holds")

    threads = [threading.Thread(target=first)]
    threads[0].start()
    assert first_holds.wait(30)
    threads.append(threading.Thread(target=second))
    threads[1].start()
    deadline = time.monotonic() + 30
    while not waits and time.monotonic() < deadline:
        time.sleep(0.01)
    assert waits == [("demo", "render", os.getpid())]
    assert order == []  # the second waits while the first holds it
    release.set()
    for thread in threads:
        thread.join(30)
    assert order == ["first done", "second holds"]


def test_other_stages_and_other_sessions_do_not_wait(tmp_path):
    def refuse_to_wait(*args):
        raise AssertionError(f"waited: {args}")

    with stage_lock(tmp_path, "demo", "render", on_wait=None):
        with stage_lock(tmp_path, "demo", "compare", on_wait=refuse_to_wait):
            pass
        with stage_lock(tmp_path, "other", "render", on_wait=refuse_to_wait):
            pass


def test_the_default_wait_message_names_the_stage_session_and_holder(tmp_path, capsys):
    from catalog.stage_locks import announce_wait

    announce_wait("demo", "render", 4242)
    assert capsys.readouterr().err == "waiting for another `render` of session demo (pid 4242) ...\n"


def test_a_lock_is_free_the_moment_its_holder_is_sigkilled(tmp_path):
    code = ("import sys, time\nfrom catalog.stage_locks import stage_lock\n"
            "with stage_lock(sys.argv[1], 'demo', 'ingest'):\n    print('held', flush=True)\n    time.sleep(60)\n")  # fmt: skip
    holder = subprocess.Popen([sys.executable, "-c", code, str(tmp_path)], stdout=subprocess.PIPE, cwd=REPO)
    try:
        assert holder.stdout.readline() == b"held\n"
        waits = []
        blocked = threading.Thread(target=lambda: stage_lock(tmp_path, "demo", "ingest",
                                                             on_wait=lambda *a: waits.append(a)).__enter__())  # fmt: skip
        blocked.start()
        deadline = time.monotonic() + 30
        while not waits and time.monotonic() < deadline:
            time.sleep(0.01)
        assert waits == [("demo", "ingest", holder.pid)]
        holder.send_signal(signal.SIGKILL)
        blocked.join(10)
        assert not blocked.is_alive(), "the lock of a killed holder was not released"
    finally:
        holder.kill()
        holder.wait()


def test_a_read_only_workspace_takes_no_lock(tmp_path):
    Workspace(tmp_path / "ws").close()
    with Workspace(tmp_path / "ws", read_only=True) as workspace, pytest.raises(RuntimeError, match="read-only"):
        workspace.stage_lock("demo", "render")


# -- the image insert: idempotent under a race ---------------------------------------------------------------


def test_inserting_an_image_that_is_already_there_returns_its_row(tmp_path):
    """The second line of defence behind the lock: two writers that both found no image and both insert it
    end with one row, and both get its id (the second used to die on the UNIQUE key)."""
    with Workspace(tmp_path / "ws") as workspace:
        _, manifest_id = workspace.images.add_manifest("demo", "/session", "name = 'demo'", "0" * 64)
        shot_id = workspace.images.add_shot(manifest_id, 0, file="a.dng", role="sample", material="silk",
                                            split="fit", configuration=None)  # fmt: skip
        sha, size = workspace.objects.put({"RGB": np.ones((2, 3, 3), np.float32)})
        record = ImageRecord(shot_id=shot_id, raw_sha256="1" * 64, raw_bytes=10, recipe={"demosaic": "half"},
                             object_sha256=sha, object_bytes=size, mask_sha256=None, mask_bytes=0, width=3, height=2,
                             iso=100, exposure_s=0.01, f_number=8.0, scale=1.0, clipped_fraction=0.0,
                             dark_image_id=None, seconds=0.1)  # fmt: skip
        first = workspace.images.add(record)
        second = workspace.images.add(record)
        assert first == second
        assert workspace.database.one("SELECT COUNT(*) FROM images")[0] == 1
        other = workspace.images.add(ImageRecord(**{**record.__dict__, "recipe": {"demosaic": "full"}}))
        assert other != first and workspace.database.one("SELECT COUNT(*) FROM images")[0] == 2


# -- two real commands at once -------------------------------------------------------------------------------


class Command:
    """`python -m swatchlab ARGS` running, its stderr read line by line as it comes."""

    def __init__(self, *args: str) -> None:
        self.process = subprocess.Popen([sys.executable, "-m", "swatchlab", *args], stdout=subprocess.PIPE,
                                        stderr=subprocess.PIPE, text=True)  # fmt: skip
        self.stderr: list[str] = []
        self._reader = threading.Thread(target=lambda: self.stderr.extend(self.process.stderr), daemon=True)
        self._reader.start()

    def wait_for(self, text: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not any(text in line for line in self.stderr):
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"no {text!r} on stderr; got: {''.join(self.stderr)}")
            time.sleep(0.05)

    def finish(self) -> dict:
        out = self.process.stdout.read()
        self.process.wait(300)
        self._reader.join(10)
        assert self.process.returncode == 0, "".join(self.stderr)
        return json.loads(out)


def run_two_at_once(workspace: Path, session: str, stage: str, args: list[str]) -> list[dict]:
    """Start two commands while this test holds their stage lock, so they surely overlap; both must say that
    they wait; then let them go. Their two JSON reports, in the order they got the lock."""
    with Workspace(workspace) as held, held.stage_lock(session, stage, on_wait=None):
        commands = [Command(*args), Command(*args)]
        for command in commands:
            command.wait_for(f"waiting for another `{stage}` of session {session} (pid {os.getpid()}) ...", 120)
    reports = [command.finish() for command in commands]
    return reports


def statuses(report: dict, key: str) -> str:
    """The statuses of a report's rows, each once, sorted: "ingested", "unchanged", "failed/ingested", ..."""
    return "/".join(sorted({row["status"] for row in report[key]}))


SHOTS = 4


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("concurrency") / "session"
    root.mkdir()
    folder = SessionFolder(root=root, manifest=base_manifest())
    for i in range(SHOTS):
        folder.add_dng(f"shot{i}.dng", mosaic=capture(gradient_scene(400, 600, peak=0.2 + 0.1 * i),
                                                      read_noise_dn=3.0, rng=np.random.default_rng(i)))  # fmt: skip
    return folder.write()


def _count(workspace: Path, table: str) -> int:
    with Workspace(workspace) as ws:
        return ws.database.one(f"SELECT COUNT(*) FROM {table}")[0]


@pytest.mark.slow
@pytest.mark.parametrize("jobs", ["1", "2"])
def test_two_ingests_of_one_session_at_once_ingest_it_once(session, tmp_path, jobs):
    workspace = tmp_path / "ws"
    args = ["ingest", str(session), "--workspace", str(workspace), "--json", "--jobs", jobs]
    reports = run_two_at_once(workspace, "test-session", "ingest", args)
    assert sorted(statuses(report, "shots") for report in reports) == ["ingested", "unchanged"]
    first, second = sorted(reports, key=lambda r: statuses(r, "shots") != "ingested")
    assert [s["image"] for s in first["shots"]] == [s["image"] for s in second["shots"]]
    assert _count(workspace, "images") == SHOTS
    with Workspace(workspace) as ws:
        assert ws.verify(rehash=True).ok


@pytest.mark.slow
def test_two_ingests_started_together_without_help_end_with_one_set_of_rows(session, tmp_path):
    """No lock held by the test: however the two overlap, both succeed and one of them finds the work done."""
    workspace = tmp_path / "ws"
    args = ["ingest", str(session), "--workspace", str(workspace), "--json"]
    commands = [Command(*args), Command(*args)]
    reports = [command.finish() for command in commands]
    assert sorted(statuses(report, "shots") for report in reports) == ["ingested", "unchanged"]
    assert _count(workspace, "images") == SHOTS


@pytest.fixture(scope="module")
def ingested(tmp_path_factory) -> Path:
    """Three tiny cotton shots (48 x 32 after --demosaic half), ingested, not rendered."""
    return ingested_cotton_session(tmp_path_factory.mktemp("concurrency-render"), [[0.2, 0.0, 0.4], [0.0, 0.25, 0.3], [-0.2, 0.1, 0.35]])


@pytest.mark.slow
def test_two_renders_of_one_session_at_once_render_it_once(ingested):
    args = ["render", "test-session", "--quality", "preview", "--spp", "4", "--json", "--workspace", str(ingested)]
    reports = run_two_at_once(ingested, "test-session", "render", args)
    assert sorted(statuses(report, "renders") for report in reports) == ["rendered", "unchanged"]
    assert sorted(r["render"] for r in reports[0]["renders"]) == sorted(r["render"] for r in reports[1]["renders"])
    assert _count(ingested, "renders") == 3
