"""The `swatchlab` command: parses arguments, calls the stage libraries, prints results.

Each stage's dials are one settings object, the only source of their defaults
(`IngestSettings`, `CalibrateSettings`, `FitSettings`, `RenderSettings`,
`CompareSettings`; where the jobs run, `RunOn`): the parser reads its defaults
from them, each command builds its stage's object from its arguments, and the
demo builds the same objects itself.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sqlite3
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from catalog import Workspace, default_workspace_path
from catalog.database import WorkspaceError
from catalog.exr_io import COMPRESSIONS
from fit.settings import FitSettings
from ingest import IngestSettings
from render_backend.quality import QUALITIES
from render_backend.settings import TARGET_NOISE_MAX_SPP, RenderSettings
from swatchlab.executors import DEFAULT_RETRIES
from swatchlab.sessions.calibration import CalibrateSettings
from swatchlab.sessions.comparison import CompareSettings

EXIT_OK, EXIT_SOME_FAILED, EXIT_INVALID = 0, 1, 2


@dataclass(frozen=True)
class RunOn:
    """Where a stage's jobs run (`swatchlab.executors.executor_for`): `jobs` worker processes (None or 1: in
    this process), or the Dask cluster at `scheduler`; `retries` more attempts for a job that fails."""

    jobs: int | None = None
    scheduler: str | None = None
    retries: int = DEFAULT_RETRIES

    def executor(self, command: str):
        """The executor these options ask for, or None after printing why it cannot start (`command: ...`)."""
        from swatchlab.executors import executor_for

        try:
            return executor_for(self.jobs, self.scheduler)
        except (RuntimeError, ValueError) as error:
            print(f"{command}: {error}", file=sys.stderr)
            return None


def _table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(str(row[i])) for row in [header, *rows]) for i in range(len(header))]
    lines = [
        "  ".join(str(cell).ljust(width) for cell, width in zip(row, widths, strict=True)).rstrip()
        for row in [header, *rows]
    ]
    lines.insert(1, "  ".join("-" * width for width in widths))
    return "\n".join(lines)


class WorkspaceUnusable(Exception):
    """The workspace a command names cannot be opened; the message is one line (`main` prints it, exit 1)."""


def _workspace_root(args) -> Path:
    return args.workspace if args.workspace is not None else default_workspace_path()


def _open_workspace(args, *, sweep: bool = True) -> Workspace:
    """The workspace --workspace names, opened to write (made when missing), the temp files of writers that
    died swept first unless `sweep` is False (`check`, which names them instead). One that cannot be opened
    (a file, a folder this user cannot write, a catalogue of a newer schema or not SQLite):
    `WorkspaceUnusable`, one line."""
    root = _workspace_root(args)
    workspace = None
    try:
        workspace = Workspace(root)
        if sweep:
            workspace.objects.sweep_temporaries()
    except WorkspaceError as error:
        raise WorkspaceUnusable(str(error)) from None
    except OSError as error:
        if workspace is not None:
            workspace.close()
        if isinstance(error, FileExistsError) or (root.exists() and not root.is_dir()):
            raise WorkspaceUnusable(f"workspace {root} is a file, not a folder; name a folder with --workspace") from None  # fmt: skip
        raise WorkspaceUnusable(f"workspace {root}: cannot create or open it ({error.strerror or error}: "
                                f"{error.filename or root}); name a folder you can write with --workspace") from None  # fmt: skip
    return workspace


def _print_ingest(report) -> None:
    rows = []
    for outcome in report.shots:
        note = outcome.error or ""
        if outcome.changed:
            note = "file changed since the last ingest: new image version"
        if outcome.dark:
            note = (note + "; " if note else "") + f"dark {outcome.dark} subtracted"
        if outcome.warning:
            note = (note + "; " if note else "") + f"warning: {outcome.warning}"
        rows.append(
            [
                outcome.file,
                outcome.status,
                f"{outcome.scale:.4g}" if outcome.scale is not None else "",
                f"{100 * outcome.clipped_fraction:.2f}%" if outcome.clipped_fraction is not None else "",
                (outcome.image or "")[:12],
                note,
            ]
        )
    print(_table(rows, ["file", "status", "scale", "clipped", "image", "note"]))
    done = len(report.shots) - report.failed
    print(f"\n{report.session}: {done} of {len(report.shots)} shots in the workspace ({report.seconds:.1f} s)")


def _ingest_stage(session_dir: Path, workspace: Workspace, settings: IngestSettings, as_json: bool):
    """(exit status, the session's name or None, the JSON report or None); prints the table unless `as_json`."""
    from ingest import ManifestError, ingest_session, load_session

    try:
        session = load_session(session_dir)
    except ManifestError as error:
        print(f"ingest: invalid manifest, nothing was written ({len(error.problems)} problem(s)):", file=sys.stderr)
        print(str(error), file=sys.stderr)
        return EXIT_INVALID, None, None
    with tqdm(
        total=len(session.shots), unit="shot", desc=f"ingest {session.name}", file=sys.stderr, disable=None
    ) as bar:
        report = ingest_session(session, workspace, settings, on_progress=lambda outcome: bar.update(1))
    if not as_json:
        _print_ingest(report)
    for outcome in report.shots:
        if outcome.status == "failed":
            print(f"ingest: {outcome.file}: {outcome.error}", file=sys.stderr)
    return (EXIT_SOME_FAILED if report.failed else EXIT_OK), session.name, report.to_dict()


def _render_stage(workspace: Workspace, session: str, model: str, settings: RenderSettings, run_on: RunOn,
                  as_json: bool):  # fmt: skip
    """(exit status, the JSON report or None): `model` ("all": every one) renders the session as `settings`
    says, on the executor `run_on` asks for; prints the table unless `as_json`."""
    from render_backend.mitsuba_setup import RenderSetupError
    from render_backend.models.registry import MODELS
    from swatchlab.sessions.rendering import RenderJobError, outcomes_to_dict, render_session

    models = list(MODELS) if model == "all" else [model]
    total = len(models) * sum(row.role == "sample" for row in workspace.images.of_session(session))
    outcomes, skipped = [], []

    def skip(file: str, why: str) -> None:
        skipped.append({"file": file, "why": why})
        bar.update(1)

    executor = run_on.executor("render")
    if executor is None:
        return EXIT_SOME_FAILED, None
    try:
        with tqdm(total=total, unit="render", desc=f"render {model}", file=sys.stderr, disable=None) as bar:
            for one in models:
                outcomes += render_session(workspace, session, model=one, settings=settings, executor=executor,
                                           retries=run_on.retries, on_progress=lambda outcome: bar.update(1),
                                           on_skip=skip)  # fmt: skip
    except (RenderJobError, RenderSetupError) as error:
        print(f"render: {error}", file=sys.stderr)
        return EXIT_SOME_FAILED, None
    finally:
        executor.close()
    for item in skipped:
        print(f"render: skipped {item['file']}: {item['why']}", file=sys.stderr)
    if skipped and not outcomes:
        print("render: nothing this model can render (try --model volume-bcsdf or microflake)", file=sys.stderr)
        return EXIT_SOME_FAILED, None
    failed = [o for o in outcomes if o.status == "failed"]
    for o in failed:
        print(f"render: {o.file} ({o.model}) failed: {o.error}", file=sys.stderr)
    if not as_json:
        rows = [
            [o.file, o.material, o.model, o.status, str(o.spp or ""), f"{o.seconds:.1f}" if o.seconds else "",
             f"{o.noise:.3f}" if o.noise is not None else "", str(o.fibers_kept or ""), (o.render or "")[:12]]
            for o in outcomes
        ]  # fmt: skip
        headers = ["file", "material", "model", "status", "spp", "seconds", "noise", "fibers", "render"]
        print(_table(rows, headers))
        print(f"{len(outcomes) - len(failed)} of {len(outcomes)} renders done on {executor.name}"
              f" ({executor.workers} worker{'s' if executor.workers != 1 else ''})")  # fmt: skip
    status = EXIT_SOME_FAILED if failed else EXIT_OK
    return status, {**outcomes_to_dict(session, outcomes), "skipped": skipped, "executor": executor.name}


def _calibrate_stage(workspace: Workspace, session: str, settings: CalibrateSettings, as_json: bool):
    """(exit status, the JSON report or None); prints the report unless `as_json`. Nothing is stored on failure."""
    from calib import CalibrationError, ChartNotFound
    from render_backend.mitsuba_setup import RenderSetupError
    from swatchlab.sessions.calibration import CalibrateJobError, calibrate_session

    try:
        report = calibrate_session(workspace, session, settings)
    except (CalibrateJobError, ChartNotFound, CalibrationError, RenderSetupError) as error:
        print(f"calibrate: {error}; nothing was stored", file=sys.stderr)
        return EXIT_SOME_FAILED, None
    if not as_json:
        _print_calibration(report)
    return EXIT_OK, report


def _print_calibration(report: dict) -> None:
    """The patch table, the summary lines (ΔE00 and verdict, the objective and white residual, the matrix, the
    unconstrained 3x3 and the constraint's cost), the warnings on stderr, the report PNG's path."""
    rows = [
        [str(p["index"]), p["name"], "" if p["delta_e"] is None else f"{p['delta_e']:.2f}",
         "" if p["delta_e_before"] is None else f"{p['delta_e_before']:.2f}", p["reason"] or ""]
        for p in report["patches"]
    ]  # fmt: skip
    print(_table(rows, ["#", "patch", "ΔE00", "before", "excluded because"]))
    stats, free, cost = report["delta_e"], report["unconstrained"], report["constraint_cost"]
    verdict = report["verdict"]
    if report["constraint_warning"]:
        verdict += f", and the white constraint costs {cost:.2f} mean ΔE00 (see the warning)"
    print(f"\n{report['shot']}: ΔE00 mean {stats['mean']:.2f}, median {stats['median']:.2f}, p90 {stats['p90']:.2f},"
          f" max {stats['max']:.2f} (before: mean {report['delta_e_before']['mean']:.2f}): {verdict}")  # fmt: skip
    print(f"objective {report['objective']}, white exact on {report['anchor_name']} (residual"
          f" {report['white_residual']:.1e}); matrix (render = M @ camera):")  # fmt: skip
    for matrix_row in report["matrix"]:
        print("  " + "  ".join(f"{v: .5f}" for v in matrix_row))
    print(f"unconstrained ΔE00-optimal 3x3: mean {free['delta_e']['mean']:.2f}, {report['anchor_name']} ΔE00"
          f" {free['white_delta_e']:.2f}; the white constraint costs {cost:.2f} mean ΔE00")  # fmt: skip
    for warning in (report["anchor_warning"], report["constraint_warning"]):
        if warning:
            print(f"warning: {warning}", file=sys.stderr)
    if report.get("report_png"):
        print(f"report: {report['report_png']}")


def _fit_stage(workspace: Workspace, session: str, material: str, settings: FitSettings, uncalibrated: bool,
               as_json: bool):  # fmt: skip
    """(exit status, the JSON report or None); a progress bar with the loss, then the fit's table unless
    `as_json`."""
    from render_backend.mitsuba_setup import RenderSetupError
    from swatchlab.sessions.fitting import FitJobError, fit_material

    with tqdm(total=settings.iterations, unit="step", desc=f"fit {material}", file=sys.stderr, disable=None) as bar:

        def on_step(step):
            bar.set_postfix(loss=f"{step.loss:.4g}")
            bar.update(1)

        def on_evaluation(shot):
            bar.write(f"evaluated {shot['file']} ({shot['split']}): loss {shot['loss']:.4g}", file=sys.stderr)

        try:
            report = fit_material(workspace, session, material, settings, uncalibrated=uncalibrated, on_step=on_step,
                                  on_evaluation=on_evaluation)  # fmt: skip
        except (FitJobError, RenderSetupError, ValueError) as error:
            print(f"fit: {error}; nothing was stored", file=sys.stderr)
            return EXIT_SOME_FAILED, None
    if not as_json:
        rows = []
        for name, value in report["parameters"].items():
            start = report["initial"][name]
            show = (lambda v: ", ".join(f"{x:.4g}" for x in v)) if isinstance(value, list) else (lambda v: f"{v:.4g}")
            rows.append([name, show(start), show(value)])
        print(_table(rows, ["parameter", "initial", "fitted"]))
        shots = [[s["file"], s["split"], f"{s['loss']:.4g}", f"{s['rmse']:.4g}", str(s["pixels"])]
                 for s in report["shots"]]  # fmt: skip
        print()
        print(_table(shots, ["shot", "split", "loss", "rmse", "pixels"]))
        means = report["mean_loss"]
        shown = {k: "none" if v is None else f"{v:.4g}" for k, v in means.items()}
        print(f"\nfit {report['fit_id']} of {material}: final loss {report['loss']:.4g} after "
              f"{report['iterations']} steps ({report['seconds']:.1f} s); mean loss fit {shown['fit']}, "
              f"held-out {shown['holdout']}")  # fmt: skip
        print(f"plot: {report['plot']}")
    return EXIT_OK, report


def _compare_stage(workspace: Workspace, session: str, settings: CompareSettings, run_on: RunOn, as_json: bool):
    """(exit status, the JSON report or None); prints per-shot and aggregate tables unless `as_json`."""
    from compare import MetricInputError
    from swatchlab.sessions.comparison import CompareJobError, compare_session

    total = len(workspace.renders.of_session(session))
    executor = run_on.executor("compare")
    if executor is None:
        return EXIT_SOME_FAILED, None
    try:
        with tqdm(total=total, unit="render", desc="compare", file=sys.stderr, disable=None) as bar:
            report = compare_session(workspace, session, settings, executor=executor, retries=run_on.retries,
                                     on_progress=lambda result: bar.update(1))  # fmt: skip
    except (CompareJobError, MetricInputError) as error:
        print(f"compare: {error}", file=sys.stderr)
        return EXIT_SOME_FAILED, None
    finally:
        executor.close()
    failed = [r for r in report["comparisons"] if r["status"] == "failed"]
    for r in failed:
        print(f"compare: {r['file']} ({r['model']}) failed: {r['error']}", file=sys.stderr)
    if not as_json:
        from configuration.vocabulary import METRICS

        def number(value, digits=4):
            return "" if value is None else f"{value:.{digits}g}"

        def metrics(row) -> list[str]:  # every metric of the vocabulary, in its order, ΔE00 to 3 digits
            return [number(row[name], 3 if name == "delta_e" else 4) for name in METRICS]

        labels = [metric.label for metric in METRICS.values()]
        rows = [[r["file"], r["model"], r["split"], r["status"], number(r["yarn_scale_px"], 3), *metrics(r)]
                for r in report["comparisons"]]  # fmt: skip
        print(_table(rows, ["shot", "model", "split", "status", "yarn px", *labels]))
        print()
        rows = [[a["material"], a["model"], a["split"], str(a["shots"]), *metrics(a)] for a in report["aggregates"]]
        print(_table(rows, ["material", "model", "split", "shots", *labels]))
    return (EXIT_SOME_FAILED if failed else EXIT_OK), {**report, "executor": executor.name}


def _ingest_settings(args) -> IngestSettings:
    jobs = IngestSettings.jobs if args.jobs is None else args.jobs
    return IngestSettings(demosaic=args.demosaic, compression=args.compression, jobs=jobs)


def _render_settings(args) -> RenderSettings:
    return RenderSettings(quality=args.quality, spp=args.spp, seed=args.seed, target_noise=args.target_noise,
                          max_spp=args.max_spp, max_seconds=args.max_seconds)  # fmt: skip


def _fit_settings(args) -> FitSettings:
    return FitSettings(iterations=args.iterations, learning_rate=args.learning_rate,
                       parameterisation=args.parameterisation, quality=args.quality, spp=args.spp,
                       max_width=args.max_width, seed=args.seed)  # fmt: skip


def _calibrate_settings(args) -> CalibrateSettings:
    return CalibrateSettings(shot=args.shot, spp=args.calibration_spp, objective=args.objective, report=args.report,
                             write_report=not args.no_report)  # fmt: skip


def _compare_settings(args) -> CompareSettings:
    return CompareSettings(align=args.align, uncalibrated=args.uncalibrated)


def _run_on(args) -> RunOn:
    return RunOn(jobs=args.jobs, scheduler=args.scheduler, retries=args.retries)


def _one_stage(args, command: str, settings_of: Callable, stage: Callable) -> int:
    """Build the stage's settings from the arguments (a bad value: a message and exit 1, nothing opened), run
    `stage(workspace, settings)` on the workspace; with --json, print its report alone on stdout."""
    try:
        settings = settings_of(args)
    except ValueError as error:
        print(f"{command}: {error}; nothing was done", file=sys.stderr)
        return EXIT_SOME_FAILED
    with _open_workspace(args) as workspace:
        status, report = stage(workspace, settings)
    if args.json and report is not None:
        print(json.dumps(report, indent=2))
    return status


def cmd_calibrate(args) -> int:
    return _one_stage(args, "calibrate", _calibrate_settings,
                      lambda workspace, settings: _calibrate_stage(workspace, args.session, settings, args.json))  # fmt: skip


def cmd_ingest(args) -> int:
    def stage(workspace, settings):
        status, _, report = _ingest_stage(Path(args.session_dir), workspace, settings, args.json)
        return status, report

    return _one_stage(args, "ingest", _ingest_settings, stage)


def cmd_render(args) -> int:
    return _one_stage(args, "render", _render_settings, lambda workspace, settings: _render_stage(
        workspace, args.session, args.model, settings, _run_on(args), args.json))  # fmt: skip


def cmd_fit(args) -> int:
    return _one_stage(args, "fit", _fit_settings, lambda workspace, settings: _fit_stage(
        workspace, args.session, args.material, settings, args.uncalibrated, args.json))  # fmt: skip


def cmd_compare(args) -> int:
    return _one_stage(args, "compare", _compare_settings, lambda workspace, settings: _compare_stage(
        workspace, args.session, settings, _run_on(args), args.json))  # fmt: skip


def serve(workspace_root: Path, host: str, port: int) -> int:
    """Serve the gallery of `workspace_root` until interrupted."""
    import uvicorn

    from web import create_app

    try:
        app = create_app(workspace_root)
    except (FileNotFoundError, RuntimeError) as error:
        print(f"serve: {error}", file=sys.stderr)
        return EXIT_SOME_FAILED
    shown = f"[{host}]" if ":" in host else host
    print(f"gallery: http://{shown}:{port}/  (Ctrl+C stops it)", flush=True)
    uvicorn.run(app, host=host, port=port, log_level="warning")
    return EXIT_OK


def cmd_serve(args) -> int:
    return serve(args.workspace if args.workspace is not None else default_workspace_path(), args.host, args.port)


@dataclass(frozen=True)
class DemoSettings:
    """The demo's settings of each stage: the command line's ingest and render options, a 32 spp
    calibration with its report (`--report`, else in the workspace's reports/), a small fit of
    `fit_material` (None: no fit), a plain comparison."""

    ingest: IngestSettings
    calibrate: CalibrateSettings
    fit_material: str | None
    fit: FitSettings
    render: RenderSettings
    compare: CompareSettings

    @classmethod
    def from_args(cls, args) -> DemoSettings:
        return cls(
            ingest=_ingest_settings(args),
            calibrate=CalibrateSettings(spp=32, report=args.report),
            fit_material=None if args.fit_material == "none" else args.fit_material,
            fit=FitSettings(iterations=args.fit_iterations, spp=8, max_width=48, quality=args.quality, seed=args.seed),
            render=_render_settings(args),
            compare=CompareSettings(),
        )


def cmd_demo(args) -> int:
    """The whole pipeline on the built-in session; each stage says how long it took."""
    from swatchlab.demo.session import write_demo_session

    stages: dict[str, dict | None] = {}
    where = sys.stderr if args.json else sys.stdout  # with --json, stdout carries the report alone
    with _open_workspace(args) as workspace:
        try:
            demo = DemoSettings.from_args(args)
        except ValueError as error:
            print(f"demo: {error}; nothing was done", file=sys.stderr)
            return EXIT_SOME_FAILED
        run_on = _run_on(args)
        started = time.perf_counter()
        session_dir = write_demo_session(workspace.root / "demo", truth_spp=args.truth_spp)
        print(f"[demo] session written to {session_dir} ({time.perf_counter() - started:.1f} s)", file=where)
        started = time.perf_counter()
        status, session, stages["ingest"] = _ingest_stage(session_dir, workspace, demo.ingest, args.json)
        print(f"[demo] ingest: {time.perf_counter() - started:.1f} s", file=where)
        if status == EXIT_OK:
            started = time.perf_counter()
            status, stages["calibrate"] = _calibrate_stage(workspace, session, demo.calibrate, args.json)
            print(f"[demo] calibrate: {time.perf_counter() - started:.1f} s", file=where)
        if status == EXIT_OK and demo.fit_material is not None:
            started = time.perf_counter()
            status, stages["fit"] = _fit_stage(workspace, session, demo.fit_material, demo.fit, False, args.json)
            print(f"[demo] fit {demo.fit_material} ({demo.fit.iterations} steps): {time.perf_counter() - started:.1f} s",
                  file=where)  # fmt: skip
        if status == EXIT_OK:
            started = time.perf_counter()
            status, stages["render"] = _render_stage(workspace, session, args.model, demo.render, run_on, args.json)
            print(f"[demo] render {args.model} at {demo.render.quality_name}: {time.perf_counter() - started:.1f} s",
                  file=where)  # fmt: skip
        if status == EXIT_OK:
            started = time.perf_counter()
            status, stages["compare"] = _compare_stage(workspace, session, demo.compare, run_on, args.json)
            print(f"[demo] compare: {time.perf_counter() - started:.1f} s", file=where)
        print(f"\nworkspace:  {workspace.root.resolve()}", file=where)
        print(f"catalogue:  {(workspace.root / 'catalog.sqlite').resolve()}", file=where)
        print(f"images:     {workspace.objects.root.resolve()}", file=where)
        print(f"session:    {session_dir.resolve()}", file=where)
    if args.json:
        print(json.dumps(stages, indent=2))
    if status == EXIT_OK and not args.no_serve:
        return serve(workspace.root, args.host, args.port)
    return status


# What `check` prints for each list of its report, in this order.
_CHECK_LABELS = (("integrity", "integrity"), ("foreign_keys", "foreign key"), ("missing", "missing"),
                 ("orphaned", "orphaned"), ("corrupt", "corrupt"), ("temporaries", "stale temporary"),
                 ("in_flight", "in flight"))  # fmt: skip


def cmd_check(args) -> int:
    """The workspace's checks (`Workspace.verify`); it sweeps nothing: stale temp files are named, and the
    next command that writes sweeps them."""
    with _open_workspace(args, sweep=False) as workspace:
        report = workspace.verify(rehash=args.rehash)
    if args.json:
        print(json.dumps({**report.__dict__, "ok": report.ok}, indent=2))
    else:
        print(f"{report.objects_checked} objects checked")
        for key, label in _CHECK_LABELS:
            for item in getattr(report, key):
                print(f"{label}: {item}" + (" (its writer is at work; no fault)" if key == "in_flight" else ""))
        print("workspace is consistent" if report.ok else "workspace has problems")
    return EXIT_OK if report.ok else EXIT_SOME_FAILED


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text}")
    return value


