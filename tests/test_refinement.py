"""The demo's background refinement (`swatchlab.refinement`): its commands, its status as the gallery reads it, its
stopping with the server, and a real refinement of a small session's renders."""

from __future__ import annotations

import shutil
import sys
import time

import pytest
from gallery_workspace import SESSION, SHOTS, gallery_workspace  # noqa: F401  (a fixture)

from catalog import Workspace
from catalog.refinement_status import read_status
from swatchlab import cli
from swatchlab.refinement import BackgroundRefinement, RefinementSettings, Step, refinement_steps, render_summary


def test_each_model_is_rendered_to_the_target_noise_then_compared_in_the_models_order(tmp_path):
    steps = refinement_steps(tmp_path, "demo", ("fiber", "microflake"), RefinementSettings(0.2, 30, None),
                             quality="preview", spp=None, seed=3, jobs="auto")  # fmt: skip
    assert [(s.model, s.kind) for s in steps] == [("fiber", "render"), ("fiber", "compare"),
                                                  ("microflake", "render"), ("microflake", "compare")]  # fmt: skip
    assert [s.label for s in steps] == ["fiber", "fiber", "microflake", "microflake"]
    render = steps[0].argv
    assert render[:3] == (sys.executable, "-m", "swatchlab") and render[3:7] == ("render", "demo", "--model", "fiber")
    assert render[-1] == "--json"
    options = dict(zip(render[7:-1:2], render[8:-1:2], strict=True))
    assert options["--target-noise"] == "0.2" and options["--max-seconds"] == "30" and options["--seed"] == "3"
    assert options["--quality"] == "preview" and options["--workspace"] == str(tmp_path) and "--spp" not in options
    assert steps[1].argv[3:5] == ("compare", "demo")
    (with_spp,) = refinement_steps(tmp_path, "demo", ("fiber",), RefinementSettings(), quality="final", spp=8, seed=0,
                                   jobs="1", scheduler="tcp://h:8786")[:1]  # fmt: skip
    assert " --spp 8 " in " ".join(with_spp.argv) + " " and "--scheduler tcp://h:8786" in " ".join(with_spp.argv)


def test_a_second_pass_renders_again_at_its_longer_cap_only_what_the_first_left_above_the_target(tmp_path):
    """After every model's first pass, each model's renders again at the second pass's cap, only those still
    above the target (`render --only-noisier-than`), each compared; labelled "M again" in the status."""
    steps = refinement_steps(tmp_path, "demo", ("fiber", "microflake"), RefinementSettings(0.2, 30, 120),
                             quality="preview", spp=16, seed=0, jobs="1")  # fmt: skip
    assert [(s.label, s.kind) for s in steps] == [
        ("fiber", "render"), ("fiber", "compare"), ("microflake", "render"), ("microflake", "compare"),
        ("fiber again", "render"), ("fiber again", "compare"), ("microflake again", "render"),
        ("microflake again", "compare")]  # fmt: skip
    first, again = " ".join(steps[0].argv), " ".join(steps[4].argv)
    assert "--max-seconds 30 " in first and "--only-noisier-than" not in first
    assert "--max-seconds 120 --only-noisier-than 0.2 " in again and "--model fiber " in again
    assert "--target-noise 0.2 " in again and "--spp 16 " in again and steps[5].argv[3:5] == ("compare", "demo")
    assert RefinementSettings().second_pass_seconds == 120
    with pytest.raises(ValueError, match="second pass 30 s: expected a longer cap than the first pass's 30 s"):
        RefinementSettings(0.2, 30, 30)


@pytest.mark.parametrize("field, value", [("target_noise", 0.0), ("max_seconds", -1.0), ("target_noise", float("nan")),
                                          ("second_pass_seconds", 0.0)])  # fmt: skip
def test_refinement_settings_refuse_what_no_render_could_do(field, value):
    with pytest.raises(ValueError, match=f"refinement {field.replace('_', ' ')}"):
        RefinementSettings(**{field: value})


