"""The `swatchlab` command: parses arguments, calls the stage libraries, prints results.

Each stage's dials are one settings object, the only source of their defaults
(`IngestSettings`, `CalibrateSettings`, `FitSettings`, `RenderSettings`,
`CompareSettings`; where the jobs run, `RunOn`): the parser reads its defaults
from them, each command builds its stage's object from its arguments, and the
demo builds the same objects itself.
"""

from __future__ import annotations

import argparse
import errno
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
from catalog.database import DATABASE_NAME, WorkspaceError
from catalog.exr_io import COMPRESSIONS
from configuration.vocabulary import MODEL_NAMES
from fit.settings import FitSettings
from ingest import IngestSettings
from ingest.manifest import shutter_text
from render_backend.quality import QUALITIES
from render_backend.settings import TARGET_NOISE_MAX_SPP, RenderSettings
from swatchlab.executors import DEFAULT_RETRIES
from swatchlab.sessions.calibration import CalibrateSettings, geometry_line
from swatchlab.sessions.comparison import CompareSettings

# The exit statuses (the README's table): 0 all done; 1 some of the work failed or could not start (each
# cause one line on stderr); 2 the command line or the manifest is invalid (nothing done); 3 the gallery
# cannot listen on its address (the port is in use); 130 interrupted.
EXIT_OK, EXIT_SOME_FAILED, EXIT_INVALID, EXIT_ADDRESS_IN_USE, EXIT_INTERRUPTED = 0, 1, 2, 3, 130

USER_HELP = """\
swatchlab calibrates photographs of fabric samples and a ColorChecker taken on a
measurement apparatus, renders each photographed configuration with three fabric
appearance models (Mitsuba 3), fits a material's fiber parameters to its
photographs, and measures every render against its photograph.

The usual order, on one capture session (a folder with session.toml and the raw files):

  swatchlab ingest path/to/session        decode the raw files into the workspace
  swatchlab calibrate SESSION             solve the colour matrix from the chart shot
  swatchlab fit SESSION --material M      fit a material's fiber parameters (optional)
  swatchlab render SESSION                render every sample shot's configuration
  swatchlab compare SESSION               metrics and error images, render against photo
  swatchlab serve                         browse photographs and renders side by side

SESSION is the name in the manifest (ingest prints it). `swatchlab demo` runs it all
on a built-in session. `swatchlab COMMAND --help` lists a command's options."""