def _nonnegative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text}")
    return value


def _option_parser() -> argparse.ArgumentParser:
    return argparse.ArgumentParser(add_help=False)


def _workspace_options() -> argparse.ArgumentParser:
    options = _option_parser()
    options.add_argument("--workspace", type=Path, default=None,
                         help="workspace folder (default: $SWATCHLAB_WORKSPACE, else ./swatchlab-workspace)")  # fmt: skip
    return options


def _parallel_options() -> argparse.ArgumentParser:
    options = _option_parser()
    options.add_argument("--jobs", type=_positive_int, default=RunOn.jobs, metavar="N",
                         help="work on N at once: ingest decodes N shots in N worker processes, render and compare "
                         "run their jobs in N worker processes (default: one at a time, in this process)")  # fmt: skip
    return options


def _cluster_options() -> argparse.ArgumentParser:
    options = _option_parser()
    options.add_argument("--scheduler", default=RunOn.scheduler, metavar="tcp://HOST:8786",
                         help="run the jobs on a Dask cluster (see README: dask scheduler / dask worker)")  # fmt: skip
    options.add_argument("--retries", type=_nonnegative_int, default=RunOn.retries,
                         help=f"attempts after a job's first failure or its worker's death (default {RunOn.retries})")  # fmt: skip
    return options


