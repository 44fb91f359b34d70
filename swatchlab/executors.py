"""Where jobs run: in this process, a local process pool (`--jobs N`), or a Dask cluster (`--scheduler`).

Every executor runs a pure function over a list of jobs and yields
`(index, result)` as each finishes, in any order, to the caller (the
coordinator, which alone writes the catalogue). A job that raises, or whose
worker dies, is tried again up to `retries` more times; after that it yields a
`JobFailed` with the last error, and the other jobs go on. A job that raises
`JobInputError` says its input is at fault (it would fail the same way every
time): every executor reports it at once, a `JobFailed` of one attempt, its
message without the class name.

- `InProcess`: one after another here (the default; nothing to set up).
- `LocalPool(n)`: n spawned worker processes (fork is unsafe with Dr.Jit's
  threads), each with its own Dr.Jit thread pool of max(2, cores / n) threads,
  each dying with this process however it dies (`catalog.worker_lifetime`).
  A worker that dies breaks Python's pool: the pool is rebuilt and every job
  that was in flight counts one attempt.
- `DaskCluster(address)`: `distributed.Client(address)`. Jobs ask for one
  `render` resource when the workers offer it (start them with
  `--resources render=1`), so a worker runs one render at a time whatever its
  thread count. Dask re-runs a job on another worker when its worker dies (up
  to the scheduler's `allowed-failures`); `retries` covers jobs that raise.

The function `fn` an executor runs is a *job runner*: a plain function, or a
callable object with state of its own that its jobs share (`jobs.RenderRunner`
holds a scene cache). Each worker holds one copy of it for as long as it serves
that runner: `InProcess` calls the caller's object itself; `LocalPool` hands
it to each worker process once, through the pool's initializer, which keeps it
as that process's `_RESIDENT` (set only in pool workers, never here); a
`DaskCluster` sends it in a worker plugin, kept in each Dask worker's
`worker.plugins`. Jobs travel alone.
"""

from __future__ import annotations

import multiprocessing
import os
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass

DEFAULT_RETRIES = 2


@dataclass(frozen=True)
class JobFailed:
    """A job that failed every attempt: its last error, one line, and how many attempts it had."""

    error: str
    attempts: int


class JobInputError(ValueError):
    """Raised by a job whose input is at fault (an image with no usable pixel, a configuration a model
    cannot render): deterministic, so no executor tries it again. The message is one line, for the user."""


def _one_line(error: BaseException) -> str:
    if isinstance(error, JobInputError):
        return str(error).strip().splitlines()[-1] if str(error).strip() else "its input is at fault"
    return "".join(traceback.format_exception_only(type(error), error)).strip().splitlines()[-1]


def input_failure(error: JobInputError) -> JobFailed:
    """What every executor reports for a `JobInputError`: at once, after its one attempt."""
    return JobFailed(_one_line(error), 1)


class InProcess:
    name = "in-process"
    workers = 1

    def run(self, fn: Callable, jobs: Sequence, *, retries: int = DEFAULT_RETRIES) -> Iterator[tuple[int, object]]:
        for index, job in enumerate(jobs):
            for attempt in range(1, retries + 2):
                try:
                    result = fn(job)
                except JobInputError as error:
                    result = input_failure(error)
                except Exception as error:
                    if attempt > retries:
                        result = JobFailed(_one_line(error), attempt)
                    else:
                        continue
                yield index, result
                break

    def close(self) -> None:
        pass


_RESIDENT: Callable | None = None  # in a LocalPool worker process only: the job runner it serves (see above)


def _pool_worker_setup(parent_pid: int, threads: int, runner: Callable) -> None:
    """In each pool worker: death with the coordinator (`parent_pid`, however it dies: a worker left behind
    would render on and hold the caller's stdout open), its share of the cores for Dr.Jit (never below 2:
    fewer hang mi.render), and its own copy of the job runner, kept for the worker's life."""
    from catalog.worker_lifetime import die_with_parent
    from render_backend.mitsuba_setup import load_mitsuba

    die_with_parent(parent_pid)
    global _RESIDENT
    load_mitsuba()
    import drjit as dr

    dr.set_thread_count(max(2, threads))
    _RESIDENT = runner


def _run_resident(job):
    """What a pool worker runs per job: its resident runner."""
    return _RESIDENT(job)