USER_EPILOG = """\
workspace: every result goes into one workspace folder (a catalogue, catalog.sqlite,
and the images it names): --workspace DIR, before or after the command, else
$SWATCHLAB_WORKSPACE, else ./swatchlab-workspace. Only ingest and demo create one;
the other commands refuse a folder that holds no workspace.

exit status: 0 all done; 1 some of the work failed or could not start (one line on
stderr for each cause); 2 invalid command line or manifest (nothing done); 3 serve
(or demo's gallery) cannot listen on its address; 130 interrupted (what was
catalogued is whole: run the command again to finish)."""


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line on stderr, naming the command and where to look."""

    def error(self, message: str):
        self.exit(EXIT_INVALID, f"{self.prog}: {message} (see {self.prog} --help)\n")


JOBS_AUTO = "auto"  # --jobs's default: as many as the usable cores
# The demo's fit: each model 40 steps at the fit command's learning rate, on cotton's 8 fit shots, each step but the
# first and last rendering 4 of them in turn, at 4 spp, on photographs box-averaged to 40 px across. Measured on
# the shipped captures (18 Dec, idle), cotton's held-out mean-colour ΔE00 (fiber / Volume/BCSDF / microflake) and
# the fit stage's seconds: 20 steps at 0.1 with 4 shots a step 6.85 / 5.91 / 6.67, 117 s; the same with all 8 a
# step 6.97 / 6.25 / 7.75, 178 s; 40 steps at 0.05 with 4 a step 4.88 / 4.11 / 6.51, 182 s.
DEMO_FIT_STEPS = 40
DEMO_FIT_SPP = 4
DEMO_FIT_TARGETS_PER_STEP = 4
# The demo fit measures its loss at every 5th step (and the last): each measurement an independent render of the
# step's shots, which the steps do not use. Measured 23 Dec, 12-step fits of cotton back to back in one process,
# without the measurement over with it: fiber 0.86 / 0.93, Volume/BCSDF 0.79 / 0.69, microflake 0.79 / 0.83.
DEMO_FIT_LOSS_EVERY = 5


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity, which a container or `taskset` narrows)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


@dataclass(frozen=True)
class RunOn:
    """Where a stage's jobs run (`swatchlab.executors.executor_for`): `jobs` worker processes (`JOBS_AUTO`:
    the usable cores; 1: in this process), or the Dask cluster at `scheduler`; `retries` more attempts for a
    job that fails."""

    jobs: int | str = JOBS_AUTO
    scheduler: str | None = None
    retries: int = DEFAULT_RETRIES

    @property
    def workers(self) -> int:
        """How many jobs run at once here: `jobs`, with auto as the usable cores."""
        return usable_cores() if self.jobs == JOBS_AUTO else self.jobs

    def describe(self) -> str:
        """Where the jobs run, for the progress line: "in this process", "in 2 worker processes", ..."""
        if self.scheduler:
            return f"on the Dask cluster at {self.scheduler}"
        return "in this process" if self.workers == 1 else f"in {self.workers} worker processes"

    def executor(self, command: str):
        """The executor these options ask for, or None after printing why it cannot start (`command: ...`)."""
        from swatchlab.executors import executor_for

        try:
            return executor_for(self.workers, self.scheduler)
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


def _progress(line: str) -> None:
    """One line on stderr at once: every long command says what it is doing before its first slow step (the
    progress bars show only on a terminal)."""
    print(line, file=sys.stderr, flush=True)


class WorkspaceUnusable(Exception):
    """The workspace a command names cannot be opened; the message is one line (`main` prints it, exit 1)."""


def _workspace_root(args) -> Path:
    return args.workspace if args.workspace is not None else default_workspace_path()


def _existing_workspace(root: Path) -> Path:
    """`root` when it holds a workspace's catalogue; else `WorkspaceUnusable` (a mistyped --workspace is not
    made: only ingest and demo create a workspace)."""
    if root.is_dir() and (root / DATABASE_NAME).is_file():
        return root
    what = (f"does not exist (no {DATABASE_NAME})" if not root.exists() else "is a file, not a folder"
            if not root.is_dir() else f"holds no catalogue (no {DATABASE_NAME})")  # fmt: skip
    raise WorkspaceUnusable(f"workspace {root} {what}; swatchlab ingest creates one, or name yours with --workspace")


def _open_workspace(args, *, sweep: bool = True, create: bool = False) -> Workspace:
    """The workspace --workspace names, opened to write, the temp files of writers that died swept first
    unless `sweep` is False (`check`, which names them instead). Made when missing only with `create`
    (ingest, demo); else a folder without a catalogue is refused. One that cannot be opened (a file, a
    folder this user cannot write, a catalogue of a newer schema or not SQLite): `WorkspaceUnusable`, one
    line."""
    root = _workspace_root(args)
    if not create:
        _existing_workspace(root)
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
        if outcome.no_dark:
            note = (note + "; " if note else "") + f"no dark frame subtracted: {outcome.no_dark}"
        if outcome.warning:
            note = (note + "; " if note else "") + f"warning: {outcome.warning}"
        known = outcome.iso is not None
        rows.append(
            [
                outcome.file,
                outcome.status,
                f"{outcome.iso:g}" if known else "",
                shutter_text(outcome.exposure_s) if known else "",
                f"f/{outcome.f_number:g}" if known else "",
                f"{outcome.scale:.4g}" if outcome.scale is not None else "",
                f"{100 * outcome.clipped_fraction:.2f}%" if outcome.clipped_fraction is not None else "",
                (outcome.image or "")[:12],
                note,
            ]
        )
    print(_table(rows, ["file", "status", "ISO", "shutter", "aperture", "scale", "clipped", "image", "note"]))
    done = len(report.shots) - report.failed
    print(f"\n{report.session}: {done} of {len(report.shots)} shots in the workspace ({report.seconds:.1f} s)")


def _load_manifest(session_path: Path):
    """The `CaptureSession` of a session folder (or of its session.toml), or None after listing every
    problem of its manifest on stderr: the caller exits 2 before it opens or makes a workspace."""
    from ingest import ManifestError, load_session

    try:
        return load_session(session_path)
    except ManifestError as error:
        print(f"ingest: invalid manifest, nothing was written ({len(error.problems)} problem(s)):", file=sys.stderr)
        print(str(error), file=sys.stderr)
        return None


def _ingest_stage(session, workspace: Workspace, settings: IngestSettings, as_json: bool):
    """(exit status, the JSON report or None) of ingesting `session` (a loaded `CaptureSession`); prints the
    table unless `as_json`."""
    from ingest import ingest_session

    _progress(f"ingest {session.name}: {len(session.shots)} shots from {session.root}, {RunOn(jobs=settings.jobs).describe()}")
    with tqdm(
        total=len(session.shots), unit="shot", desc=f"ingest {session.name}", file=sys.stderr, disable=None
    ) as bar:
        report = ingest_session(session, workspace, settings, on_progress=lambda outcome: bar.update(1))
    if not as_json:
        _print_ingest(report)
    for outcome in report.shots:
        if outcome.status == "failed":
            print(f"ingest: {outcome.file}: {outcome.error}", file=sys.stderr)
    return (EXIT_SOME_FAILED if report.failed else EXIT_OK), report.to_dict()


def _render_stage(workspace: Workspace, session: str, model: str, settings: RenderSettings, run_on: RunOn,
                  as_json: bool, *, resolution: tuple[int, int] | None = None, max_width: int | None = None,
                  output: Path | None = None, only_noisier_than: float | None = None):  # fmt: skip
    """(exit status, the JSON report or None): `model` ("all": every one) renders the session as `settings`
    says (at the photographs' size, or a quick look's: `resolution`, `max_width`), on the executor `run_on`
    asks for; with `output`, writes each render there as SHOT_MODEL.exr; with `only_noisier_than`, renders only
    the shots whose newest render is noisier (`render_session`); prints the table unless `as_json`."""
    from render_backend.models.registry import MODELS

    models = list(MODELS) if model == "all" else [model]
    total = len(models) * sum(row.role == "sample" for row in workspace.images.of_session(session))
    size = (f"{resolution[0]}x{resolution[1]}" if resolution else f"at most {max_width} px wide" if max_width
            else "the photographs' size")  # fmt: skip
    _progress(f"render {session}: {total} render(s), {', '.join(models)} at {settings.quality_name} quality,"
              f" {size}, {run_on.describe()}")  # fmt: skip

    from render_backend.mitsuba_setup import RenderSetupError
    from swatchlab.sessions.rendering import RenderJobError, outcomes_to_dict, render_session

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
                                           on_skip=skip, resolution=resolution, max_width=max_width,
                                           only_noisier_than=only_noisier_than)  # fmt: skip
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
    exported = []
    if output is not None:
        from swatchlab.sessions.export import export_renders

        try:
            exported = export_renders(workspace, session, outcomes, output)
        except OSError as error:
            print(f"render: cannot write the EXR files into {output} ({error.strerror or error}:"
                  f" {error.filename or output}); the renders are catalogued", file=sys.stderr)  # fmt: skip
            return EXIT_SOME_FAILED, None
    if not as_json:
        rows = [
            [o.file, o.material, o.model, o.status, f"{o.width}x{o.height}" if o.width else "", str(o.spp or ""),
             f"{o.seconds:.1f}" if o.seconds else "", f"{o.noise:.3f}" if o.noise is not None else "",
             str(o.fibers_kept or ""), (o.render or "")[:12]]
            for o in outcomes
        ]  # fmt: skip
        headers = ["file", "material", "model", "status", "size", "spp", "seconds", "noise", "fibers", "render"]
        print(_table(rows, headers))
        print(f"{len(outcomes) - len(failed)} of {len(outcomes)} renders done on {executor.name}"
              f" ({executor.workers} worker{'s' if executor.workers != 1 else ''})")  # fmt: skip
        if output is not None:
            print(f"{len(exported)} EXR file(s) written to {output}")
    status = EXIT_SOME_FAILED if failed else EXIT_OK
    return status, {**outcomes_to_dict(session, outcomes), "skipped": skipped, "executor": executor.name,
                    "exported": [str(path) for path in exported]}  # fmt: skip


def _calibrate_stage(workspace: Workspace, session: str, settings: CalibrateSettings, as_json: bool):
    """(exit status, the JSON report or None); prints the report unless `as_json`. Nothing is stored on failure."""
    _progress(f"calibrate {session}: finding the chart in {settings.shot or 'the first chart shot'}, rendering its"
              f" reference at {settings.spp} spp, solving the {settings.objective} matrix")  # fmt: skip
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
    geometry = report.get("geometry") or {}
    print(geometry_line(geometry))
    for warning in (report["anchor_warning"], report["constraint_warning"], geometry.get("warning")):
        if warning:
            print(f"warning: {warning}", file=sys.stderr)
    if report.get("report_png"):
        print(f"report: {report['report_png']}")


def _fit_stage(workspace: Workspace, session: str, material: str, settings: FitSettings, uncalibrated: bool,
               as_json: bool, models: tuple[str, ...] = ("fiber",)):  # fmt: skip
    """(exit status, the JSON report or None); a progress bar with the loss per model, then each model's fit
    (`fit_report_lines`) unless `as_json`."""
    stochastic = "" if settings.targets_per_step is None else (
        f" ({settings.targets_per_step} of the fit shots a step, in turn; the first and last all)")
    _progress(f"fit {session} {material} ({', '.join(models)}): {settings.iterations} steps each at {settings.spp} spp"
              f"{stochastic} on photographs at most {settings.max_width} px wide, then an evaluation render of each of"
              " its shots")  # fmt: skip
    from render_backend.mitsuba_setup import RenderSetupError
    from swatchlab.sessions.fitting import FitJobError, fit_material, fit_report_lines

    with tqdm(total=settings.iterations * len(models), unit="step", desc=f"fit {material}", file=sys.stderr,
              disable=None) as bar:  # fmt: skip

        def on_model(model):
            bar.set_description(f"fit {material} {model}")

        def on_step(step):
            if math.isfinite(step.loss):  # a step that measured its loss (--loss-every)
                bar.set_postfix(loss=f"{step.loss:.4g}")
            bar.update(1)

        def on_evaluation(shot):
            bar.write(f"evaluated {shot['file']} ({shot['split']}): loss {shot['loss']:.4g}", file=sys.stderr)

        try:
            report = fit_material(workspace, session, material, settings, models=models, uncalibrated=uncalibrated,
                                  on_model=on_model, on_step=on_step, on_evaluation=on_evaluation)  # fmt: skip
        except (FitJobError, RenderSetupError, ValueError) as error:
            print(f"fit: {error}; nothing was stored", file=sys.stderr)
            return EXIT_SOME_FAILED, None
    if not as_json:
        print("\n".join(fit_report_lines(report)))
    return EXIT_OK, report


def _compare_stage(workspace: Workspace, session: str, settings: CompareSettings, run_on: RunOn, as_json: bool):
    """(exit status, the JSON report or None); prints per-shot and aggregate tables, and what each metric
    measures and which way is better, unless `as_json`."""
    total = len(workspace.renders.of_session(session))
    _progress(f"compare {session}: {total} render(s) against their calibrated photographs, {run_on.describe()}")
    from compare import MetricInputError
    from swatchlab.sessions.comparison import CompareJobError, compare_session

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
        print()
        print(_metric_legend(METRICS.values()))
    return (EXIT_SOME_FAILED if failed else EXIT_OK), {**report, "executor": executor.name}


def _metric_legend(metrics) -> str:
    """Under the compare tables: each metric's label, which way is better, and what it measures
    (`configuration.vocabulary.METRICS`)."""
    rows = [[m.label, "lower" if m.lower_is_better else "higher", m.meaning] for m in metrics]
    return _table([["yarn px", "", "the yarn period in pixels, the texture metrics' scale"], *rows],
                  ["column", "better", "what it measures"])  # fmt: skip


def _ingest_settings(args) -> IngestSettings:
    return IngestSettings(demosaic=args.demosaic, compression=args.compression, jobs=RunOn(jobs=args.jobs).workers)


def _render_settings(args) -> RenderSettings:
    return RenderSettings(quality=args.quality, spp=args.spp, seed=args.seed, target_noise=args.target_noise,
                          max_spp=args.max_spp, max_seconds=args.max_seconds)  # fmt: skip


def _refinement_settings(args):
    from swatchlab.refinement import RefinementSettings

    try:  # --refine-second-pass 0: no second pass
        return RefinementSettings(target_noise=args.refine_noise, max_seconds=args.refine_seconds,
                                  second_pass_seconds=args.refine_second_pass or None)  # fmt: skip
    except ValueError as error:
        raise ValueError(f"{error}: give --refine-second-pass a longer cap than --refine-seconds, or 0 for no"
                         " second pass") from None  # fmt: skip


def _fit_settings(args) -> FitSettings:
    return FitSettings(iterations=args.iterations, learning_rate=args.learning_rate,
                       parameterisation=args.parameterisation, quality=args.quality, spp=args.spp,
                       max_width=args.max_width, seed=args.seed, loss=args.loss,
                       targets_per_step=args.targets_per_step, loss_every=args.loss_every)  # fmt: skip


def _calibrate_settings(args) -> CalibrateSettings:
    return CalibrateSettings(shot=args.shot, spp=args.calibration_spp, objective=args.objective, report=args.report,
                             write_report=not args.no_report)  # fmt: skip


def _compare_settings(args) -> CompareSettings:
    return CompareSettings(align=args.align, uncalibrated=args.uncalibrated)


def _run_on(args) -> RunOn:
    return RunOn(jobs=args.jobs, scheduler=args.scheduler, retries=args.retries)


def _one_stage(args, command: str, settings_of: Callable, stage: Callable, *, create: bool = False) -> int:
    """Build the stage's settings from the arguments (a bad value: a message and exit 1, nothing opened), run
    `stage(workspace, settings)` on the workspace (made when missing only with `create`); with --json,
    print its report alone on stdout."""
    try:
        settings = settings_of(args)
    except ValueError as error:
        print(f"{command}: {error}; nothing was done", file=sys.stderr)
        return EXIT_SOME_FAILED
    with _open_workspace(args, create=create) as workspace:
        status, report = stage(workspace, settings)
    if args.json and report is not None:
        print(json.dumps(report, indent=2))
    return status


def _solve_pose_stage(workspace: Workspace, session: str, settings: CalibrateSettings, as_json: bool):
    """`calibrate --solve-pose`: (exit status, the pose report or None); prints the manifest lines unless `as_json`."""
    from calib import ChartNotFound
    from calib.geometry_check import PoseError
    from swatchlab.sessions.calibration import CalibrateJobError, solve_session_pose

    try:
        report = solve_session_pose(workspace, session, settings)
    except (CalibrateJobError, ChartNotFound, PoseError) as error:
        print(f"calibrate --solve-pose: {error}", file=sys.stderr)
        return EXIT_SOME_FAILED, None
    if not as_json:
        print(f"{report['shot']}: reprojection error {report['before']['rms_px']:.2f} px RMS (max"
              f" {report['before']['max_px']:.2f}) with the manifest's camera, {report['after']['rms_px']:.2f} px"
              f" (max {report['after']['max_px']:.2f}) with the pose the chart gives; put in session.toml:")  # fmt: skip
        print("\n".join(report["manifest_lines"]))
    return EXIT_OK, report


def cmd_calibrate(args) -> int:
    if args.solve_pose:
        return _one_stage(args, "calibrate", _calibrate_settings,
                          lambda workspace, settings: _solve_pose_stage(workspace, args.session, settings, args.json))
    return _one_stage(args, "calibrate", _calibrate_settings,
                      lambda workspace, settings: _calibrate_stage(workspace, args.session, settings, args.json))  # fmt: skip


def cmd_ingest(args) -> int:
    session = _load_manifest(Path(args.session_dir))  # before the workspace: an invalid manifest makes nothing
    if session is None:
        return EXIT_INVALID
    return _one_stage(args, "ingest", _ingest_settings,
                      lambda workspace, settings: _ingest_stage(session, workspace, settings, args.json),
                      create=True)  # fmt: skip


def cmd_render(args) -> int:
    return _one_stage(args, "render", _render_settings, lambda workspace, settings: _render_stage(
        workspace, args.session, args.model, settings, _run_on(args), args.json, resolution=args.resolution,
        max_width=args.max_width, output=args.output, only_noisier_than=args.only_noisier_than))  # fmt: skip


def cmd_fit(args) -> int:
    return _one_stage(args, "fit", _fit_settings, lambda workspace, settings: _fit_stage(
        workspace, args.session, args.material, settings, args.uncalibrated, args.json,
        MODEL_NAMES if args.model == "all" else (args.model,)))  # fmt: skip


def cmd_compare(args) -> int:
    return _one_stage(args, "compare", _compare_settings, lambda workspace, settings: _compare_stage(
        workspace, args.session, settings, _run_on(args), args.json))  # fmt: skip


def serve(workspace_root: Path, host: str, port: int, *, on_listening: Callable[[], None] | None = None) -> int:
    """Serve the gallery of `workspace_root` until interrupted. The address is bound before the server starts
    (and the socket handed to it), so an address in use is one line and `EXIT_ADDRESS_IN_USE`. `on_listening`
    is called once the address is bound and the gallery's address printed."""
    import uvicorn

    from web import create_app

    try:
        app = create_app(_existing_workspace(workspace_root))
    except (FileNotFoundError, RuntimeError, WorkspaceError) as error:
        print(f"serve: {error}", file=sys.stderr)
        return EXIT_SOME_FAILED
    try:
        listening = _listening_socket(host, port)
    except OSError as error:
        why = "is in use; name another with --port" if error.errno == errno.EADDRINUSE else (
            f"cannot be bound ({error.strerror or error})")  # fmt: skip
        print(f"serve: address {host} port {port} {why}", file=sys.stderr)
        return EXIT_ADDRESS_IN_USE
    port = listening.getsockname()[1]
    shown = f"[{host}]" if ":" in host else host
    print(f"gallery: http://{shown}:{port}/  (Ctrl+C stops it)", flush=True)
    if on_listening is not None:
        on_listening()
    server = uvicorn.Server(uvicorn.Config(app, host=host, port=port, log_level="warning"))
    with listening:
        server.run(sockets=[listening])
    return EXIT_OK