def _ingest_options() -> argparse.ArgumentParser:
    from ingest import DEMOSAIC_MODES

    default = IngestSettings()
    options = _option_parser()
    options.add_argument("--demosaic", choices=DEMOSAIC_MODES, default=default.demosaic,
                         help="half: 2x2 binning, quarter resolution, no interpolation; full: LibRaw AHD "
                         f"(default {default.demosaic})")  # fmt: skip
    options.add_argument("--compression", choices=tuple(COMPRESSIONS), default=default.compression,
                         help=f"EXR compression of stored images (default {default.compression})")  # fmt: skip
    options.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    return options


def _render_options(model: str, quality: str) -> argparse.ArgumentParser:
    """The render dials, defaults from `RenderSettings` (`model` and `quality` are the command's own: the
    render command's are the settings' default, the demo's its preview). A fresh parent parser per command:
    argparse parents share their actions, so one command's set_defaults would change another's defaults."""
    from render_backend.models.registry import MODELS

    default = RenderSettings()
    options = _option_parser()
    options.add_argument("--model", choices=(*MODELS, "all"), default=model,
                         help=f"the appearance model (default {model}): "
                         + "; ".join(m.description for m in MODELS.values()) + "; all: every one")  # fmt: skip
    options.add_argument("--quality", choices=tuple(QUALITIES), default=quality,
                         help=f"spp, path depth, fiber density, voxel size (default {quality})")  # fmt: skip
    options.add_argument("--spp", type=_positive_int, default=default.spp,
                         help="samples per pixel (overrides --quality)")  # fmt: skip
    options.add_argument("--seed", type=int, default=default.seed,
                         help=f"Monte Carlo seed (renders are deterministic; default {default.seed})")  # fmt: skip
    options.add_argument("--target-noise", type=_positive_float, default=default.target_noise, metavar="NOISE",
                         help="render in rounds until the sample region's relative RMS noise is at most NOISE "
                         "(e.g. 0.02; --spp is then the first round's)")  # fmt: skip
    options.add_argument("--max-spp", type=_positive_int, default=default.max_spp,
                         help=f"with --target-noise: stop at this many spp (default {TARGET_NOISE_MAX_SPP})")  # fmt: skip
    options.add_argument("--max-seconds", type=_positive_float, default=default.max_seconds,
                         help="with --target-noise: stop a render after this long")  # fmt: skip
    return options


