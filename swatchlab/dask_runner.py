"""A job runner on Dask workers: each worker keeps its own copy of the runner (and whatever state it holds,
such as `jobs.RenderRunner`'s scene cache) in a worker plugin, `worker.plugins[name]`, for as long as the
plugin is registered. Imported only when a `DaskCluster` runs jobs (it loads `distributed`)."""

from __future__ import annotations

from collections.abc import Callable

from distributed import get_worker
from distributed.diagnostics.plugin import WorkerPlugin


class RunnerPlugin(WorkerPlugin):
    """Holds one job runner on one worker; a worker started later (a nanny's restart) gets its own copy."""

    idempotent = False  # registering a runner under a name in use replaces the one there (and its state)

    def __init__(self, runner: Callable) -> None:
        self.runner = runner


def runner_name(runner: Callable) -> str:
    """The plugin name of a runner: one per kind of runner (a function, or a runner class)."""
    kind = runner if callable(runner) and hasattr(runner, "__qualname__") else type(runner)
    return f"swatchlab-runner:{kind.__module__}.{kind.__qualname__}"


def install_runner(client, runner: Callable) -> str:
    """Register `runner` on every worker of `client` (and on workers that join later); returns its name."""
    name = runner_name(runner)
    client.register_plugin(RunnerPlugin(runner), name=name)
    return name


def run_installed(name: str, job):
    """What a Dask task runs: this worker's copy of the runner registered as `name`, on `job`. A
    `JobInputError` is returned as its `JobFailed`, not raised: Dask would retry a raised one."""
    from swatchlab.executors import JobInputError, input_failure

    try:
        return get_worker().plugins[name].runner(job)
    except JobInputError as error:
        return input_failure(error)