def _listening_socket(host: str, port: int):
    """A TCP socket bound to (host, port) and listening, as uvicorn binds one (SO_REUSEADDR, so a port left in
    TIME_WAIT by a server that just stopped is free); OSError when the address is taken or cannot be bound."""
    import socket

    family, kind, proto, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0]
    listening = socket.socket(family, kind, proto)
    try:
        listening.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listening.bind(address)
        listening.listen(2048)
    except OSError:
        listening.close()
        raise
    return listening


def cmd_serve(args) -> int:
    return serve(_workspace_root(args), args.host, args.port)


@dataclass(frozen=True)
class DemoSettings:
    """The demo's settings of each stage: the command line's ingest and render options, a 32 spp
    calibration with its report (`--report`, else in the workspace's reports/), a small fit of
    `fit_material` (None: no fit) with each of `fit_models` (the models it renders), a plain comparison."""

    ingest: IngestSettings
    calibrate: CalibrateSettings
    fit_material: str | None
    fit_models: tuple[str, ...]
    fit: FitSettings
    render: RenderSettings
    compare: CompareSettings

    @classmethod
    def from_args(cls, args) -> DemoSettings:
        return cls(
            ingest=_ingest_settings(args),
            calibrate=CalibrateSettings(spp=32, report=args.report),
            fit_material=None if args.fit_material == "none" else args.fit_material,
            fit_models=MODEL_NAMES if args.model == "all" else (args.model,),
            fit=FitSettings(iterations=args.fit_iterations, learning_rate=args.fit_learning_rate, spp=DEMO_FIT_SPP,
                            max_width=48, targets_per_step=DEMO_FIT_TARGETS_PER_STEP, quality=args.quality,
                            loss_every=DEMO_FIT_LOSS_EVERY, seed=args.seed),
            render=_render_settings(args),
            compare=CompareSettings(),
        )