def _add_ingest(commands, common: list) -> None:
    ingest = commands.add_parser("ingest", parents=[*common, _parallel_options(), _ingest_options()],
                                 help="decode a capture session's raw files into the workspace")  # fmt: skip
    ingest.add_argument("session_dir", metavar="SESSION_DIR", help="folder with session.toml and the raw files")
    ingest.set_defaults(handler=cmd_ingest)


def _add_demo(commands, common: list) -> None:
    from swatchlab.demo.session import TRUTH_SPP

    demo = commands.add_parser("demo", parents=[*common, _parallel_options(), _cluster_options(), _ingest_options(),
                                                _render_options("all", "preview")],
                               help="write the built-in demo session and run the pipeline on it")  # fmt: skip
    demo.set_defaults(handler=cmd_demo)
    demo.add_argument("--no-serve", action="store_true", help="stop after the pipeline instead of serving the gallery")
    demo.add_argument("--truth-spp", type=_positive_int, default=TRUTH_SPP,
                      help=f"samples per pixel of the truth model's sample photographs (default {TRUTH_SPP})")  # fmt: skip
    demo.add_argument("--fit-material", choices=("cotton", "silk", "none"), default="cotton",
                      help="the material the demo fits before rendering (default cotton; none: no fit)")  # fmt: skip
    demo.add_argument("--fit-iterations", type=_positive_int, default=20, help="the demo fit's steps (default 20)")
    demo.add_argument("--host", default="127.0.0.1",
                      help="the gallery's address (default 127.0.0.1: this machine only)")  # fmt: skip
    demo.add_argument("--port", type=int, default=8000, help="the gallery's port (default 8000)")
    demo.add_argument("--report", type=Path, default=None,
                      help="calibration report PNG (default: WORKSPACE/reports/calibration-demo-ID.png)")  # fmt: skip