def test_a_render_reports_summary_counts_what_stopped_above_the_target():
    report = {"renders": [{"noise": 0.18, "spp": 256, "target_noise": 0.2},
                          {"noise": 0.6, "spp": 2048, "target_noise": 0.2},
                          {"noise": 0.2, "spp": 512, "target_noise": 0.2}, {"status": "failed", "noise": None}]}  # fmt: skip
    assert render_summary(report) == {"renders": 3, "median_noise": 0.2, "max_noise": 0.6, "median_spp": 512,
                                      "above_target": 1}  # fmt: skip
    assert render_summary({"renders": []}) == {"renders": 0}


def _python(code: str) -> tuple[str, ...]:
    return (sys.executable, "-c", code)


def _refined(root, steps: list[Step], settings: RefinementSettings | None = None) -> tuple[dict, str]:
    """(the status, what it said) once `steps` have run to their end."""
    with open(root / "said.txt", "w") as said:
        refinement = BackgroundRefinement(root, "demo", steps, settings or RefinementSettings(), out=said)
        refinement.start()
        refinement.join(60)
    return read_status(root, "demo"), (root / "said.txt").read_text()


def _stopped_mid_step(root, steps: list[Step], *, settle_s: float = 0.0) -> tuple[float, str]:
    """(seconds `stop` took, what was said): `steps` started, stopped once the first is at work (and `settle_s`
    more, for its child to be running)."""
    with open(root / "said.txt", "w") as said:
        refinement = BackgroundRefinement(root, "demo", steps, RefinementSettings(), out=said)
        refinement.start()
        deadline = time.monotonic() + 30
        while read_status(root, "demo").get("current") != "fiber" and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(settle_s)
        started = time.monotonic()
        refinement.stop()
    return time.monotonic() - started, (root / "said.txt").read_text()


def test_steps_run_in_order_and_each_is_in_the_status(tmp_path):
    reported = '{"renders": [{"noise": 0.19, "spp": 300, "target_noise": 0.2}]}'
    steps = [Step("fiber", "render", _python(f"print({reported!r})")),
             Step("fiber", "compare", _python("print('compared')"))]  # fmt: skip
    status, said = _refined(tmp_path, steps, RefinementSettings(0.2, 30))
    assert status["state"] == "finished" and status["done"] == ["fiber"] and status["current"] is None
    assert status["summary"]["fiber"]["renders"] == 1 and status["summary"]["fiber"]["median_noise"] == 0.19
    lines = said.splitlines()
    assert lines[0].startswith("[refine] fiber: 1 renders in ") and "noise per value median 0.19" in lines[0]
    assert lines[0].endswith("comparing")
    assert "reload the gallery" in lines[1] and lines[2].startswith("[refine] done")
    assert "compared" in (tmp_path / "logs" / "refinement.log").read_text()


def test_a_failed_step_ends_the_refinement_and_says_where_its_log_is(tmp_path):
    steps = [Step("fiber", "render", _python("import sys; sys.exit(1)")), Step("fiber", "compare", _python(""))]
    status, said = _refined(tmp_path, steps)
    assert status["state"] == "failed" and status["failed"] == "fiber render (exit 1)" and status["done"] == []
    assert "refinement.log" in said


def test_stopping_interrupts_the_step_at_work_and_runs_no_other(tmp_path):
    """As Ctrl+C stops the server: the child gets SIGINT (a Python child raises KeyboardInterrupt at once) and
    the next step never starts."""
    marker = tmp_path / "second-ran"
    steps = [Step("fiber", "render", _python("import time; time.sleep(120)")),
             Step("fiber", "compare", _python(f"open({str(marker)!r}, 'w')"))]  # fmt: skip
    seconds, _ = _stopped_mid_step(tmp_path, steps)
    assert seconds < 10 and not marker.exists()
    assert read_status(tmp_path, "demo")["state"] == "stopped"