def cmd_demo(args) -> int:
    """The whole pipeline on the built-in session; each stage says how long it took."""
    from swatchlab.demo.session import SHIPPED_CAPTURES, TRUTH_SPP, write_demo_session

    stages: dict[str, dict | None] = {}
    where = sys.stderr if args.json else sys.stdout  # with --json, stdout carries the report alone
    with _open_workspace(args, create=True) as workspace:
        try:
            demo = DemoSettings.from_args(args)
            _refinement_settings(args)  # refused now, not after the pipeline's minutes
        except ValueError as error:
            print(f"demo: {error}; nothing was done", file=sys.stderr)
            return EXIT_SOME_FAILED
        run_on = _run_on(args)
        started = time.perf_counter()
        shipped = args.truth_spp is None and (SHIPPED_CAPTURES / "settings.json").is_file()
        photographs = (f"the shipped sample photographs ({SHIPPED_CAPTURES})" if shipped else
                       f"the truth model's sample photographs at {args.truth_spp or TRUTH_SPP} spp"
                       " (about 2 min at 32 spp on 2 cores)")  # fmt: skip
        print(f"[demo] writing the demo session into {workspace.root / 'demo'}: a chart, a dark frame, flat"
              f" fields, a bracketed silk shot, a lens with vignetting and distortion, and {photographs}", file=where,
              flush=True)  # fmt: skip
        session_dir = write_demo_session(workspace.root / "demo", truth_spp=args.truth_spp)
        print(f"[demo] session written to {session_dir} ({time.perf_counter() - started:.1f} s)", file=where)
        started = time.perf_counter()
        loaded = _load_manifest(session_dir)
        if loaded is None:
            return EXIT_INVALID
        session = loaded.name
        status, stages["ingest"] = _ingest_stage(loaded, workspace, demo.ingest, args.json)
        print(f"[demo] ingest: {time.perf_counter() - started:.1f} s", file=where)
        if status == EXIT_OK:
            started = time.perf_counter()
            status, stages["calibrate"] = _calibrate_stage(workspace, session, demo.calibrate, args.json)
            print(f"[demo] calibrate: {time.perf_counter() - started:.1f} s", file=where)
        if status == EXIT_OK and demo.fit_material is not None:
            started = time.perf_counter()
            status, stages["fit"] = _fit_stage(workspace, session, demo.fit_material, demo.fit, False, args.json,
                                               models=demo.fit_models)  # fmt: skip
            print(f"[demo] fit {demo.fit_material} ({', '.join(demo.fit_models)}; {demo.fit.iterations} steps each):"
                  f" {time.perf_counter() - started:.1f} s", file=where)  # fmt: skip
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
        return _serve_and_refine(workspace.root, session, args)
    return status