def _add_calibrate(commands, common: list) -> None:
    from calib.constrained_solve import OBJECTIVES

    default = CalibrateSettings()
    calibrate = commands.add_parser("calibrate", parents=common,
                                    help="solve the colour matrix of a session's chart shot, with a ΔE report")  # fmt: skip
    calibrate.add_argument("session", metavar="SESSION", help="the session's name (as ingested)")
    calibrate.add_argument("--shot", default=default.shot, help="the chart shot's file (default: the session's first)")
    calibrate.add_argument("--objective", choices=OBJECTIVES, default=default.objective,
                           help="what the white-exact matrix minimises over the other patches: ciede2000, their mean"
                                " ΔE00, or lsq, their squared error in linear RGB (default"
                                f" {default.objective})")  # fmt: skip
    report = calibrate.add_mutually_exclusive_group()
    report.add_argument("--report", type=Path, default=default.report, metavar="FILE.png",
                        help="write the report PNG here (default: WORKSPACE/reports/calibration-SESSION-ID.png)")
    report.add_argument("--no-report", action="store_true", default=not default.write_report,
                        help="write no report PNG")  # fmt: skip
    calibrate.add_argument("--spp", dest="calibration_spp", type=_positive_int, default=default.spp,
                           help=f"samples per pixel of the rendered reference chart (default {default.spp})")  # fmt: skip
    calibrate.add_argument("--json", action="store_true", help="print one JSON object instead of the report")
    calibrate.set_defaults(handler=cmd_calibrate)


