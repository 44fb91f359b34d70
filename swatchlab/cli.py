"""The `swatchlab` command: parses arguments, calls the stage libraries, prints results."""

from __future__ import annotations

import argparse
import json
import os
import sys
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


def _print_ingest(report, as_json: bool) -> int:
    if as_json:
        print(json.dumps(report.to_dict(), indent=2))
    else:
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
        for outcome in report.shots:
            if outcome.status == "failed":
                print(f"ingest: {outcome.file}: {outcome.error}", file=sys.stderr)
    return EXIT_SOME_FAILED if report.failed else EXIT_OK


def _run_ingest(session_dir: Path, workspace: Workspace, args) -> int:
    from ingest import ManifestError, ingest_session, load_session

    try:
        session = load_session(session_dir)
    except ManifestError as error:
        print(f"ingest: invalid manifest, nothing was written ({len(error.problems)} problem(s)):", file=sys.stderr)
        print(str(error), file=sys.stderr)
        return EXIT_INVALID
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
    return _print_ingest(report, args.json)


def cmd_ingest(args) -> int:
    with _open_workspace(args) as workspace:
        return _run_ingest(Path(args.session_dir), workspace, args)


def cmd_demo(args) -> int:
    from swatchlab.demo_session import write_demo_session

    with _open_workspace(args) as workspace:
        session_dir = write_demo_session(workspace.root / "demo")
        print(f"demo session written to {session_dir}", file=sys.stderr)
        status = _run_ingest(session_dir, workspace, args)
        # With --json, stdout carries the report alone.
        where = sys.stderr if args.json else sys.stdout
        print(f"\nworkspace:  {workspace.root.resolve()}", file=where)
        print(f"catalogue:  {(workspace.root / 'catalog.sqlite').resolve()}", file=where)
        print(f"images:     {workspace.objects.root.resolve()}", file=where)
        print(f"session:    {session_dir.resolve()}", file=where)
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


def build_parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--workspace",
        type=Path,
        default=None,
        help="workspace folder (default: $SWATCHLAB_WORKSPACE, else ./swatchlab-workspace)",
    )
    ingest_options = argparse.ArgumentParser(add_help=False)
    ingest_options.add_argument("--jobs", type=_positive_int, default=1, help="decode this many shots at once")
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

    parser = argparse.ArgumentParser(prog="swatchlab", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    ingest = commands.add_parser(
        "ingest", parents=[common, ingest_options], help="decode a capture session's raw files into the workspace"
    )
    ingest.add_argument("session_dir", metavar="SESSION_DIR", help="folder with session.toml and the raw files")
    ingest.set_defaults(handler=cmd_ingest)
    demo = commands.add_parser(
        "demo", parents=[common, ingest_options], help="write the built-in demo session and run the pipeline on it"
    )
    demo.set_defaults(handler=cmd_demo)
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
