"""The demo's renders rendered again, quieter, while its gallery is served (`swatchlab demo`; `--no-refine` skips it).

At the demo's 16 spp the renders are speckle at 1:1: more Monte Carlo noise than weave (README, "The demo"). The
5 minutes the demo has do not hold the thousands of samples a back-lit render needs, but the gallery is open
from then on. So, once it is, every model's shots are rendered again with a target noise (`swatchlab render
--target-noise`: rounds of samples until the noise per value is at most the target, or a render's time cap),
and compared, model by model. Then a second pass, at a longer time cap, renders again only those its first
left above the target (`render --only-noisier-than`: the back-lit shots, mostly), and compares them. The
gallery shows each shot's newest comparison, so it shows the quieter renders and their metrics as each model
finishes; its pages say what is refining (`catalog.refinement_status`).

The work runs as the `swatchlab render` and `swatchlab compare` commands in child processes, one after
another: they take the workspace's stage locks as any other command does, Ctrl+C in the terminal stops them
with the server (the terminal signals the whole process group), and what they catalogued is whole.
"""

from __future__ import annotations

import json
import math
import os
import signal
import statistics
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from catalog.refinement_status import write_status

STOP_WAIT_S = 20.0  # how long a stopped step may take to finish its catalogue writes before it is killed
INTERRUPTED = (130, -signal.SIGINT)  # a step's exit status when SIGINT stopped it (the CLI's, Python's default)


@dataclass(frozen=True)
class RefinementSettings:
    """The target noise (relative RMS per value of the sample region, as `render --target-noise` takes it),
    each render's time cap in the first pass (`render --max-seconds`), and in the second, over the renders the
    first left above the target (None: no second pass). Noise 0.2 shows cotton's weave at 1:1; a cotton fiber
    render front-lit reaches it in about 300 spp (measured 23 Dec). On the demo the second pass at 120 s took the
    back-lit renders at or under 0.21 from 3, 6 and 3 of 12 to 8, 9 and 8 (fiber, Volume/BCSDF, microflake), in
    27 min 41 s for the three (measured 24 Dec; README, "The demo")."""

    target_noise: float = 0.2
    max_seconds: float = 30.0
    second_pass_seconds: float | None = 120.0

    def __post_init__(self) -> None:
        for name in ("target_noise", "max_seconds", "second_pass_seconds"):
            value = getattr(self, name)
            if value is None and name == "second_pass_seconds":
                continue
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"refinement {name.replace('_', ' ')} {value}: expected a number > 0")
        if self.second_pass_seconds is not None and self.second_pass_seconds <= self.max_seconds:
            raise ValueError(f"refinement second pass {self.second_pass_seconds:g} s: expected a longer cap than"
                             f" the first pass's {self.max_seconds:g} s (or none)")  # fmt: skip


@dataclass(frozen=True)
class Step:
    """One child command of the refinement: `model`'s renders (`kind` "render") or the comparison after them;
    `label` names it in the status and on the console (the model, or "fiber again" in the second pass)."""

    model: str
    kind: str  # render | compare
    argv: tuple[str, ...]
    label: str = ""

    def __post_init__(self) -> None:
        if not self.label:
            object.__setattr__(self, "label", self.model)


def refinement_steps(root: Path, session: str, models: tuple[str, ...], settings: RefinementSettings, *,
                     quality: str, spp: int | None, seed: int, jobs: str,
                     scheduler: str | None = None) -> list[Step]:  # fmt: skip
    """Each model's render to the target noise, then a comparison, in the models' order; then, with a second
    pass, the same for the renders still above the target, at its longer cap. A render starts at the demo's own
    spp and seed (`quality`, `spp`), so its first round is the demo's render."""
    base = (sys.executable, "-m", "swatchlab")
    where = ("--workspace", str(root), "--jobs", str(jobs)) + (("--scheduler", scheduler) if scheduler else ())
    first = ("--spp", str(spp)) if spp else ()
    passes = [(settings.max_seconds, (), "")]
    if settings.second_pass_seconds is not None:
        passes.append((settings.second_pass_seconds, ("--only-noisier-than", f"{settings.target_noise:g}"), " again"))
    steps = []
    for seconds, only, suffix in passes:
        for model in models:
            render = ("render", session, "--model", model, "--quality", quality, "--seed", str(seed),
                      "--target-noise", f"{settings.target_noise:g}", "--max-seconds", f"{seconds:g}", *only)  # fmt: skip
            label = model + suffix
            steps.append(Step(model, "render", (*base, *render, *first, *where, "--json"), label))
            steps.append(Step(model, "compare", (*base, "compare", session, *where), label))
    return steps


def render_summary(report: dict) -> dict:
    """What a render step's JSON report (`render --json`) says of its renders: how many, their noise (median
    and largest) and spp (median), and how many stopped at the time cap above the target."""
    renders = [r for r in report.get("renders", []) if r.get("noise") is not None]
    if not renders:
        return {"renders": 0}
    noise = [float(r["noise"]) for r in renders]
    above = [r for r in renders if r.get("target_noise") is not None and float(r["noise"]) > float(r["target_noise"])]
    return {"renders": len(renders), "median_noise": statistics.median(noise), "max_noise": max(noise),
            "median_spp": statistics.median(int(r["spp"]) for r in renders), "above_target": len(above)}  # fmt: skip