def _add_render(commands, common: list) -> None:
    render = commands.add_parser("render", parents=[*common, _parallel_options(), _cluster_options(),
                                                    _render_options("fiber", RenderSettings().quality_name)],
                                 help="render every sample shot's configuration")  # fmt: skip
    render.add_argument("session", metavar="SESSION", help="the session's name (as ingested)")
    render.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    render.set_defaults(handler=cmd_render)


def _add_fit(commands, common: list) -> None:
    from fit.parameters import PARAMETERISATIONS

    default = FitSettings()
    fit = commands.add_parser("fit", parents=common,
                              help="fit a material's fiber parameters to its fit shots; evaluate on held-out shots")  # fmt: skip
    fit.add_argument("session", metavar="SESSION", help="the session's name (as ingested)")
    fit.add_argument("--material", required=True, help="the material to fit (a [materials.NAME] of the manifest)")
    fit.add_argument("--iterations", type=_positive_int, default=default.iterations,
                     help=f"optimisation steps (default {default.iterations})")  # fmt: skip
    fit.add_argument("--learning-rate", type=float, default=default.learning_rate,
                     help=f"Adam's step in rescaled units, for every parameter (default {default.learning_rate})")  # fmt: skip
    fit.add_argument("--parameterisation", choices=PARAMETERISATIONS, default=default.parameterisation,
                     help="optimise r_p(value) (the rescaling of Khungurn et al. 2015, supplementary Section 3) or the raw values "
                     f"(default {default.parameterisation})")  # fmt: skip
    fit.add_argument("--quality", choices=tuple(QUALITIES), default=default.preset.name,
                     help="path depth and fiber density of the fit's and the evaluation's renders "
                     f"(default {default.preset.name})")  # fmt: skip
    fit.add_argument("--spp", type=_positive_int, default=default.spp,
                     help=f"samples per pixel of each fit step (default {default.spp})")  # fmt: skip
    fit.add_argument("--max-width", type=_positive_int, default=default.max_width,
                     help=f"fit on photographs box-averaged to at most this width (default {default.max_width})")  # fmt: skip
    fit.add_argument("--seed", type=int, default=default.seed, help=f"Monte Carlo seed (default {default.seed})")
    fit.add_argument("--uncalibrated", action="store_true",
                     help="use the photographs without a colour matrix (already in render RGB)")  # fmt: skip
    fit.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    fit.set_defaults(handler=cmd_fit)