def _serve_and_refine(root: Path, session: str, args) -> int:
    """The demo's gallery, served; once it listens, unless `--no-refine`, its renders rendered again to the
    refinement's target noise in the background (`swatchlab.refinement`), stopped with the server."""
    from swatchlab.refinement import BackgroundRefinement, refinement_steps

    settings = _refinement_settings(args)
    if args.no_refine or (args.target_noise is not None and args.target_noise <= settings.target_noise):
        return serve(root, args.host, args.port)  # asked not to, or the renders already aim as low
    models = MODEL_NAMES if args.model == "all" else (args.model,)
    steps = refinement_steps(root, session, models, settings, quality=args.quality, spp=args.spp, seed=args.seed,
                             jobs=args.jobs, scheduler=args.scheduler)  # fmt: skip
    refinement = BackgroundRefinement(root, session, steps, settings)

    again = (f"; then those still above it again, at most {settings.second_pass_seconds:g} s a render"
             if settings.second_pass_seconds else "")  # fmt: skip

    def begin() -> None:
        print(f"[refine] the renders above are speckle at 1:1; rendering every model's again until its noise is"
              f" at most {settings.target_noise:g} of the mean per value (at most {settings.max_seconds:g} s a"
              f" render{again}), model by model: reload the gallery as each finishes (--no-refine: not at all;"
              f" log: {refinement.log_folder / 'refinement.log'})", flush=True)  # fmt: skip
        refinement.start()

    try:
        return serve(root, args.host, args.port, on_listening=begin)
    finally:
        refinement.stop()


