"""Fault campaign: SIGKILL every writing command at random moments, and run two of one stage at once; count
what that costs the workspace.

    python benchmarks/fault_campaign.py [--trials 14] [--concurrent 3] [--seed 0] [--keep DIR]

Each kill trial copies a workspace at the command's starting point (nothing, ingested, rendered), starts the
command as a user would (`python -m swatchlab ...`, in a process group of its own), SIGKILLs the command's
own process (only it: its workers must die with it) at a moment drawn uniformly over the command's measured
duration, then counts

- orphans: processes of its group still running 5 s after its death (then killed);
- `swatchlab check --rehash --json` on the killed workspace: integrity or foreign-key failures, and half
  files (a catalogued object missing, or one whose content no longer hashes to its name). Stale temporary
  files and unreferenced objects are what a kill is allowed to leave (the next writing command sweeps or
  references them): counted as "litter", not faults;
- the command re-run to completion: a failed re-run, then `check` again (now litter counts too: the re-run
  must have cleaned up), then the rows against a clean reference run: rows lost (a shot with no image, a
  render that is not the reference's bytes, a render with no comparison, no fit) and duplicated rows.

Concurrent trials start two commands of one stage and session together (ingest x2, render x2, compare x2);
in every other trial one of them is SIGKILLed at a random moment; the one that was not killed must succeed,
then both are re-run and the workspace checked as above. The commands are `ingest` (plain and `--jobs 2`)
of eight 1500 x 1000 DNGs, re-ingest (`--demosaic full` over a `half` ingest) and, on two 48 x 32 shots,
`render` (plain and `--jobs 2`, preview, 4 spp), `compare` and `fit` (1 step, uncalibrated).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from catalog import Workspace
from ingest.dng_writer import DngExposure, write_dng
from ingest.synthetic_capture import mosaic_from_linear

SESSION = "campaign"
ORPHAN_GRACE_S = 5.0
LIGHTS = ([0.2, 0.0, 0.4], [0.0, 0.25, 0.3], [-0.2, 0.1, 0.35], [0.1, -0.2, 0.45])


# -- the sessions ---------------------------------------------------------------------------------------------


def _gradient(height: int, width: int, peak: float) -> np.ndarray:
    y, x = np.mgrid[0:height, 0:width]
    return np.stack([0.1 + peak * x / width, 0.2 + 0.5 * peak * y / height, np.full((height, width), 0.3)], axis=-1)


def write_session(root: Path, *, shots: int, size: tuple[int, int], lights: bool) -> Path:
    """A capture session of `shots` cotton DNGs of `size` (height, width); with `lights`, each under its own
    light (render and fit need configurations that differ)."""
    root.mkdir(parents=True)
    lines = [f'name = "{SESSION}"', "[reference_exposure]\niso = 100\nexposure_s = 0.01\nf_number = 8.0",
             "[apparatus]\nsample_size_m = [0.05, 0.05]",
             "[camera]\nposition = [0.0, -0.3, 0.3]\ntarget = [0.0, 0.0, 0.0]\nup = [0.0, 0.0, 1.0]\nfov_deg = 20.0",
             '[light]\nposition = [0.2, 0.0, 0.4]\nspectrum = "D65"', '[materials.cotton]\npreset = "cotton"']  # fmt: skip
    rng = np.random.default_rng(0)
    for i in range(shots):
        scene = _gradient(*size, peak=0.2 + 0.05 * i)
        mosaic = mosaic_from_linear(scene, black_levels=(500, 510, 520, 530), white_level=16000, gain=12000.0,
                                    read_noise_dn=3.0, rng=rng)  # fmt: skip
        write_dng(root / f"s{i}.dng", mosaic, black_levels=(500, 510, 520, 530), white_level=16000,
                  exposure=DngExposure(100, 0.01, 8.0))  # fmt: skip
        split = "fit" if i % 2 == 0 else "holdout"
        shot = f'[[shots]]\nfile = "s{i}.dng"\nrole = "sample"\nmaterial = "cotton"\nsplit = "{split}"'
        if lights:
            shot += f"\n[shots.light]\nposition = {LIGHTS[i % len(LIGHTS)]}"
        lines.append(shot)
    (root / "session.toml").write_text("\n\n".join(lines) + "\n")
    return root


# -- the commands ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Command:
    """A writing command of the campaign: its arguments ("{session_dir}" filled in), the workspace it starts
    from, the catalogue table it writes, and its session (the big DNGs for ingest, the small ones else)."""

    name: str
    args: tuple[str, ...]
    start: str  # "empty", "big ingested", "ingested" or "rendered"
    table: str
    session: str = "small"
    twin: str | None = None  # the command whose clean run stands for this one's (same work, other executor)


COMMANDS = [
    Command(
        "ingest", ("ingest", "{session_dir}", "--demosaic", "half", "--jobs", "1", "--json"), "empty", "images", "big"
    ),
    Command(
        "ingest --jobs 2",
        ("ingest", "{session_dir}", "--demosaic", "half", "--jobs", "2", "--json"),
        "empty",
        "images",
        "big",
        "ingest",
    ),
    Command(
        "re-ingest",
        ("ingest", "{session_dir}", "--demosaic", "full", "--jobs", "2", "--json"),
        "big ingested",
        "images",
        "big",
    ),
    Command(
        "render",
        ("render", SESSION, "--model", "fiber", "--quality", "preview", "--spp", "4", "--jobs", "1", "--json"),
        "ingested",
        "renders",
    ),
    Command(
        "render --jobs 2",
        ("render", SESSION, "--model", "fiber", "--quality", "preview", "--spp", "4", "--jobs", "2", "--json"),
        "ingested",
        "renders",
        twin="render",
    ),
    Command("compare", ("compare", SESSION, "--uncalibrated", "--jobs", "1", "--json"), "rendered", "comparisons"),
    Command(
        "fit",
        (
            "fit",
            SESSION,
            "--material",
            "cotton",
            "--model",
            "fiber",
            "--iterations",
            "1",
            "--spp",
            "2",
            "--max-width",
            "16",
            "--uncalibrated",
            "--json",
        ),
        "ingested",
        "fits",
    ),
]
CONCURRENT = [COMMANDS[1], COMMANDS[3], COMMANDS[5]]  # ingest x2, render x2, compare x2
BY_NAME = {command.name: command for command in COMMANDS}
COST_ORDER = ["ingest", "ingest --jobs 2", "re-ingest", "compare", "render --jobs 2", "render", "fit"]
SMALL_INGEST = Command("ingest", ("ingest", "{session_dir}", "--demosaic", "half", "--jobs", "1"), "empty", "images")


def argv(command: Command, sessions: dict[str, Path], workspace: Path) -> list[str]:
    args = [a.replace("{session_dir}", str(sessions[command.session])) for a in command.args]
    return [sys.executable, "-m", "swatchlab", *args, "--workspace", str(workspace)]


def start(command: Command, sessions: dict[str, Path], workspace: Path) -> subprocess.Popen:
    return subprocess.Popen(argv(command, sessions, workspace), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)  # fmt: skip


def run_to_completion(command: Command, sessions: dict[str, Path], workspace: Path) -> tuple[bool, float, str]:
    """(succeeded, seconds, the last line of stderr when it failed)."""
    started = time.perf_counter()
    result = subprocess.run(argv(command, sessions, workspace), capture_output=True, text=True, timeout=900)
    tail = (result.stderr.strip().splitlines() or [""])[-1]
    return result.returncode == 0, time.perf_counter() - started, tail


# -- what a trial measures -------------------------------------------------------------------------------------


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, process group) from /proc, or None when the process is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = text[text.rindex(")") + 2 :].split()
    return fields[0], int(fields[2])


def living_in_group(group: int) -> list[int]:
    """Processes of group `group` still running (a zombie is dead, waiting to be reaped)."""
    return [int(e) for e in os.listdir("/proc") if e.isdigit() and (s := _stat(int(e))) and s[1] == group
            and s[0] != "Z"]  # fmt: skip


def kill_and_count_orphans(process: subprocess.Popen) -> int:
    """SIGKILL the command's own process; how many of its group still run ORPHAN_GRACE_S later (then killed)."""
    with contextlib.suppress(ProcessLookupError):
        os.kill(process.pid, signal.SIGKILL)
    process.wait()
    deadline = time.monotonic() + ORPHAN_GRACE_S
    while living_in_group(process.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    left = living_in_group(process.pid)
    for pid in left:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    return len(left)


def check(workspace: Path) -> dict:
    """`swatchlab check --rehash --json`, as a user runs it; {} when there is no workspace yet."""
    if not (workspace / "catalog.sqlite").exists():
        return {}
    result = subprocess.run([sys.executable, "-m", "swatchlab", "check", "--rehash", "--json", "--workspace",
                             str(workspace)], capture_output=True, text=True, timeout=300)  # fmt: skip
    try:
        return json.loads(result.stdout)
    except json.JSONDecodeError:  # check itself could not run: the catalogue is beyond reading
        return {"integrity": [result.stderr.strip() or f"check exited {result.returncode}"]}


def rows(workspace: Path, table: str) -> int:
    if not (workspace / "catalog.sqlite").exists():
        return 0
    with Workspace(workspace) as ws:
        return ws.database.one(f"SELECT COUNT(*) FROM {table}")[0]


def contents(workspace: Path) -> dict:
    """What the tests of the rows compare: images per (file, recipe), renders per file, comparisons per
    render, fits and their evaluations."""
    with Workspace(workspace) as ws:
        db = ws.database
        images = db.all("SELECT shots.file, images.recipe, images.object_sha256 FROM images"
                        " JOIN shots ON images.shot_id = shots.id")  # fmt: skip
        renders = db.all(
            "SELECT shots.file, renders.object_sha256 FROM renders JOIN shots ON renders.shot_id = shots.id"
        )
        compared = db.all("SELECT render_id FROM comparisons")
        fits = db.all("SELECT id FROM fits")
        return {
            "images": sorted((r[0], r[1], r[2]) for r in images),
            "renders": sorted((r[0], r[1]) for r in renders),
            "render_ids": sorted(r[0] for r in db.all("SELECT id FROM renders")),
            "compared": sorted(r[0] for r in compared),
            "fits": len(fits),
        }


def lost_and_duplicated(command: Command, found: dict, reference: dict) -> tuple[int, int]:
    """(rows lost, rows duplicated) of the command's table against the clean reference run."""
    if command.table == "images":
        want, got = set(reference["images"]), found["images"]
    elif command.table == "renders":
        want, got = set(reference["renders"]), found["renders"]
    elif command.table == "comparisons":
        want, got = set(found["render_ids"]), found["compared"]
    else:  # a fit is a new row each run, by design: a kill after its commit leaves two after the re-run
        return (0 if found["fits"] >= 1 else 1), 0
    return len(want - set(got)), len(got) - len(set(got)) + len(set(got) - want)


@dataclass
class Tally:
    trials: int = 0
    mid_work: int = 0
    integrity: int = 0
    half_files: int = 0
    lost: int = 0
    duplicated: int = 0
    orphans: int = 0
    rerun_failed: int = 0
    litter_left: int = 0
    notes: list[str] = field(default_factory=list)

    def summary(self) -> str:
        return (f"so far {self.trials} trials, {self.mid_work} mid-work, {self.integrity} integrity, {self.half_files}"
                f" half files, {self.lost} lost, {self.duplicated} duplicated, {self.orphans} orphans,"
                f" {self.rerun_failed} failed re-runs, {self.litter_left} litter left")  # fmt: skip

    def count_check(self, report: dict, *, after_rerun: bool) -> None:
        self.integrity += bool(report.get("integrity") or report.get("foreign_keys"))
        self.half_files += len(report.get("missing", [])) + len(report.get("corrupt", []))
        if after_rerun:
            self.litter_left += len(report.get("temporaries", [])) + len(report.get("orphaned", []))


def prepared(start_from: str, snapshots: dict[str, Path], target: Path) -> Path:
    if start_from != "empty":
        shutil.copytree(snapshots[start_from], target)
    return target


def finish_trial(tally: Tally, command: Command, sessions: dict[str, Path], workspace: Path, reference: dict) -> None:
    """Check the killed workspace, re-run the command to completion, check again and compare the rows."""
    tally.count_check(check(workspace), after_rerun=False)
    ok, _, tail = run_to_completion(command, sessions, workspace)
    if not ok:
        tally.rerun_failed += 1
        tally.notes.append(f"{command.name}: re-run failed: {tail}")
        return
    tally.count_check(check(workspace), after_rerun=True)
    lost, duplicated = lost_and_duplicated(command, contents(workspace), reference[command.name])
    tally.lost += lost
    tally.duplicated += duplicated


def kill_trial(tally: Tally, command: Command, sessions: dict[str, Path], workspace: Path, kill_at_s: float, expected_new: int,
               reference: dict) -> None:  # fmt: skip
    before = rows(workspace, command.table)
    process = start(command, sessions, workspace)
    time.sleep(kill_at_s)
    tally.orphans += kill_and_count_orphans(process)
    new = rows(workspace, command.table) - before
    tally.mid_work += 0 < new < expected_new
    finish_trial(tally, command, sessions, workspace, reference)


def concurrent_trial(tally: Tally, command: Command, sessions: dict[str, Path], workspace: Path, kill_at_s: float | None,
                     reference: dict) -> None:  # fmt: skip
    """Two at once; with `kill_at_s`, the first is SIGKILLed then and the second must still succeed."""
    first = subprocess.Popen(argv(command, sessions, workspace), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                             text=True, start_new_session=True)  # fmt: skip
    second = subprocess.Popen(argv(command, sessions, workspace), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              text=True, start_new_session=True)  # fmt: skip
    if kill_at_s is not None:
        time.sleep(kill_at_s)
        tally.orphans += kill_and_count_orphans(first)
    else:
        _, err = first.communicate(timeout=900)
        if first.returncode != 0:
            tally.rerun_failed += 1
            tally.notes.append(f"{command.name} x2: the first failed: {(err.strip().splitlines() or [''])[-1]}")
    _, err = second.communicate(timeout=900)
    if second.returncode != 0:
        tally.rerun_failed += 1
        tally.notes.append(f"{command.name} x2: the second failed: {(err.strip().splitlines() or [''])[-1]}")
    finish_trial(tally, command, sessions, workspace, reference)


# -- the campaign ---------------------------------------------------------------------------------------------


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=14, help="kill trials, spread over the commands (default 14)")
    parser.add_argument("--concurrent", type=int, default=3, help="two-at-once trials (default 3)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the kill moments and the order (default 0)")
    parser.add_argument("--keep", type=Path, help="keep the trial workspaces in this new folder")
    options = parser.parse_args()
    if options.trials < 0 or options.concurrent < 0:
        parser.error("--trials and --concurrent: expected whole numbers >= 0")
    rng = np.random.default_rng(options.seed)
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="fault-campaign-") as scratch:
        base = options.keep or Path(scratch)
        base.mkdir(parents=True, exist_ok=options.keep is None)
        sessions = {"big": write_session(base / "big-session", shots=8, size=(1000, 1500), lights=False),
                    "small": write_session(base / "small-session", shots=2, size=(64, 96), lights=True)}  # fmt: skip

        # Clean runs, each made when a trial first needs it: the starting points, and each command's duration
        # and rows (a `--jobs 2` twin's are its plain twin's: the same rows, by the executors' contract).
        snapshots = {"big ingested": base / "snap-big-ingested", "ingested": base / "snap-ingested",
                     "rendered": base / "snap-rendered"}  # fmt: skip
        durations, reference, expected_new = {}, {}, {}

        def clean_run(command: Command, workspace: Path) -> None:
            before = rows(workspace, command.table)
            ok, seconds, tail = run_to_completion(command, sessions, workspace)
            assert ok, f"the clean run of {command.name}: {tail}"
            durations[command.name], reference[command.name] = seconds, contents(workspace)
            expected_new[command.name] = rows(workspace, command.table) - before
            print(f"clean {command.name}: {seconds:.1f} s, {expected_new[command.name]} {command.table} rows",
                  flush=True)  # fmt: skip

        def ensure_start(start: str) -> None:
            if start == "empty" or snapshots[start].exists():
                return
            if start == "big ingested":
                ensure_clean("ingest")
            elif start == "ingested":
                ok, _, tail = run_to_completion(SMALL_INGEST, sessions, snapshots["ingested"])
                assert ok, f"setting up {snapshots['ingested']}: {tail}"
            else:
                ensure_clean("render")

        def ensure_clean(name: str) -> None:
            command = BY_NAME[name]
            if command.twin:
                ensure_clean(command.twin)
                for values in (durations, reference, expected_new):
                    values[name] = values[command.twin]
            elif name == "ingest" and name not in durations:
                clean_run(command, snapshots["big ingested"])
            elif name == "render" and name not in durations:
                ensure_start("ingested")
                shutil.copytree(snapshots["ingested"], snapshots["rendered"])
                clean_run(command, snapshots["rendered"])
            elif name not in durations:
                ensure_start(command.start)
                clean_run(command, prepared(command.start, snapshots, base / f"reference-{name.replace(' ', '')}"))

        # The plan: kill trials spread over the commands, two-at-once trials (every other one with a kill),
        # cheapest command first, so that a campaign cut short has covered the most commands.
        kill_trials = [(COMMANDS[i % len(COMMANDS)], "kill") for i in rng.permutation(options.trials)]
        together = [(CONCURRENT[i % len(CONCURRENT)], "two, one killed" if i % 2 else "two") for i in range(options.concurrent)]
        plan = sorted(kill_trials + together, key=lambda trial: (COST_ORDER.index(trial[0].name), trial[1] != "kill"))
        moments = rng.uniform(0.0, 1.0, len(plan))  # of each command's clean duration
        tallies: dict[str, Tally] = {}
        for number, ((command, kind), moment) in enumerate(zip(plan, moments, strict=True)):
            ensure_clean(command.name)
            ensure_start(command.start)
            workspace = prepared(command.start, snapshots, base / f"trial{number:03d}")
            kill_at_s = float(moment * durations[command.name])
            name = command.name if kind == "kill" else f"{command.name} x2" + (", one killed" if "killed" in kind else "")
            tally = tallies.setdefault(name, Tally())
            tally.trials += 1
            if kind == "kill":
                kill_trial(tally, command, sessions, workspace, kill_at_s, expected_new[command.name], reference)
            else:
                concurrent_trial(tally, command, sessions, workspace, kill_at_s if "killed" in kind else None, reference)
            print(f"trial {number + 1}/{len(plan)}: {name}" + (f", killed at {kill_at_s:.2f} s" if "kill" in kind else "")
                  + f"; {tally.summary()}", flush=True)  # fmt: skip
        print_table(tallies, time.perf_counter() - started, options)