def test_the_demo_starts_its_refinement_once_the_gallery_listens_and_stops_it_with_the_server(monkeypatch, tmp_path):
    happened = []

    class Recorder:
        def __init__(self, root, session, steps, settings):
            self.log_folder = root / "logs"
            happened.append(("made", [(s.model, s.kind) for s in steps], settings))

        def start(self):
            happened.append("start")

        def stop(self):
            happened.append("stop")

    def serving(root, host, port, *, on_listening=None):
        happened.append("listening")
        if on_listening:
            on_listening()
        return 0

    monkeypatch.setattr(cli, "serve", serving)
    monkeypatch.setattr("swatchlab.refinement.BackgroundRefinement", Recorder)
    args = cli.build_parser().parse_args(["demo", "--model", "fiber", "--refine-noise", "0.3", "--refine-seconds", "5"])
    assert cli._serve_and_refine(tmp_path, "demo", args) == 0
    made, listening, start, stop = happened
    assert made[1] == [("fiber", "render"), ("fiber", "compare")] * 2 and made[2] == RefinementSettings(0.3, 5.0, 120)
    assert (listening, start, stop) == ("listening", "start", "stop")
    happened.clear()  # --refine-second-pass 0: none
    no_second = ["demo", "--model", "fiber", "--refine-noise", "0.3", "--refine-seconds", "5", "--refine-second-pass", "0"]
    assert cli._serve_and_refine(tmp_path, "demo", cli.build_parser().parse_args(no_second)) == 0
    assert happened[0][1] == [("fiber", "render"), ("fiber", "compare")] and happened[0][2].second_pass_seconds is None

    for quiet in (["--no-refine"], ["--target-noise", "0.1"]):  # asked not to; the renders already aim lower
        happened.clear()
        assert cli._serve_and_refine(tmp_path, "demo", cli.build_parser().parse_args(["demo", *quiet])) == 0
        assert happened == ["listening"]


def test_the_demo_refuses_a_second_pass_no_longer_than_the_first_before_it_does_anything(tmp_path):
    from conftest import run_cli

    result = run_cli("demo", "--workspace", str(tmp_path / "ws"), "--refine-seconds", "200", "--no-serve")
    assert result.returncode != 0 and "nothing was done" in result.stderr
    assert "second pass 120 s: expected a longer cap than the first pass's 200 s" in result.stderr
    assert "--refine-second-pass" in result.stderr and not (tmp_path / "ws" / "demo").exists()


@pytest.mark.slow
def test_a_refinement_renders_the_sessions_shots_quieter_and_the_gallery_shows_them(gallery_workspace, tmp_path):  # noqa: F811
    """The real commands on a small session: the fiber model's renders rendered again to a target noise and
    compared, then, at the second pass's longer cap, only those the first pass's cap left above the target;
    the gallery's newest comparisons are then of those renders, the other models' of no refined render."""
    import json

    copy = tmp_path / "workspace"
    shutil.copytree(gallery_workspace, copy)
    before = {(c.shot_id, c.model): c for c in Workspace(copy).comparisons.of_session(SESSION)}
    # A first pass capped at its first round (4 spp: noise 0.56-2.1 here, two of the five under 0.8), so that
    # some renders stay above the target
    settings = RefinementSettings(target_noise=0.8, max_seconds=0.5, second_pass_seconds=20)
    steps = refinement_steps(copy, SESSION, ("fiber",), settings, quality="preview", spp=4, seed=0, jobs="1")
    with open(tmp_path / "said.txt", "w") as said:
        refinement = BackgroundRefinement(copy, SESSION, steps, settings, out=said)
        refinement.start()
        refinement.join(600)
    status = read_status(copy, SESSION)
    said, log = (tmp_path / "said.txt").read_text(), (copy / "logs" / "refinement.log").read_text()
    assert status["state"] == "finished", said + log
    assert status["done"] == ["fiber", "fiber again"] and status["second_pass_seconds"] == 20
    assert status["summary"]["fiber"]["renders"] == status["summary"]["fiber again"]["renders"] == len(SHOTS)
    first, again = (json.loads((copy / "logs" / f"refinement-{name}.json").read_text())["renders"]
                    for name in ("fiber", "fiber-again"))  # fmt: skip
    above = {r["file"] for r in first if r["noise"] > 0.8}
    assert 0 < len(above) < len(SHOTS), "the test needs renders on both sides of the target after the first pass"
    assert {r["file"] for r in again if r["status"] == "rendered"} == above  # only those, at the longer cap
    assert {r["file"] for r in again if r["status"] == "unchanged"} == {r["file"] for r in first} - above
    workspace = Workspace(copy)
    after = {(c.shot_id, c.model): c for c in workspace.comparisons.of_session(SESSION)}
    for (shot_id, model), comparison in after.items():
        render = workspace.renders.get(comparison.render_id)
        if model == "fiber":
            assert render.target_noise == 0.8 and (render.noise <= 0.8 or render.seconds >= 20), render
            assert comparison.id != before[(shot_id, model)].id
        else:
            assert render.target_noise is None


