"""The command line a user expects (issue 17, items 12-15): --version, a help for users, --workspace before or
after the command, `ingest session.toml`, --spp refused at parse time, a busy port in one line, no workspace
made by a command that only reads, nothing left by an invalid manifest, --jobs auto, quick-look renders
and named EXR files, the ingest table's exposure and dark-frame notes, shots counted as the file does, the
compare table's legend, a line on stderr within a second, and the README's table of exit statuses."""

from __future__ import annotations

import importlib.metadata
import json
import os
import re
import socket
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import OpenEXR
import pytest
from conftest import SessionFolder, base_manifest, run_cli, sample_shot, to_toml

from catalog import Workspace
from configuration.vocabulary import METRICS
from ingest import ManifestError, parse_session
from ingest.dng_writer import DngExposure
from swatchlab import cli
from swatchlab.sessions.export import ATTRIBUTE_PREFIX, export_names
from swatchlab.sessions.rendering import RenderJobError, render_size

README = Path(__file__).resolve().parents[1] / "README.md"


def _session(root: Path, *, dark: DngExposure | None = None) -> Path:
    """A session of two sample shots (ISO 100 at 1/100 s f/8, ISO 200 at 1/50 s f/5.6), with a dark frame
    at `dark` when given."""
    root.mkdir(parents=True)
    folder = SessionFolder(root=root, manifest=base_manifest())
    folder.add_dng("a.dng")
    folder.add_dng("b.dng", exposure=DngExposure(200, 0.02, 5.6))
    if dark is not None:
        folder.add_dng("dark.dng", np.zeros((64, 96, 3)), dark, shot={"file": "dark.dng", "role": "dark"})
    return folder.write()


@pytest.fixture(scope="module")
def ingested(tmp_path_factory) -> Path:
    """A workspace holding the two-shot session, ingested (half demosaic: 48 x 32 photographs)."""
    base = tmp_path_factory.mktemp("cli")
    session = _session(base / "session")
    workspace = base / "workspace"
    assert cli.main(["ingest", str(session), "--workspace", str(workspace), "--demosaic", "half", "--jobs", "1"]) == 0
    return workspace


# Item 12 ------------------------------------------------------------------------------------------------


def test_version_is_the_installed_packages():
    result = run_cli("--version")
    assert result.returncode == 0
    assert result.stdout.strip() == f"swatchlab {importlib.metadata.version('swatchlab')}"


def test_top_level_help_is_written_for_users():
    text = cli.build_parser().format_help()
    order = [text.index(f"\n  swatchlab {command} ") for command in ("ingest", "calibrate", "fit", "render", "compare",
                                                                 "serve")]  # fmt: skip
    assert order == sorted(order), "the usual order of commands"
    assert "workspace" in text and "$SWATCHLAB_WORKSPACE" in text and "./swatchlab-workspace" in text
    for status in ("0", "1", "2", "3", "130"):
        assert re.search(rf"\b{status}\b", text.split("exit status")[1]), status
    assert "parses arguments" not in text  # the module's docstring is for developers


def test_workspace_is_accepted_before_and_after_the_command(ingested, capsys):
    assert cli.main(["--workspace", str(ingested), "check"]) == 0
    assert cli.main(["check", "--workspace", str(ingested)]) == 0
    assert "workspace is consistent" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_:
        cli.main(["--workspace", str(ingested), "check", "--workspace", str(ingested / "other")])
    assert exit_.value.code == cli.EXIT_INVALID
    assert "--workspace given twice" in capsys.readouterr().err


def test_ingest_takes_the_session_toml_itself(tmp_path, capsys):
    session = _session(tmp_path / "session")
    workspace = tmp_path / "workspace"
    status = cli.main(["ingest", str(session / "session.toml"), "--workspace", str(workspace), "--demosaic", "half",
                       "--jobs", "1"])  # fmt: skip
    assert status == 0, capsys.readouterr().err
    with Workspace(workspace) as ws:
        assert {row.file for row in ws.images.of_session("test-session")} == {"a.dng", "b.dng"}
    (tmp_path / "notes.txt").write_text("x")
    assert cli.main(["ingest", str(tmp_path / "notes.txt"), "--workspace", str(workspace)]) == cli.EXIT_INVALID
    assert "not a session folder" in capsys.readouterr().err


@pytest.mark.parametrize("option", ["--spp", "--max-spp"])
def test_render_spp_below_two_is_refused_in_one_line_before_any_work(tmp_path, option):
    workspace = tmp_path / "workspace"
    result = run_cli("render", "demo", option, "1", "--workspace", str(workspace))
    assert result.returncode == cli.EXIT_INVALID
    assert result.stderr.count("\n") == 1 and "expected at least 2" in result.stderr, result.stderr
    assert not workspace.exists()