def print_table(tallies: dict[str, Tally], seconds: float, options) -> None:
    header = ["command", "trials", "killed mid-work", "integrity failures", "half files", "rows lost",
              "rows duplicated", "orphan processes", "re-runs failed", "litter left"]  # fmt: skip
    lines = [header, ["---"] + ["---:"] * (len(header) - 1)]
    total = Tally()
    for name, tally in tallies.items():
        if not tally.trials:
            continue
        values = [tally.trials, tally.mid_work, tally.integrity, tally.half_files, tally.lost, tally.duplicated,
                  tally.orphans, tally.rerun_failed, tally.litter_left]  # fmt: skip
        lines.append([name, *map(str, values)])
        for key in ("trials", "mid_work", "integrity", "half_files", "lost", "duplicated", "orphans",
                    "rerun_failed", "litter_left"):  # fmt: skip
            setattr(total, key, getattr(total, key) + getattr(tally, key))
        total.notes += tally.notes
    lines.append(["**all**", *(str(getattr(total, key)) for key in ("trials", "mid_work", "integrity", "half_files",
                  "lost", "duplicated", "orphans", "rerun_failed", "litter_left"))])  # fmt: skip
    print(f"\nfault campaign: --trials {options.trials} --concurrent {options.concurrent} --seed {options.seed}, "
          f"{seconds / 60:.1f} min\n")  # fmt: skip
    for line in lines:
        print("| " + " | ".join(line) + " |")
    for note in total.notes:
        print(f"- {note}")


if __name__ == "__main__":
    main()