def test_a_refinement_stopped_before_it_started_writes_no_status(tmp_path):
    """The gallery could not listen (its port taken): the demo stops a refinement it never started, and the
    workspace gains no status saying one stopped."""
    BackgroundRefinement(tmp_path, "demo", [Step("fiber", "render", _python(""))], RefinementSettings()).stop()
    assert read_status(tmp_path, "demo") is None


def test_a_step_that_ctrl_c_stopped_is_a_stopped_refinement_not_a_failed_one(tmp_path):
    """Ctrl+C in the terminal reaches the child with the server, and it may exit before the server stops the
    refinement: its exit status 130 (the CLI's for an interrupt) stops the refinement, the next step unrun."""
    steps = [Step("fiber", "render", _python("import sys; sys.exit(130)")), Step("fiber", "compare", _python(""))]
    status, said = _refined(tmp_path, steps)
    assert status["state"] == "stopped" and status["done"] == [] and "failed" not in status and said == ""


def test_a_step_that_ignores_ctrl_c_is_killed_and_the_status_still_says_stopped(tmp_path, monkeypatch):
    """A child busy past the stop's wait (a render in native code finishing its samples) is killed; the user
    is told what is being waited for; the status ends stopped whoever writes last."""
    import swatchlab.refinement as refinement_module

    monkeypatch.setattr(refinement_module, "STOP_WAIT_S", 1.0)
    deaf = "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); time.sleep(120)"
    steps = [Step("fiber", "render", _python(deaf)), Step("fiber", "compare", _python(""))]
    seconds, said = _stopped_mid_step(tmp_path, steps, settle_s=0.5)  # the child is up and ignores SIGINT
    assert seconds < 10 and read_status(tmp_path, "demo")["state"] == "stopped"
    assert "[refine] stopping: the step at work ends after the render in hand" in said


def test_a_refinement_whose_process_is_gone_reads_as_stopped(tmp_path):
    """Killed before it could say so (SIGKILL, a power cut), its status would say running forever: the pid it
    records tells the gallery otherwise."""
    import os
    import subprocess

    from catalog.refinement_status import write_status

    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    write_status(tmp_path, "demo", {"state": "running", "current": "fiber", "pid": int(gone.stdout)})
    assert read_status(tmp_path, "demo")["state"] == "stopped" and read_status(tmp_path, "demo")["current"] is None
    write_status(tmp_path, "demo", {"state": "running", "current": "fiber", "pid": os.getpid()})
    assert read_status(tmp_path, "demo")["state"] == "running"
    write_status(tmp_path, "demo", {"state": "finished", "pid": int(gone.stdout)})
    assert read_status(tmp_path, "demo")["state"] == "finished"