class LocalPool:
    name = "process pool"

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise ValueError(f"--jobs {workers}: expected at least 1 worker")
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None
        self._runner: Callable | None = None  # the job runner the pool's workers hold

    def _started(self, runner: Callable) -> ProcessPoolExecutor:
        """The pool, its workers holding `runner` (a pool serving another runner is replaced)."""
        if self._pool is not None and self._runner != runner:
            self.close()
        if self._pool is None:
            threads = (os.cpu_count() or 2) // self.workers
            # Workers start from the thread that submits (the caller's): the parent-death signal is tied to it.
            self._pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"),
                                             initializer=_pool_worker_setup,
                                             initargs=(os.getpid(), threads, runner))  # fmt: skip
            self._runner = runner
        return self._pool

    def run(self, fn: Callable, jobs: Sequence, *, retries: int = DEFAULT_RETRIES) -> Iterator[tuple[int, object]]:
        attempts = [0] * len(jobs)
        pending = list(range(len(jobs)))
        while pending:
            pool = self._started(fn)
            futures = {pool.submit(_run_resident, jobs[index]): index for index in pending}
            pending = []
            broken = False
            while futures:
                done, _ = wait(futures, return_when=FIRST_COMPLETED)
                for future in done:
                    index = futures.pop(future)
                    attempts[index] += 1
                    try:
                        result = future.result()
                    except BrokenProcessPool:
                        broken, result = True, JobFailed("its worker process died", attempts[index])
                    except JobInputError as error:
                        yield index, input_failure(error)
                        continue
                    except Exception as error:
                        result = JobFailed(_one_line(error), attempts[index])
                    if isinstance(result, JobFailed) and attempts[index] <= retries:
                        pending.append(index)
                    else:
                        yield index, result
            if broken:  # a dead worker poisons the whole pool: start a new one for the jobs left
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskCluster:
    name = "dask"

    def __init__(self, address, *, timeout: str = "20s") -> None:
        """`address`: a scheduler's address (tcp://host:8786), or an existing `distributed.Client`;
        `timeout`: how long to try to reach it."""
        try:
            from distributed import Client
        except ImportError:  # pragma: no cover - a dependency; the message is for broken environments
            raise RuntimeError("--scheduler needs the 'distributed' package (pip install distributed)") from None
        if isinstance(address, Client):
            self.client, self._own = address, False
        else:
            try:
                self.client, self._own = Client(address, timeout=timeout), True
            except OSError as error:
                raise RuntimeError(f"--scheduler {address}: cannot reach a Dask scheduler there ({error}); "
                                   "start one with `dask scheduler` and workers with `dask worker ADDRESS "
                                   "--nthreads 1 --resources render=1`") from None  # fmt: skip
        workers = self.client.scheduler_info().get("workers", {})
        self.workers = len(workers)
        self._resources = {"render": 1} if any("render" in w.get("resources", {}) for w in workers.values()) else None
        self._installed: dict[str, Callable] = {}  # the job runners this executor registered on the workers

    def run(self, fn: Callable, jobs: Sequence, *, retries: int = DEFAULT_RETRIES) -> Iterator[tuple[int, object]]:
        from distributed import as_completed

        from swatchlab.dask_runner import install_runner, run_installed, runner_name

        name = runner_name(fn)
        if self._installed.get(name) != fn:  # each worker keeps its copy (and its cache) for an equal runner
            install_runner(self.client, fn)
            self._installed[name] = fn
        futures = {self.client.submit(run_installed, name, job, retries=retries, resources=self._resources,
                                      pure=False): index for index, job in enumerate(jobs)}  # fmt: skip
        for future in as_completed(futures):
            index = futures[future]
            try:
                yield index, future.result()  # a JobInputError comes back as its JobFailed (`run_installed`)
            except Exception as error:
                yield index, JobFailed(_one_line(error), retries + 1)
            future.release()

    def close(self) -> None:
        if self._own:
            self.client.close()


def executor_for(jobs: int | None = None, scheduler: str | None = None, *, timeout: str = "20s"):
    """The executor the command line asks for: --scheduler, else --jobs N (N > 1), else in-process."""
    if scheduler:
        return DaskCluster(scheduler, timeout=timeout)
    if jobs and jobs > 1:
        return LocalPool(jobs)
    return InProcess()
