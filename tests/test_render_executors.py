"""Render and comparison jobs run anywhere: in this process, a local process pool (--jobs) and a real Dask
cluster (--scheduler) give byte-identical renders and the same comparisons; a re-run finds its results by content; a job that fails or whose
worker is killed is retried, then reported."""

import json
import os
import shutil
import signal
from pathlib import Path

import pytest
from conftest import SessionFolder, base_manifest, run_cli, sample_shot

from catalog import Workspace
from render_backend.settings import RenderSettings
from swatchlab.executors import DaskCluster, InProcess, JobFailed, LocalPool

pytestmark = pytest.mark.slow  # builds a rendered workspace (minutes on 2 cores); `make test` runs it

LIGHTS = ([0.2, 0.0, 0.4], [0.0, 0.25, 0.3], [-0.2, 0.1, 0.35], [0.1, -0.2, 0.45], [0.3, 0.3, 0.2], [-0.1, -0.3, 0.3])


@pytest.fixture(scope="module")
def ingested(tmp_path_factory) -> Path:
    """A workspace with six cotton shots under one camera (different lights), ingested, not rendered."""
    root = tmp_path_factory.mktemp("executors") / "session"
    root.mkdir()
    folder = SessionFolder(root=root, manifest=base_manifest(materials={"cotton": {"preset": "cotton"}}))
    for index, light in enumerate(LIGHTS):
        folder.add_dng(f"s{index}.dng", shot=sample_shot(f"s{index}.dng", material="cotton", light={"position": light}))
    folder.write()
    workspace = root.parent / "workspace"
    result = run_cli("ingest", str(root), "--demosaic", "half", "--workspace", str(workspace))
    assert result.returncode == 0, result.stderr
    return workspace


def fresh_copy(ingested: Path, tmp_path: Path, name: str) -> Path:
    target = tmp_path / name
    shutil.copytree(ingested, target)
    return target


def cli_render(workspace: Path, *extra: str) -> dict:
    # In process (--jobs defaults to the usable cores) unless `extra` says otherwise.
    result = run_cli("render", "test-session", "--quality", "preview", "--spp", "8", "--json", "--workspace",
                     str(workspace), "--jobs", "1", *extra)  # fmt: skip
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def shas(report: dict) -> list[str]:
    return [r["render"] for r in report["renders"]]


@pytest.fixture(scope="module")
def in_process(ingested, tmp_path_factory) -> tuple[Path, dict]:
    workspace = fresh_copy(ingested, tmp_path_factory.mktemp("in-process"), "ws")
    return workspace, cli_render(workspace)


@pytest.fixture(scope="module")
def cluster():
    """A real Dask cluster: a scheduler and two worker processes with one `render` resource each."""
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, resources={"render": 1},
                      dashboard_address=None) as local, Client(local) as client:  # fmt: skip
        yield local, client


def test_a_rerun_finds_every_result_and_renders_nothing(in_process):
    workspace, first = in_process
    assert [r["status"] for r in first["renders"]] == ["rendered"] * len(LIGHTS)
    assert len(set(shas(first))) == len(LIGHTS)  # six lights, six different images
    again = cli_render(workspace)
    assert [r["status"] for r in again["renders"]] == ["unchanged"] * len(LIGHTS)
    assert shas(again) == shas(first)
    with Workspace(workspace, read_only=True) as ws:
        assert ws.database.execute("SELECT COUNT(*) FROM renders").fetchone()[0] == len(LIGHTS)
    other_seed = cli_render(workspace, "--seed", "1")
    assert [r["status"] for r in other_seed["renders"]] == ["rendered"] * len(LIGHTS)
    back = cli_render(workspace)  # seed 0 again: found, and catalogued as the newest again
    assert [r["status"] for r in back["renders"]] == ["reused"] * len(LIGHTS)
    assert shas(back) == shas(first)


def test_the_command_line_picks_the_executor():
    from swatchlab.executors import executor_for

    assert isinstance(executor_for(1, None), InProcess)
    pool = executor_for(3, None)
    assert isinstance(pool, LocalPool) and pool.workers == 3
    with pytest.raises(RuntimeError, match="cannot reach a Dask scheduler there"):
        executor_for(2, "tcp://127.0.0.1:9", timeout="1s")  # nothing listens on the discard port


def test_a_dask_cluster_renders_the_same_bytes(ingested, in_process, cluster, tmp_path):
    local, _ = cluster
    report = cli_render(fresh_copy(ingested, tmp_path, "ws"), "--scheduler", local.scheduler_address)
    assert report["executor"] == "dask"
    assert shas(report) == shas(in_process[1])


def test_a_dask_worker_killed_mid_batch_and_the_batch_still_completes(ingested, in_process, cluster, tmp_path):
    from swatchlab.executors import DaskCluster
    from swatchlab.sessions.rendering import render_session

    _, client = cluster
    killed = []

    def kill_a_busy_worker(outcome) -> None:
        if killed:
            return
        pids = client.run(os.getpid)
        busy = [address for address, tasks in client.processing().items() if tasks]
        if busy:
            os.kill(pids[busy[0]], signal.SIGKILL)
            killed.append(busy[0])

    with Workspace(fresh_copy(ingested, tmp_path, "ws")) as workspace:
        outcomes = render_session(workspace, "test-session", model="fiber", settings=RenderSettings("preview", spp=8),
                                  executor=DaskCluster(client), on_progress=kill_a_busy_worker)  # fmt: skip
    assert killed, "no worker was busy after the first result: the test did not kill one"
    assert [o.status for o in outcomes] == ["rendered"] * len(LIGHTS)
    assert [o.render for o in outcomes] == shas(in_process[1])
    client.wait_for_workers(2, timeout=60)  # the nanny restarts the killed worker