# What `check` prints for each list of its report, in this order.
_CHECK_LABELS = (("integrity", "integrity"), ("foreign_keys", "foreign key"), ("missing", "missing"),
                 ("orphaned", "orphaned"), ("corrupt", "corrupt"), ("temporaries", "stale temporary"),
                 ("in_flight", "in flight"))  # fmt: skip


def cmd_intrinsics(args) -> int:
    """`swatchlab intrinsics`: OpenCV's camera calibration of checkerboard shots (calib.intrinsics); prints the
    per-shot and overall reprojection error and the [camera.intrinsics] lines. Needs no workspace."""
    from calib.intrinsics import IntrinsicsError, calibrate_intrinsics_from_files, parse_pattern

    try:
        result = calibrate_intrinsics_from_files(args.shots, parse_pattern(args.pattern), args.square_mm / 1000.0)
    except IntrinsicsError as error:
        print(f"intrinsics: {error}", file=sys.stderr)
        return EXIT_SOME_FAILED
    if args.json:
        print(json.dumps(result.to_dict(), indent=2))
        return EXIT_OK
    rows = [[name, f"{rms:.3f}"] for name, rms in result.per_shot_rms_px.items()]
    rows += [[name, f"skipped: {why}"] for name, why in result.skipped.items()]
    print(_table(rows, ["shot", "RMS px"]))
    print(f"\nRMS reprojection error {result.rms_px:.3f} px over {len(result.per_shot_rms_px)} shots; put in"
          " session.toml (instead of fov_deg):")  # fmt: skip
    print("\n".join(result.manifest_lines()))
    return EXIT_OK


def _add_intrinsics(commands, common: list) -> None:
    # Takes --workspace as every command does, and needs none.
    intrinsics = commands.add_parser("intrinsics", parents=common,
                                     help="calibrate a lens from checkerboard shots (OpenCV) and"
                                     " print its [camera.intrinsics] lines")  # fmt: skip
    intrinsics.add_argument("shots", nargs="+", type=Path, metavar="CHECKERBOARD_SHOT",
                            help="checkerboard shots: PNG, TIFF, JPEG or raw files (DNG, CR2, NEF, ...)")
    intrinsics.add_argument("--pattern", default="9x6", help="inner corners per row x per column (default 9x6)")
    intrinsics.add_argument("--square-mm", type=_positive_float, default=20.0,
                            help="the checkerboard's square size in millimetres (default 20)")
    intrinsics.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    intrinsics.set_defaults(handler=cmd_intrinsics)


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
    value = _whole_number(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text}")
    return value


def _nonnegative_int(text: str) -> int:
    value = _whole_number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text}")
    return value


def _nonnegative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text}") from None
    if not (value >= 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text}")
    return value


def _render_spp(text: str) -> int:
    """A render's samples per pixel, refused at parse time by the rule `RenderSettings` holds (at least 2)."""
    value = _whole_number(text)
    try:
        RenderSettings(spp=value)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return value


def _whole_number(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def _jobs(text: str) -> int | str:
    """--jobs: a whole number >= 1, or auto (`RunOn.workers` makes it the usable cores)."""
    return JOBS_AUTO if text == JOBS_AUTO else _positive_int(text)


def _port(text: str) -> int:
    value = _whole_number(text)
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"expected a port number in [0, 65535] (0: any free one), got {text}")
    return value


def _resolution(text: str) -> tuple[int, int]:
    """WxH, e.g. 160x120."""
    width, sep, height = text.lower().partition("x")
    if not sep or not width.isdigit() or not height.isdigit() or int(width) < 1 or int(height) < 1:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels, e.g. 160x120, got {text!r}")
    return int(width), int(height)


def _option_parser() -> argparse.ArgumentParser:
    return _Parser(add_help=False)


def _workspace_options() -> argparse.ArgumentParser:
    options = _option_parser()
    options.add_argument("--workspace", type=Path, default=None, metavar="DIR",
                         help="workspace folder, here or before the command (default: $SWATCHLAB_WORKSPACE, else"
                         " ./swatchlab-workspace)")  # fmt: skip
    return options