class BackgroundRefinement:
    """Runs `steps` one after another in a thread, writing the session's refinement status after each, and a
    line per step to `out`; the children's output goes to `log_folder`."""

    def __init__(self, root: Path, session: str, steps: list[Step], settings: RefinementSettings, *,
                 out=sys.stdout) -> None:  # fmt: skip
        self.root, self.session, self.steps, self.settings, self.out = Path(root), session, steps, settings, out
        self.log_folder = self.root / "logs"
        self._child: subprocess.Popen | None = None
        self._stopping = threading.Event()
        self._lock = threading.Lock()  # a child starts, or the refinement stops: never both at once
        self._status_lock = threading.Lock()  # the thread and `stop` both write the status
        self._thread = threading.Thread(target=self._run, name="refinement", daemon=True)
        models = list(dict.fromkeys(step.label for step in steps))
        self.status = {"session": session, "state": "new", "target_noise": settings.target_noise,
                       "max_seconds": settings.max_seconds, "second_pass_seconds": settings.second_pass_seconds,
                       "models": models, "done": [], "current": None,
                       "summary": {}, "started": time.time(), "log": str(self.log_folder / "refinement.log"),
                       "pid": os.getpid()}  # fmt: skip

    def start(self) -> None:
        self.log_folder.mkdir(exist_ok=True)
        self._write(state="running")
        self._thread.start()

    def join(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)

    def stop(self) -> None:
        """Stop the step at work as Ctrl+C would (SIGINT; killed after `STOP_WAIT_S`, or at once on a second
        Ctrl+C) and run no other. The status then says stopped (unless it had finished), however this ends."""
        with self._lock:
            self._stopping.set()
            child = self._child
        try:
            if child is not None and not _exited(child, 0.5):  # the terminal's Ctrl+C reached it too
                self._say(f"stopping: the step at work ends after the render in hand (up to {STOP_WAIT_S:g} s;"
                          " Ctrl+C again ends it now)")  # fmt: skip
                child.send_signal(signal.SIGINT)
                if not _exited(child, STOP_WAIT_S):
                    child.kill()
        except KeyboardInterrupt:
            if child is not None:
                child.kill()
            raise
        finally:
            started = self._thread.ident is not None  # never started (the gallery could not listen): nothing to say
            try:
                if started:
                    self._thread.join(STOP_WAIT_S)
            except KeyboardInterrupt:
                pass
            if started and self.status["state"] == "running":
                self._write(state="stopped", current=None)

    def _write(self, **changes) -> None:
        with self._status_lock:
            self.status.update(changes, updated=time.time())
            write_status(self.root, self.session, self.status)

    def _say(self, text: str) -> None:
        print(f"[refine] {text}", file=self.out, flush=True)

    def _run(self) -> None:
        with open(self.log_folder / "refinement.log", "a") as log:
            for step in self.steps:
                if self._stopping.is_set():
                    break
                self._write(current=step.label, step=step.kind)
                started = time.perf_counter()
                report = self.log_folder / f"refinement-{step.label.replace(' ', '-')}.json"
                code = self._run_child(step, log, report if step.kind == "render" else None)
                seconds = time.perf_counter() - started
                if self._stopping.is_set() or code in INTERRUPTED:  # Ctrl+C reaches the child with the server
                    self._stopping.set()
                    break
                if code != 0:
                    self._say(f"{step.label} {step.kind} failed (exit {code}); the gallery keeps what it had."
                              f" See {log.name}")  # fmt: skip
                    self._write(state="failed", current=None, failed=f"{step.label} {step.kind} (exit {code})")
                    return
                if step.kind == "render":
                    summary = _summary_of(report)
                    summary["seconds"] = round(seconds, 1)
                    self._write(summary={**self.status["summary"], step.label: summary})
                    self._say(f"{step.label}: {_describe(summary, seconds)}; comparing")
                else:
                    self._write(done=[*self.status["done"], step.label])
                    self._say(f"{step.label}: compared; reload the gallery to see its quieter renders")
        if self._stopping.is_set():
            self._write(state="stopped", current=None)
        else:
            self._write(state="finished", current=None)
            cap = self.settings.second_pass_seconds or self.settings.max_seconds
            self._say(f"done: every model's renders at noise <= {self.settings.target_noise:g} where "
                      f"{cap:g} s a render allowed it")  # fmt: skip

    def _run_child(self, step: Step, log, report: Path | None) -> int:
        """Run one step's command; its stdout into `report` (a render's JSON) or the log, its stderr into the log."""
        log.write(f"\n$ {' '.join(step.argv)}\n")
        log.flush()
        stdout = open(report, "w") if report is not None else log  # noqa: SIM115 (closed below)
        try:
            with self._lock:
                if self._stopping.is_set():
                    return -signal.SIGINT
                self._child = subprocess.Popen(step.argv, stdout=stdout, stderr=log, stdin=subprocess.DEVNULL)
            return self._child.wait()
        finally:
            if stdout is not log:
                stdout.close()


def _exited(child: subprocess.Popen, seconds: float) -> bool:
    try:
        child.wait(seconds)
        return True
    except subprocess.TimeoutExpired:
        return False


def _summary_of(report: Path) -> dict:
    try:
        return render_summary(json.loads(report.read_text()))
    except (OSError, ValueError):
        return {"renders": 0}


def _describe(summary: dict, seconds: float) -> str:
    if not summary.get("renders"):
        return f"no render, {_minutes(seconds)}"
    text = (f"{summary['renders']} renders in {_minutes(seconds)}, noise per value median {summary['median_noise']:.2f}"
            f" (largest {summary['max_noise']:.2f}), median {summary['median_spp']:g} spp")  # fmt: skip
    if summary.get("above_target"):
        text += f", {summary['above_target']} of them stopped by the time cap above the target"
    return text


def _minutes(seconds: float) -> str:
    return f"{int(seconds // 60)} min {seconds % 60:.0f} s" if seconds >= 60 else f"{seconds:.0f} s"