def test_a_pool_worker_killed_mid_batch_and_the_batch_still_completes(ingested, in_process, tmp_path):
    """A local pool (`--jobs 2`) renders the in-process bytes, even with a worker killed mid-batch."""
    from swatchlab.sessions.rendering import render_session

    pool = LocalPool(2)
    killed = []

    def kill_a_worker(outcome) -> None:
        if not killed:
            pid = next(iter(pool._pool._processes))
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    try:
        with Workspace(fresh_copy(ingested, tmp_path, "ws")) as workspace:
            outcomes = render_session(workspace, "test-session", model="fiber", settings=RenderSettings("preview", spp=8),
                                      executor=pool, on_progress=kill_a_worker)  # fmt: skip
    finally:
        pool.close()
    assert killed
    assert [o.status for o in outcomes] == ["rendered"] * len(LIGHTS)
    assert [o.render for o in outcomes] == shas(in_process[1])


def flaky(job):
    """Fails until its counter file has seen `job[1]` attempts; then returns the job's value."""
    counter, failures, value = job
    attempts = int(Path(counter).read_text()) + 1 if Path(counter).exists() else 1
    Path(counter).write_text(str(attempts))
    if attempts <= failures:
        raise RuntimeError(f"attempt {attempts} failed")
    return value


class Counting:
    """A job runner with state of its own: how many jobs this copy has run, in which process."""

    def __init__(self) -> None:
        self.count = 0

    def __call__(self, job):
        self.count += 1
        return os.getpid(), self.count

    def __eq__(self, other) -> bool:
        return isinstance(other, Counting)

    __hash__ = None


def test_each_worker_holds_one_copy_of_the_job_runner_for_its_jobs(cluster):
    """Where a runner's state (a RenderRunner's scene cache) lives: the caller's object in process, one
    copy per pool worker process, one copy per Dask worker; an equal runner keeps the copies."""
    _, client = cluster
    runner = Counting()
    assert [result for _, result in InProcess().run(runner, range(3))] == [(os.getpid(), n) for n in (1, 2, 3)]
    for executor in (LocalPool(1), DaskCluster(client)):
        try:
            first = dict(executor.run(Counting(), range(4)))
            again = dict(executor.run(Counting(), range(2)))
        finally:
            executor.close()
        counts: dict[int, list[int]] = {}
        for index in sorted(first):
            pid, count = first[index]
            counts.setdefault(pid, []).append(count)
        assert all(sorted(c) == list(range(1, len(c) + 1)) for c in counts.values()), counts  # one copy each
        assert set(counts) != {os.getpid()}
        assert max(count for _, count in again.values()) > 1  # the same copies, not fresh ones


@pytest.mark.parametrize("executor", [InProcess(), LocalPool(2)], ids=["in-process", "pool"])
def test_failing_jobs_are_retried_a_bounded_number_of_times_then_reported(executor, tmp_path):
    jobs = [(str(tmp_path / "a"), 0, "a"), (str(tmp_path / "b"), 2, "b"), (str(tmp_path / "c"), 5, "c")]
    try:
        results = dict(executor.run(flaky, jobs, retries=2))
    finally:
        executor.close()
    assert results[0] == "a" and results[1] == "b"  # b failed twice, then succeeded on its third attempt
    assert results[2] == JobFailed("RuntimeError: attempt 3 failed", 3)
    assert (tmp_path / "c").read_text() == "3"  # never a fourth attempt


def test_target_noise_from_the_command_line_is_reached_and_recorded(ingested, tmp_path):
    workspace = fresh_copy(ingested, tmp_path, "ws")
    report = cli_render(workspace, "--target-noise", "0.3", "--max-spp", "512")
    for render in report["renders"]:
        assert render["target_noise"] == 0.3
        assert render["noise"] <= 0.3 or render["spp"] == 512
        assert render["spp"] > 8  # more than the first round
    with Workspace(workspace, read_only=True) as ws:
        rows = ws.database.execute("SELECT target_noise, noise, spp FROM renders").fetchall()
    assert [tuple(row) for row in rows] == [(0.3, r["noise"], r["spp"]) for r in report["renders"]]


def cli_compare(workspace: Path, *extra: str) -> dict:
    # In process (--jobs defaults to the usable cores) unless `extra` says otherwise.
    result = run_cli("compare", "test-session", "--uncalibrated", "--json", "--workspace", str(workspace), "--jobs", "1",
                     *extra)  # fmt: skip
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def stored_comparisons(workspace: Path) -> list[tuple]:
    with Workspace(workspace, read_only=True) as ws:
        return [tuple(row) for row in ws.database.execute(
            "SELECT render_id, rmse, relative_mse, ssim, flip, delta_e, pixels, photo_sha256, relative_sha256,"
            " false_colour_sha256, flip_sha256 FROM comparisons ORDER BY render_id")]  # fmt: skip


def test_comparisons_run_on_a_dask_cluster_with_the_same_results(in_process, cluster, tmp_path):
    """Comparison jobs carry object references; the workers read the store, the command alone writes it."""
    local, _ = cluster
    here, there = (fresh_copy(in_process[0], tmp_path, name) for name in ("here", "there"))
    first = cli_compare(here)
    assert {c["status"] for c in first["comparisons"]} == {"compared"} and len(first["comparisons"]) == len(LIGHTS)
    distributed = cli_compare(there, "--scheduler", local.scheduler_address)
    assert distributed["executor"] == "dask"
    assert distributed["comparisons"] == first["comparisons"]
    assert stored_comparisons(there) == stored_comparisons(here)  # metrics and error-image objects alike
    again = cli_compare(there, "--jobs", "2")
    assert {c["status"] for c in again["comparisons"]} == {"unchanged"}
