"""The `swatchlab` command: parses arguments, calls the stage libraries, prints results."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

from tqdm import tqdm

from catalog import Workspace, default_workspace_path
from catalog.exr_io import COMPRESSIONS

EXIT_OK, EXIT_SOME_FAILED, EXIT_INVALID = 0, 1, 2


def _table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(str(row[i])) for row in [header, *rows]) for i in range(len(header))]
    lines = [
        "  ".join(str(cell).ljust(width) for cell, width in zip(row, widths, strict=True)).rstrip()
        for row in [header, *rows]
    ]
    lines.insert(1, "  ".join("-" * width for width in widths))
    return "\n".join(lines)


def _open_workspace(args) -> Workspace:
    return Workspace(args.workspace if args.workspace is not None else default_workspace_path())


def _print_ingest(report) -> None:
    rows = []
    for outcome in report.shots:
        note = outcome.error or ""
        if outcome.changed:
            note = "file changed since the last ingest: new image version"
        if outcome.dark:
            note = (note + "; " if note else "") + f"dark {outcome.dark} subtracted"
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


def _ingest_stage(session_dir: Path, workspace: Workspace, args):
    """(exit status, the session's name or None, the JSON report or None); prints the table unless --json."""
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
        report = ingest_session(
            session,
            workspace,
            demosaic=args.demosaic,
            jobs=args.jobs,
            compression=args.compression,
            on_progress=lambda outcome: bar.update(1),
        )
    if not args.json:
        _print_ingest(report)
    for outcome in report.shots:
        if outcome.status == "failed":
            print(f"ingest: {outcome.file}: {outcome.error}", file=sys.stderr)
    return (EXIT_SOME_FAILED if report.failed else EXIT_OK), session.name, report.to_dict()


def _render_stage(workspace: Workspace, session: str, args):
    """(exit status, the JSON report or None); prints the table unless --json."""
    from render_backend.mitsuba_setup import RenderSetupError
    from render_backend.models.registry import MODELS
    from swatchlab.executors import executor_for
    from swatchlab.sessions.rendering import RenderJobError, outcomes_to_dict, render_session

    models = list(MODELS) if args.model == "all" else [args.model]
    total = len(models) * sum(row["role"] == "sample" for row in workspace.images_of_session(session))
    outcomes, skipped = [], []

    def skip(file: str, why: str) -> None:
        skipped.append({"file": file, "why": why})
        bar.update(1)

    try:
        executor = executor_for(args.jobs, args.scheduler)
    except (RuntimeError, ValueError) as error:
        print(f"render: {error}", file=sys.stderr)
        return EXIT_SOME_FAILED, None
    try:
        with tqdm(total=total, unit="render", desc=f"render {args.model}", file=sys.stderr, disable=None) as bar:
            for model in models:
                outcomes += render_session(
                    workspace, session, model=model, quality=args.quality, spp=args.spp, seed=args.seed,
                    target_noise=args.target_noise, max_spp=args.max_spp, max_seconds=args.max_seconds,
                    executor=executor, retries=args.retries, on_progress=lambda outcome: bar.update(1),
                    on_skip=skip,
                )  # fmt: skip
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
    if not args.json:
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


def _calibrate_stage(workspace: Workspace, session: str, args):
    """(exit status, the JSON report or None); prints the report unless --json. Nothing is stored on failure."""
    from calib import CalibrationError, ChartNotFound
    from render_backend.mitsuba_setup import RenderSetupError
    from swatchlab.sessions.calibration import CalibrateJobError, calibrate_session

    try:
        report = calibrate_session(workspace, session, shot=args.shot, spp=args.calibration_spp,
                                   report_png=args.report)  # fmt: skip
    except (CalibrateJobError, ChartNotFound, CalibrationError, RenderSetupError) as error:
        print(f"calibrate: {error}; nothing was stored", file=sys.stderr)
        return EXIT_SOME_FAILED, None
    if not args.json:
        rows = [
            [str(p["index"]), p["name"], "" if p["delta_e"] is None else f"{p['delta_e']:.2f}",
             "" if p["delta_e_before"] is None else f"{p['delta_e_before']:.2f}", p["reason"] or ""]
            for p in report["patches"]
        ]  # fmt: skip
        print(_table(rows, ["#", "patch", "ΔE00", "before", "excluded because"]))
        stats = report["delta_e"]
        print(f"\n{report['shot']}: ΔE00 mean {stats['mean']:.2f}, median {stats['median']:.2f}, p90 {stats['p90']:.2f},"
              f" max {stats['max']:.2f} (before: mean {report['delta_e_before']['mean']:.2f}): {report['verdict']}")  # fmt: skip
        print(f"white residual {report['white_residual']:.2e}; matrix (render = M @ camera):")
        for matrix_row in report["matrix"]:
            print("  " + "  ".join(f"{v: .5f}" for v in matrix_row))
        if report["anchor_warning"]:
            print(f"warning: {report['anchor_warning']}", file=sys.stderr)
        if report.get("report_png"):
            print(f"report: {report['report_png']}")
    return EXIT_OK, report


def _fit_stage(workspace: Workspace, session: str, args):
    """(exit status, the JSON report or None); a progress bar with the loss, then the fit's table."""
    from render_backend.mitsuba_setup import RenderSetupError
    from swatchlab.sessions.fitting import FitJobError, fit_material

    with tqdm(total=args.iterations, unit="step", desc=f"fit {args.material}", file=sys.stderr, disable=None) as bar:

        def on_step(step):
            bar.set_postfix(loss=f"{step.loss:.4g}")
            bar.update(1)

        def on_evaluation(shot):
            bar.write(f"evaluated {shot['file']} ({shot['split']}): loss {shot['loss']:.4g}", file=sys.stderr)

        try:
            report = fit_material(workspace, session, args.material, iterations=args.iterations,
                                  learning_rate=args.learning_rate, parameterisation=args.parameterisation,
                                  quality=args.quality, spp=args.spp, max_width=args.max_width, seed=args.seed,
                                  uncalibrated=args.uncalibrated, on_step=on_step,
                                  on_evaluation=on_evaluation)  # fmt: skip
        except (FitJobError, RenderSetupError, ValueError) as error:
            print(f"fit: {error}; nothing was stored", file=sys.stderr)
            return EXIT_SOME_FAILED, None
    if not args.json:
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
        print(f"\nfit {report['fit_id']} of {args.material}: final loss {report['loss']:.4g} after "
              f"{report['iterations']} steps ({report['seconds']:.1f} s); mean loss fit {shown['fit']}, "
              f"held-out {shown['holdout']}")  # fmt: skip
        print(f"plot: {report['plot']}")
    return EXIT_OK, report


def _compare_stage(workspace: Workspace, session: str, args):
    """(exit status, the JSON report or None); prints per-shot and aggregate tables unless --json."""
    from compare import MetricInputError
    from swatchlab.executors import executor_for
    from swatchlab.sessions.comparison import CompareJobError, compare_session

    total = len(workspace.latest_renders(session))
    try:
        executor = executor_for(args.jobs, args.scheduler)
    except (RuntimeError, ValueError) as error:
        print(f"compare: {error}", file=sys.stderr)
        return EXIT_SOME_FAILED, None
    try:
        with tqdm(total=total, unit="render", desc="compare", file=sys.stderr, disable=None) as bar:
            report = compare_session(workspace, session, align=args.align, uncalibrated=args.uncalibrated,
                                     executor=executor, retries=args.retries,
                                     on_progress=lambda result: bar.update(1))  # fmt: skip
    except (CompareJobError, MetricInputError) as error:
        print(f"compare: {error}", file=sys.stderr)
        return EXIT_SOME_FAILED, None
    finally:
        executor.close()
    failed = [r for r in report["comparisons"] if r["status"] == "failed"]
    for r in failed:
        print(f"compare: {r['file']} ({r['model']}) failed: {r['error']}", file=sys.stderr)
    if not args.json:

        def number(value, digits=4):
            return "" if value is None else f"{value:.{digits}g}"

        rows = [[r["file"], r["model"], r["split"], r["status"], number(r["rmse"]), number(r["relative_mse"]),
                 number(r["ssim"]), number(r["flip"]), number(r["delta_e"], 3)] for r in report["comparisons"]]  # fmt: skip
        print(_table(rows, ["shot", "model", "split", "status", "rmse", "rel. mse", "ssim", "flip", "ΔE00"]))
        print()
        rows = [[a["material"], a["model"], a["split"], str(a["shots"]), number(a["rmse"]), number(a["relative_mse"]),
                 number(a["ssim"]), number(a["flip"]), number(a["delta_e"], 3)] for a in report["aggregates"]]  # fmt: skip
        print(_table(rows, ["material", "model", "split", "shots", "rmse", "rel. mse", "ssim", "flip", "ΔE00"]))
    return (EXIT_SOME_FAILED if failed else EXIT_OK), {**report, "executor": executor.name}


def _one_stage(args, stage) -> int:
    """Run one stage on the workspace; with --json, print its report alone on stdout."""
    with _open_workspace(args) as workspace:
        status, report = stage(workspace)
    if args.json and report is not None:
        print(json.dumps(report, indent=2))
    return status


def cmd_calibrate(args) -> int:
    return _one_stage(args, lambda workspace: _calibrate_stage(workspace, args.session, args))


def cmd_ingest(args) -> int:
    def stage(workspace):
        status, _, report = _ingest_stage(Path(args.session_dir), workspace, args)
        return status, report

    return _one_stage(args, stage)


def cmd_render(args) -> int:
    return _one_stage(args, lambda workspace: _render_stage(workspace, args.session, args))


def cmd_fit(args) -> int:
    return _one_stage(args, lambda workspace: _fit_stage(workspace, args.session, args))


def cmd_compare(args) -> int:
    return _one_stage(args, lambda workspace: _compare_stage(workspace, args.session, args))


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


def cmd_demo(args) -> int:
    """The whole pipeline on the built-in session; each stage says how long it took."""
    from swatchlab.demo.session import write_demo_session

    stages: dict[str, dict | None] = {}
    where = sys.stderr if args.json else sys.stdout  # with --json, stdout carries the report alone
    with _open_workspace(args) as workspace:
        if args.report is None:
            args.report = workspace.root / "demo-calibration.png"
        started = time.perf_counter()
        session_dir = write_demo_session(workspace.root / "demo", truth_spp=args.truth_spp)
        print(f"[demo] session written to {session_dir} ({time.perf_counter() - started:.1f} s)", file=where)
        started = time.perf_counter()
        status, session, stages["ingest"] = _ingest_stage(session_dir, workspace, args)
        print(f"[demo] ingest: {time.perf_counter() - started:.1f} s", file=where)
        if status == EXIT_OK:
            started = time.perf_counter()
            status, stages["calibrate"] = _calibrate_stage(workspace, session, args)
            print(f"[demo] calibrate: {time.perf_counter() - started:.1f} s", file=where)
        if status == EXIT_OK and args.fit_material != "none":
            started = time.perf_counter()
            # the fit command's own parser, so its defaults are the fit's; the demo asks for a small fit
            fit_args = build_parser().parse_args(["fit", session, "--material", args.fit_material, "--iterations",
                                                  str(args.fit_iterations), "--quality", args.quality, "--spp", "8",
                                                  "--max-width", "48", "--seed", str(args.seed)]
                                                 + (["--json"] if args.json else []))  # fmt: skip
            status, stages["fit"] = _fit_stage(workspace, session, fit_args)
            print(f"[demo] fit {args.fit_material} ({args.fit_iterations} steps): {time.perf_counter() - started:.1f} s",
                  file=where)  # fmt: skip
        if status == EXIT_OK:
            started = time.perf_counter()
            status, stages["render"] = _render_stage(workspace, session, args)
            print(f"[demo] render {args.model} at {args.quality}: {time.perf_counter() - started:.1f} s", file=where)
        if status == EXIT_OK:
            started = time.perf_counter()
            status, stages["compare"] = _compare_stage(workspace, session, args)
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


def cmd_check(args) -> int:
    with _open_workspace(args) as workspace:
        report = workspace.verify(rehash=args.rehash)
    if args.json:
        print(json.dumps({**report.__dict__, "ok": report.ok}, indent=2))
    else:
        print(f"{report.objects_checked} objects checked")
        for label in ("missing", "orphaned", "corrupt", "temporaries"):
            for item in getattr(report, label):
                print(f"{label}: {item}")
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


def build_parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--workspace",
        type=Path,
        default=None,
        help="workspace folder (default: $SWATCHLAB_WORKSPACE, else ./swatchlab-workspace)",
    )
    parallel = argparse.ArgumentParser(add_help=False)
    parallel.add_argument("--jobs", type=_positive_int, default=1, metavar="N",
                          help="work on N at once: ingest decodes N shots in threads, render runs N worker "
                          "processes (default 1)")  # fmt: skip
    cluster = argparse.ArgumentParser(add_help=False)
    cluster.add_argument("--scheduler", default=None, metavar="tcp://HOST:8786",
                         help="run the jobs on a Dask cluster (see README: dask scheduler / dask worker)")  # fmt: skip
    cluster.add_argument("--retries", type=_nonnegative_int, default=2,
                         help="attempts after a job's first failure or its worker's death (default 2)")  # fmt: skip
    ingest_options = argparse.ArgumentParser(add_help=False)
    ingest_options.add_argument(
        "--demosaic",
        choices=("half", "full"),
        default="full",
        help="half: 2x2 binning, quarter resolution, no interpolation; full: LibRaw AHD (default)",
    )
    ingest_options.add_argument(
        "--compression", choices=tuple(COMPRESSIONS), default="none", help="EXR compression of stored images"
    )
    ingest_options.add_argument("--json", action="store_true", help="print one JSON object instead of a table")

    from render_backend.models.registry import MODELS

    def render_options(model: str, quality: str) -> argparse.ArgumentParser:
        """A fresh parent parser per command: argparse parents share their actions, so one command's
        set_defaults would change another's defaults."""
        options = argparse.ArgumentParser(add_help=False)
        options.add_argument("--model", choices=(*MODELS, "all"), default=model,
                             help=f"the appearance model (default {model}): "
                             + "; ".join(m.description for m in MODELS.values()) + "; all: every one")  # fmt: skip
        options.add_argument("--quality", choices=("preview", "standard", "final"), default=quality,
                             help=f"spp, path depth, fiber density, voxel size (default {quality})")  # fmt: skip
        options.add_argument("--spp", type=_positive_int, default=None, help="samples per pixel (overrides --quality)")
        options.add_argument("--seed", type=int, default=0, help="Monte Carlo seed (renders are deterministic)")
        options.add_argument("--target-noise", type=_positive_float, default=None, metavar="NOISE",
                             help="render in rounds until the sample region's relative RMS noise is at most NOISE "
                             "(e.g. 0.02; --spp is then the first round's)")  # fmt: skip
        options.add_argument("--max-spp", type=_positive_int, default=None,
                             help="with --target-noise: stop at this many spp (default 4096)")  # fmt: skip
        options.add_argument("--max-seconds", type=_positive_float, default=None,
                             help="with --target-noise: stop a render after this long")  # fmt: skip
        return options

    parser = argparse.ArgumentParser(prog="swatchlab", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    ingest = commands.add_parser(
        "ingest",
        parents=[common, parallel, ingest_options],
        help="decode a capture session's raw files into the workspace",
    )
    ingest.add_argument("session_dir", metavar="SESSION_DIR", help="folder with session.toml and the raw files")
    ingest.set_defaults(handler=cmd_ingest)
    demo = commands.add_parser(
        "demo",
        parents=[common, parallel, cluster, ingest_options, render_options("all", "preview")],
        help="write the built-in demo session and run the pipeline on it",
    )
    demo.set_defaults(handler=cmd_demo, shot=None, calibration_spp=32, align=False, uncalibrated=False)
    demo.add_argument("--no-serve", action="store_true", help="stop after the pipeline instead of serving the gallery")
    demo.add_argument("--truth-spp", type=_positive_int, default=32,
                      help="samples per pixel of the truth model's sample photographs (default 32)")  # fmt: skip
    demo.add_argument("--fit-material", choices=("cotton", "silk", "none"), default="cotton",
                      help="the material the demo fits before rendering (default cotton; none: no fit)")  # fmt: skip
    demo.add_argument("--fit-iterations", type=_positive_int, default=20, help="the demo fit's steps (default 20)")
    demo.add_argument(
        "--host", default="127.0.0.1", help="the gallery's address (default 127.0.0.1: this machine only)"
    )
    demo.add_argument("--port", type=int, default=8000, help="the gallery's port (default 8000)")
    demo.add_argument(
        "--report", type=Path, default=None, help="calibration report PNG (default: WORKSPACE/demo-calibration.png)"
    )
    calibrate = commands.add_parser(
        "calibrate", parents=[common], help="solve the colour matrix of a session's chart shot, with a ΔE report"
    )
    calibrate.add_argument("session", metavar="SESSION", help="the session's name (as ingested)")
    calibrate.add_argument("--shot", default=None, help="the chart shot's file (default: the session's first)")
    calibrate.add_argument("--report", type=Path, default=None, help="write the report as a PNG here")
    calibrate.add_argument("--spp", dest="calibration_spp", type=_positive_int, default=64,
                           help="samples per pixel of the rendered reference chart")  # fmt: skip
    calibrate.add_argument("--json", action="store_true", help="print one JSON object instead of the report")
    calibrate.set_defaults(handler=cmd_calibrate)
    render = commands.add_parser(
        "render",
        parents=[common, parallel, cluster, render_options("fiber", "standard")],
        help="render every sample shot's configuration",
    )
    render.add_argument("session", metavar="SESSION", help="the session's name (as ingested)")
    render.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    render.set_defaults(handler=cmd_render)
    fit = commands.add_parser(
        "fit", parents=[common], help="fit a material's fiber parameters to its fit shots; evaluate on held-out shots"
    )
    fit.add_argument("session", metavar="SESSION", help="the session's name (as ingested)")
    fit.add_argument("--material", required=True, help="the material to fit (a [materials.NAME] of the manifest)")
    fit.add_argument("--iterations", type=_positive_int, default=40, help="optimisation steps (default 40)")
    fit.add_argument("--learning-rate", type=float, default=0.05,
                     help="Adam's step in rescaled units, for every parameter (default 0.05)")  # fmt: skip
    fit.add_argument("--parameterisation", choices=("rescaled", "raw"), default="rescaled",
                     help="optimise r_p(value) (the seed's rescaling, default) or the raw values")  # fmt: skip
    fit.add_argument("--quality", choices=("preview", "standard", "final"), default="preview",
                     help="path depth and fiber density of the fit's and the evaluation's renders")  # fmt: skip
    fit.add_argument("--spp", type=_positive_int, default=16, help="samples per pixel of each fit step (default 16)")
    fit.add_argument("--max-width", type=_positive_int, default=64,
                     help="fit on photographs box-averaged to at most this width (default 64)")  # fmt: skip
    fit.add_argument("--seed", type=int, default=0, help="Monte Carlo seed")
    fit.add_argument("--uncalibrated", action="store_true",
                     help="use the photographs without a colour matrix (already in render RGB)")  # fmt: skip
    fit.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    fit.set_defaults(handler=cmd_fit)
    compare = commands.add_parser(
        "compare",
        parents=[common, parallel, cluster],
        help="metrics and error images of every newest render against its photograph",
    )
    compare.add_argument("session", metavar="SESSION", help="the session's name (as ingested)")
    compare.add_argument("--align", action="store_true",
                         help="shift each render onto its photograph by phase correlation first (shift recorded)")  # fmt: skip
    compare.add_argument("--uncalibrated", action="store_true",
                         help="use the photographs without a colour matrix (already in render RGB)")  # fmt: skip
    compare.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    compare.set_defaults(handler=cmd_compare)
    serve_command = commands.add_parser("serve", parents=[common], help="serve the workspace's comparison gallery")
    serve_command.add_argument("--host", default="127.0.0.1",
                               help="address to bind (default 127.0.0.1: this machine only)")  # fmt: skip
    serve_command.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    serve_command.set_defaults(handler=cmd_serve)
    check = commands.add_parser("check", parents=[common], help="verify the workspace's catalogue against its store")
    check.add_argument("--rehash", action="store_true", help="also re-hash every object (slow)")
    check.add_argument("--json", action="store_true")
    check.set_defaults(handler=cmd_check)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except KeyboardInterrupt:
        print("interrupted: what was catalogued is whole; run the command again to finish", file=sys.stderr)
        return 130
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_SOME_FAILED