def test_serve_on_a_busy_port_says_so_in_one_line(ingested):
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        result = run_cli("serve", "--workspace", str(ingested), "--port", str(port))
    assert result.returncode == cli.EXIT_ADDRESS_IN_USE == 3
    assert result.stderr == f"serve: address 127.0.0.1 port {port} is in use; name another with --port\n"
    assert "gallery:" not in result.stdout


@pytest.mark.slow
def test_serve_listens_on_the_socket_it_bound(ingested):
    """The socket bound before the server starts is the one it serves on (--port 0: any free port, printed)."""
    import urllib.request

    process = subprocess.Popen([sys.executable, "-m", "swatchlab", "serve", "--workspace", str(ingested), "--port",
                                "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        url = re.match(r"gallery: (http://127\.0\.0\.1:\d+/) ", process.stdout.readline()).group(1)
        with urllib.request.urlopen(url + "api/sessions", timeout=60) as response:
            assert [s["name"] for s in json.load(response)["sessions"]] == ["test-session"]
    finally:
        process.terminate()
        process.wait(timeout=60)


@pytest.mark.parametrize("command", [["check"], ["serve"], ["compare", "s"], ["render", "s"], ["calibrate", "s"],
                                     ["fit", "s", "--material", "silk"]])  # fmt: skip
def test_a_command_that_needs_a_workspace_refuses_a_mistyped_one(tmp_path, command, capsys):
    wrong = tmp_path / "wrong"
    assert cli.main([*command, "--workspace", str(wrong)]) == cli.EXIT_SOME_FAILED
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and f"workspace {wrong} does not exist" in error, error
    assert not wrong.exists()
    wrong.mkdir()  # a folder, but no workspace in it: still refused, and nothing made there
    assert cli.main([*command, "--workspace", str(wrong)]) == cli.EXIT_SOME_FAILED
    assert "holds no catalogue (no catalog.sqlite)" in capsys.readouterr().err and list(wrong.iterdir()) == []


def test_an_invalid_manifest_leaves_nothing_behind(tmp_path):
    session = _session(tmp_path / "session")
    manifest = (session / "session.toml").read_text().replace('split = "fit"', 'split = "train"', 1)
    (session / "session.toml").write_text(manifest)
    workspace = tmp_path / "workspace"
    result = run_cli("ingest", str(session), "--workspace", str(workspace))
    assert result.returncode == cli.EXIT_INVALID and "nothing was written" in result.stderr
    assert not workspace.exists()


# Item 13 ------------------------------------------------------------------------------------------------


def test_jobs_default_to_the_usable_cores():
    cores = len(os.sched_getaffinity(0))
    parser = cli.build_parser()
    for command in (["ingest", "x"], ["render", "x"], ["compare", "x"], ["demo"]):
        for extra, workers in (([], cores), (["--jobs", "auto"], cores), (["--jobs", "3"], 3), (["--jobs", "1"], 1)):
            args = parser.parse_args([*command, *extra])
            assert cli.RunOn(jobs=args.jobs).workers == workers
            if command[0] in ("ingest", "demo"):
                assert cli._ingest_settings(args).jobs == workers
    for bad in ("0", "two"):
        with pytest.raises(SystemExit):
            parser.parse_args(["ingest", "x", "--jobs", bad])
    assert f"the usable cores, {cores} here" in " ".join(parser._subparsers._group_actions[0].choices["ingest"]
                                                          .format_help().split())  # fmt: skip


def test_a_quick_looks_size_keeps_the_photographs_aspect_ratio():
    photo = SimpleNamespace(file="a.dng", width=320, height=240)
    assert render_size(photo) == (320, 240)
    assert render_size(photo, max_width=80) == (80, 60)
    assert render_size(photo, max_width=1) == (1, 1)  # the smallest
    assert render_size(photo, max_width=400) == (320, 240)  # never larger than the photograph
    assert render_size(photo, resolution=(160, 120)) == (160, 120)
    assert render_size(photo, resolution=(161, 120)) == (161, 120)  # within a pixel
    with pytest.raises(RenderJobError, match=r"a.dng's photograph is 320x240.*try 100x75"):
        render_size(photo, resolution=(100, 100))
    with pytest.raises(SystemExit):
        cli.build_parser().parse_args(["render", "s", "--resolution", "100"])
    with pytest.raises(SystemExit):
        cli.build_parser().parse_args(["render", "s", "--resolution", "10x10", "--max-width", "8"])


def test_export_names_are_shot_and_model():
    outcomes = [SimpleNamespace(file=f, model=m) for f, m in [("a.dng", "fiber"), ("day 2/b.dng", "microflake"),
                                                             ("c.dng", "fiber"), ("c.nef", "fiber")]]  # fmt: skip
    assert list(export_names(outcomes).values()) == ["a_fiber.exr", "day 2_b_microflake.exr", "c.dng_fiber.exr",
                                                      "c.nef_fiber.exr"]  # fmt: skip


@pytest.mark.slow
def test_quick_look_render_is_catalogued_at_its_size_and_exported(ingested, tmp_path, capsys):
    out = tmp_path / "exr"
    arguments = ["render", "test-session", "--workspace", str(ingested), "--quality", "preview", "--spp", "2",
                 "--jobs", "1", "--max-width", "16", "-o", str(out), "--json"]  # fmt: skip
    assert cli.main(arguments) == 0
    report = json.loads(capsys.readouterr().out)
    assert sorted(p.name for p in out.iterdir()) == ["a_fiber.exr", "b_fiber.exr"]  # no temp file left
    assert report["exported"] == [str(out / "a_fiber.exr"), str(out / "b_fiber.exr")]
    with Workspace(ingested) as ws:
        rows = {r.file: r for r in ws.images.of_session("test-session")}
        for outcome in report["renders"]:
            render = ws.renders.get(outcome["render_id"])
            assert (render.width, render.height) == (16, 11) != (rows[outcome["file"]].width, rows[outcome["file"]].height)
            with OpenEXR.File(str(out / f"{outcome['file'][0]}_fiber.exr"), separate_channels=False) as handle:
                header = dict(handle.header())  # the file's own dict is emptied when it closes
                pixels = handle.channels()["RGB"].pixels.copy()
            np.testing.assert_array_equal(pixels, ws.objects.get(render.object_sha256)["RGB"])
            assert header[ATTRIBUTE_PREFIX + "shot"] == outcome["file"]
            assert header[ATTRIBUTE_PREFIX + "model"] == "fiber" and header[ATTRIBUTE_PREFIX + "quality"] == "preview"
            assert header[ATTRIBUTE_PREFIX + "spp"] == "2" and header[ATTRIBUTE_PREFIX + "seed"] == str(render.seed)
            assert json.loads(header[ATTRIBUTE_PREFIX + "parameters"]) == render.parameters
            assert header[ATTRIBUTE_PREFIX + "resolution"] == "16x11"
    # The full-size render is another job: it renders (not `unchanged`) and is catalogued at the photo's size
    # (the two shots share one configuration: the second reuses the first's render).
    assert cli.main([*arguments[:10], "--json"]) == 0
    full = json.loads(capsys.readouterr().out)["renders"]
    assert [(o["status"], o["width"], o["height"]) for o in full] == [("rendered", 48, 32), ("reused", 48, 32)]
    # A quick look again is the one made before, and never stands for the full render that compare uses.
    assert cli.main([*arguments[:12], "--json"]) == 0
    again = json.loads(capsys.readouterr().out)["renders"]
    assert [(o["status"], o["width"]) for o in again] == [("unchanged", 16), ("unchanged", 16)]
    with Workspace(ingested) as ws:
        listed = ws.renders.of_session("test-session")
        assert sorted(r.render.id for r in listed) == sorted(o["render_id"] for o in full)
    # A resolution of another aspect ratio: one line, nothing rendered.
    assert cli.main([*arguments[:10], "--resolution", "16x16"]) == cli.EXIT_SOME_FAILED
    assert "another aspect ratio; try 16x11" in capsys.readouterr().err


# Item 14 ------------------------------------------------------------------------------------------------


def test_ingest_table_shows_the_exposure_and_why_no_dark_was_subtracted(tmp_path, capsys):
    session = _session(tmp_path / "session", dark=DngExposure(100, 0.01, 8.0))
    assert cli.main(["ingest", str(session), "--workspace", str(tmp_path / "ws"), "--demosaic", "half",
                     "--jobs", "1"]) == 0  # fmt: skip
    table = capsys.readouterr().out
    header, _, *lines = table.splitlines()
    assert header.split()[:5] == ["file", "status", "ISO", "shutter", "aperture"]
    row = {line.split()[0]: line for line in lines if line.split() and line.split()[0].endswith(".dng")}
    assert re.search(r"a\.dng\s+ingested\s+100\s+1/100 s\s+f/8\s", row["a.dng"])
    assert "dark dark.dng subtracted" in row["a.dng"]
    assert re.search(r"b\.dng\s+ingested\s+200\s+1/50 s\s+f/5\.6\s", row["b.dng"])
    assert "no dark frame subtracted: no dark frame at ISO 200 and 1/50 s" in row["b.dng"]
    assert "dark.dng: ISO 100, 1/100 s" in row["b.dng"]
    alone = _session(tmp_path / "no-darks")
    assert cli.main(["ingest", str(alone), "--workspace", str(tmp_path / "ws2"), "--demosaic", "half", "--jobs", "1",
                     "--json"]) == 0  # fmt: skip
    shots = json.loads(capsys.readouterr().out)["shots"]
    assert [s["no_dark"] for s in shots] == ["the session has no dark frames"] * 2
    exposures = [value for s in shots for value in (s["iso"], s["exposure_s"], s["f_number"])]
    assert exposures == pytest.approx([100, 0.01, 8.0, 200, 0.02, 5.6], rel=1e-6)  # as the file holds them


def test_manifest_errors_count_shots_as_the_file_does(tmp_path):
    manifest = base_manifest(shots=[sample_shot("a.dng"), sample_shot("b.dng", split="train"), sample_shot("a.dng"),
                                    {"role": "sample", "material": "silk", "split": "fit"}])  # fmt: skip
    with pytest.raises(ManifestError) as error:
        parse_session(to_toml(manifest).encode(), tmp_path)
    text = str(error.value)
    assert "shot 2 (b.dng).split: expected one of fit, holdout" in text
    assert "shot 3 (a.dng).file: 'a.dng' is already shot 1" in text
    assert "shot 4.file: missing (required)" in text
    assert "shots[" not in text


def test_compare_table_says_what_each_metric_measures_and_which_way_is_better():
    legend = cli._metric_legend(METRICS.values()).splitlines()
    assert legend[0].split()[:3] == ["column", "better", "what"]
    for metric in METRICS.values():
        line = next(line for line in legend if line.startswith(metric.label + " "))
        assert ("lower" if metric.lower_is_better else "higher") in line.split(metric.label, 1)[1].split()[0]
        assert metric.meaning in line
    assert any(line.startswith("ssim") and " higher " in line for line in legend)


# Runs one command with stdout and stderr replaced: the first line written to either stops the process and
# reports how long after `main` was called it came (the interpreter's start and the command line's import,
# 0.2-0.3 s on an idle machine and seconds on a loaded one, are before it and the same for every command).
_FIRST_LINE_DRIVER = """
import os, sys, time
from swatchlab import cli
class FirstLine:
    def write(self, text):
        if text.strip():
            sys.__stderr__.write(f"{time.perf_counter() - started:.3f} {text.strip()}\\n")
            sys.__stderr__.flush()
            os._exit(0)
        return len(text)
    def flush(self):
        pass
    def isatty(self):
        return False
sys.stdout = sys.stderr = FirstLine()
started = time.perf_counter()
cli.main(sys.argv[1:])
"""


def _first_line(arguments: list[str]) -> tuple[float, str]:
    """(seconds from `main` to the first line the command prints, that line)."""
    result = subprocess.run([sys.executable, "-c", _FIRST_LINE_DRIVER, *arguments], capture_output=True, text=True,
                            timeout=300)  # fmt: skip
    seconds, _, line = result.stderr.strip().partition(" ")
    return float(seconds), line


@pytest.mark.slow
def test_every_long_command_says_what_it_does_within_a_second(tmp_path):
    session = _session(tmp_path / "session")
    workspace = tmp_path / "workspace"
    assert cli.main(["ingest", str(session), "--workspace", str(workspace), "--demosaic", "half", "--jobs", "1"]) == 0
    where = ["--workspace", str(workspace)]
    for arguments in (["ingest", str(session), "--demosaic", "full", *where], ["calibrate", "test-session", *where],
                      ["render", "test-session", *where], ["fit", "test-session", "--material", "silk", *where],
                      ["compare", "test-session", *where],
                      ["demo", "--workspace", str(tmp_path / "demo"), "--no-serve"]):  # fmt: skip
        seconds, line = _first_line(arguments)
        expected = "[demo] writing the demo session" if arguments[0] == "demo" else f"{arguments[0]} test-session"
        assert seconds < 1.0 and line.startswith(expected), (seconds, line)


# Item 15 and the exit statuses ---------------------------------------------------------------------------


def test_readme_documents_every_exit_status():
    statuses = {value for name, value in vars(cli).items() if name.startswith("EXIT_")}
    text = README.read_text()
    table = text[text.index("| exit status |"):].split("\n\n")[0]
    documented = {int(n) for n in re.findall(r"^\| `(\d+)` \|", table, flags=re.MULTILINE)}
    assert documented == statuses


def test_readme_says_no_existing_command_is_still_to_come():
    text = README.read_text().lower()
    assert "still to come" not in text and "not yet implemented" not in text