def _parallel_options() -> argparse.ArgumentParser:
    options = _option_parser()
    options.add_argument("--jobs", type=_jobs, default=RunOn.jobs, metavar="N|auto",
                         help="work on N at once: ingest decodes N shots in N worker processes, render and compare "
                         "run their jobs in N worker processes; 1: one at a time, in this process (default auto: "
                         f"the usable cores, {usable_cores()} here)")  # fmt: skip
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
                         help="the samples per pixel by name: " + ", ".join(f"{q.name} {q.spp}" for q in QUALITIES.values())
                         + f" (the presets differ in nothing else; default {quality})")  # fmt: skip
    options.add_argument("--spp", type=_render_spp, default=default.spp,
                         help="samples per pixel, at least 2 (overrides --quality)")  # fmt: skip
    options.add_argument("--seed", type=int, default=default.seed,
                         help=f"Monte Carlo seed (renders are deterministic; default {default.seed})")  # fmt: skip
    options.add_argument("--target-noise", type=_positive_float, default=default.target_noise, metavar="NOISE",
                         help="render in rounds until the sample region's relative RMS noise is at most NOISE "
                         "(e.g. 0.02; --spp is then the first round's)")  # fmt: skip
    options.add_argument("--max-spp", type=_render_spp, default=default.max_spp,
                         help=f"with --target-noise: stop at this many spp (default {TARGET_NOISE_MAX_SPP})")  # fmt: skip
    options.add_argument("--max-seconds", type=_positive_float, default=default.max_seconds,
                         help="with --target-noise: stop a render after this long")  # fmt: skip
    return options


def _add_ingest(commands, common: list) -> None:
    ingest = commands.add_parser("ingest", parents=[*common, _parallel_options(), _ingest_options()],
                                 help="decode a capture session's raw files into the workspace")  # fmt: skip
    ingest.add_argument("session_dir", metavar="SESSION_DIR",
                        help="folder with session.toml and the raw files (or that session.toml)")  # fmt: skip
    ingest.set_defaults(handler=cmd_ingest)


def _add_demo(commands, common: list) -> None:
    from swatchlab.demo.session import TRUTH_SPP
    from swatchlab.refinement import RefinementSettings

    demo = commands.add_parser("demo", parents=[*common, _parallel_options(), _cluster_options(), _ingest_options(),
                                                _render_options("all", "preview")],
                               help="write the built-in demo session and run the pipeline on it")  # fmt: skip
    demo.set_defaults(handler=cmd_demo)
    demo.add_argument("--no-serve", action="store_true", help="stop after the pipeline instead of serving the gallery")
    demo.add_argument("--truth-spp", type=_positive_int, default=None,
                      help="render the truth model's sample photographs at this many samples per pixel (default:"
                           f" the shipped captures when swatchlab/demo/shipped holds them, else {TRUTH_SPP})")  # fmt: skip
    demo.add_argument("--fit-material", choices=("cotton", "silk", "none"), default="cotton",
                      help="the material the demo fits before rendering, with each model it renders (--model;"
                           " default cotton; none: no fit)")  # fmt: skip
    demo.add_argument("--fit-iterations", type=_positive_int, default=DEMO_FIT_STEPS,
                      help=f"the demo fit's steps (default {DEMO_FIT_STEPS})")  # fmt: skip
    demo.add_argument("--fit-learning-rate", type=_positive_float, default=FitSettings().learning_rate,
                      help="Adam's step of the demo fit, in rescaled units (default "
                           f"{FitSettings().learning_rate}, the fit command's)")  # fmt: skip
    refine = RefinementSettings()
    demo.add_argument("--no-refine", action="store_true",
                      help="serve the gallery without rendering the demo's renders again, quieter, in the background")
    demo.add_argument("--refine-noise", type=_positive_float, default=refine.target_noise, metavar="NOISE",
                      help="while the gallery is served, render every model's shots again until their noise per"
                           f" value is at most NOISE (default {refine.target_noise:g}), then compare them")  # fmt: skip
    demo.add_argument("--refine-seconds", type=_positive_float, default=refine.max_seconds, metavar="S",
                      help=f"the refinement's cap on one render's time (default {refine.max_seconds:g} s)")
    demo.add_argument("--refine-second-pass", type=_nonnegative_float, default=refine.second_pass_seconds,
                      metavar="S", help="then render again, at this cap a render, the shots the first pass left"
                      f" above the target noise (default {refine.second_pass_seconds:g} s; 0: no second pass)")  # fmt: skip
    demo.add_argument("--host", default="127.0.0.1",
                      help="the gallery's address (default 127.0.0.1: this machine only)")  # fmt: skip
    demo.add_argument("--port", type=_port, default=8000, help="the gallery's port (default 8000)")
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
    calibrate.add_argument("--solve-pose", action="store_true",
                           help="only estimate the camera pose from the chart (OpenCV solvePnP) and print the"
                                " [camera] lines that would fix the manifest; stores nothing")  # fmt: skip
    calibrate.add_argument("--json", action="store_true", help="print one JSON object instead of the report")
    calibrate.set_defaults(handler=cmd_calibrate)