def _add_compare(commands, common: list) -> None:
    default = CompareSettings()
    compare = commands.add_parser("compare", parents=[*common, _parallel_options(), _cluster_options()],
                                  help="metrics and error images of every newest render against its photograph")  # fmt: skip
    compare.add_argument("session", metavar="SESSION", help="the session's name (as ingested)")
    compare.add_argument("--align", action="store_true", default=default.align,
                         help="shift each render onto its photograph by phase correlation first (shift recorded)")  # fmt: skip
    compare.add_argument("--uncalibrated", action="store_true", default=default.uncalibrated,
                         help="use the photographs without a colour matrix (already in render RGB)")  # fmt: skip
    compare.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    compare.set_defaults(handler=cmd_compare)


def _add_serve_and_check(commands, common: list) -> None:
    serve_command = commands.add_parser("serve", parents=common, help="serve the workspace's comparison gallery")
    serve_command.add_argument("--host", default="127.0.0.1",
                               help="address to bind (default 127.0.0.1: this machine only)")  # fmt: skip
    serve_command.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    serve_command.set_defaults(handler=cmd_serve)
    check = commands.add_parser("check", parents=common, help="verify the workspace's catalogue against its store")
    check.add_argument("--rehash", action="store_true", help="also re-hash every object (slow)")
    check.add_argument("--json", action="store_true")
    check.set_defaults(handler=cmd_check)


def build_parser() -> argparse.ArgumentParser:
    """The command line: one sub-parser per command, each stage's defaults read from its settings object."""
    parser = argparse.ArgumentParser(prog="swatchlab", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    common = [_workspace_options()]
    for add in (_add_ingest, _add_demo, _add_calibrate, _add_render, _add_fit, _add_compare, _add_serve_and_check):
        add(commands, common)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except WorkspaceUnusable as error:
        print(f"{args.command}: {error}", file=sys.stderr)
        return EXIT_SOME_FAILED
    except sqlite3.DatabaseError as error:
        if type(error) is not sqlite3.DatabaseError:  # locked, a constraint, a bug: not a damaged file
            raise
        root = _workspace_root(args)
        print(f"{args.command}: the catalogue of workspace {root} is damaged ({error}); swatchlab check"
              f" --workspace {root} says where", file=sys.stderr)  # fmt: skip
        return EXIT_SOME_FAILED
    except KeyboardInterrupt:
        print("interrupted: what was catalogued is whole; run the command again to finish", file=sys.stderr)
        return 130
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_SOME_FAILED