def _add_render(commands, common: list) -> None:
    render = commands.add_parser("render", parents=[*common, _parallel_options(), _cluster_options(),
                                                    _render_options("fiber", RenderSettings().quality_name)],
                                 help="render every sample shot's configuration")  # fmt: skip
    render.add_argument("session", metavar="SESSION", help="the session's name (as ingested)")
    size = render.add_mutually_exclusive_group()
    size.add_argument("--resolution", type=_resolution, default=None, metavar="WxH",
                      help="a quick look at W x H pixels, the photograph's aspect ratio (default: the photograph's"
                      " size); catalogued with its size, so it never passes for a full render")  # fmt: skip
    size.add_argument("--max-width", type=_positive_int, default=None, metavar="N",
                      help="a quick look at most N pixels wide, the photograph's aspect ratio kept")  # fmt: skip
    render.add_argument("-o", "--output", type=Path, default=None, metavar="DIR",
                        help="also write each render to DIR/SHOT_MODEL.exr (shot, model, quality, spp, seed and"
                        " parameters in its header)")  # fmt: skip
    render.add_argument("--only-noisier-than", type=_positive_float, default=None, metavar="NOISE",
                        help="render only the shots whose newest render (this model, size and parameters) has a"
                        " noise per value above NOISE; the others stay as they are (a second, longer"
                        " --target-noise pass over the renders its time cap left above the target)")  # fmt: skip
    render.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    render.set_defaults(handler=cmd_render)


def _add_fit(commands, common: list) -> None:
    from fit.parameters import PARAMETERISATIONS
    from fit.target_loss import LOSSES

    default = FitSettings()
    fit = commands.add_parser("fit", parents=common,
                              help="fit a material's fiber parameters to its fit shots; evaluate on held-out shots")  # fmt: skip
    fit.add_argument("session", metavar="SESSION", help="the session's name (as ingested)")
    fit.add_argument("--material", required=True, help="the material to fit (a [materials.NAME] of the manifest)")
    fit.add_argument("--model", choices=(*MODEL_NAMES, "all"), default="all",
                     help="the appearance model to fit, or all three, each its own fit (default all)")  # fmt: skip
    fit.add_argument("--iterations", type=_positive_int, default=default.iterations,
                     help=f"optimisation steps (default {default.iterations})")  # fmt: skip
    fit.add_argument("--learning-rate", type=float, default=default.learning_rate,
                     help=f"Adam's step in rescaled units, for every parameter (default {default.learning_rate})")  # fmt: skip
    fit.add_argument("--parameterisation", choices=PARAMETERISATIONS, default=default.parameterisation,
                     help="optimise r_p(value) (the rescaling of Khungurn et al. 2015, supplementary Section 3) or the raw values "
                     f"(default {default.parameterisation})")  # fmt: skip
    fit.add_argument("--quality", choices=tuple(QUALITIES), default=default.preset.name,
                     help="the preset of the evaluation renders (the fit's result at every shot): their spp (the presets"
                     f" differ in nothing else; default {default.preset.name})")  # fmt: skip
    fit.add_argument("--spp", type=_positive_int, default=default.spp,
                     help=f"samples per pixel of each fit step (default {default.spp})")  # fmt: skip
    fit.add_argument("--max-width", type=_positive_int, default=default.max_width,
                     help=f"fit on photographs box-averaged to at most this width (default {default.max_width})")  # fmt: skip
    fit.add_argument("--targets-per-step", type=_positive_int, default=None, metavar="N",
                     help="render N of the fit shots at each step but the first and last, in turn (stochastic steps: "
                     "faster, noisier; default all)")  # fmt: skip
    fit.add_argument("--loss-every", type=_positive_int, default=default.loss_every, metavar="N",
                     help="measure the loss at every N'th step, the first and the last always (each measurement one "
                     "more render of the step's shots, which the steps do not use: the fit is the same; default "
                     f"{default.loss_every}, every step)")  # fmt: skip
    fit.add_argument("--seed", type=int, default=default.seed, help=f"Monte Carlo seed (default {default.seed})")
    fit.add_argument("--loss", choices=LOSSES, default=default.loss,
                     help="the objective: yarn-scale (both images low-passed at one yarn period, what a procedural "
                     "fabric can match) or pixel (per-pixel, for fibers that lie where the photograph's do: traced "
                     f"geometry, a CT scan) (default {default.loss})")  # fmt: skip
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
    serve_command.add_argument("--port", type=_port, default=8000,
                               help="port (default 8000; 0: any free one, printed); one in use: exit 3")  # fmt: skip
    serve_command.set_defaults(handler=cmd_serve)
    check = commands.add_parser("check", parents=common, help="verify the workspace's catalogue against its store")
    check.add_argument("--rehash", action="store_true", help="also re-hash every object (slow)")
    check.add_argument("--json", action="store_true")
    check.set_defaults(handler=cmd_check)


def build_parser() -> argparse.ArgumentParser:
    """The command line: one sub-parser per command, each stage's defaults read from its settings object."""
    parser = _Parser(prog="swatchlab", description=USER_HELP, epilog=USER_EPILOG,
                     formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    parser.add_argument("--version", action="version", version=f"swatchlab {_installed_version()}")
    # Before the command as well as after it; its own dest, since a command's default (None) would
    # overwrite a value given before the command (`main` joins the two).
    parser.add_argument("--workspace", dest="workspace_before_command", type=Path, default=None, metavar="DIR",
                        help="the workspace folder (also accepted after the command)")  # fmt: skip
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    common = [_workspace_options()]
    for add in (_add_ingest, _add_demo, _add_calibrate, _add_render, _add_fit, _add_compare, _add_serve_and_check,
                _add_intrinsics):
        add(commands, common)
    return parser


def _installed_version() -> str:
    """This swatchlab's version, from the installed package's metadata (the source's when not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("swatchlab")
    except PackageNotFoundError:
        from swatchlab import __version__

        return __version__


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    before = args.workspace_before_command
    if before is not None:
        if args.workspace is not None and args.workspace != before:
            parser.error(f"--workspace given twice, as {before} and {args.workspace}: name one")
        args.workspace = before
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
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_SOME_FAILED
