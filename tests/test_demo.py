"""`make demo`'s command: the built-in session is written deterministically, and the whole pipeline runs on
it: ingest, calibrate, fit one material, render every model, compare, with photographs of a truth model that
none of the models is."""

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import DEMO_TRUTH_SPP, run_cli

from catalog import Workspace
from ingest import load_session
from swatchlab.demo.session import write_demo_session

pytestmark = pytest.mark.slow  # builds a rendered workspace (minutes on 2 cores); `make test` runs it


def _digest(folder) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_demo_session_is_valid_and_deterministic(demo_run, tmp_path):
    workspace, _ = demo_run
    first = write_demo_session(tmp_path / "a", truth_spp=DEMO_TRUTH_SPP)
    assert _digest(first) == _digest(workspace / "demo")  # written again, byte for byte the demo's
    session = load_session(first)
    roles = [shot.role for shot in session.shots]
    assert roles.count("chart") == 1 and roles.count("dark") == 1
    materials = {shot.material for shot in session.shots if shot.role == "sample"}
    assert len(materials) >= 2
    assert {shot.split for shot in session.shots if shot.role == "sample"} == {"fit", "holdout"}


def test_swatchlab_demo_runs_and_says_where_everything_is(demo_run):
    workspace, result = demo_run
    assert result.returncode == 0, result.stderr
    assert f"catalogue:  {workspace / 'catalog.sqlite'}" in result.stderr
    assert "[demo] ingest:" in result.stderr and "[demo] render all at preview:" in result.stderr
    stages = json.loads(result.stdout)
    assert {shot["status"] for shot in stages["ingest"]["shots"]} == {"ingested"}
    calibration = stages["calibrate"]
    assert calibration["white_residual"] <= 1e-9 and calibration["delta_e"]["mean"] <= 1.5
    # Its report PNG is where calibrate puts one by default: the workspace's reports/.
    report_png = Path(calibration["report_png"])
    assert report_png.is_file() and report_png.parent == (workspace / "reports").absolute()
    assert calibration["objective"] == "ciede2000" and calibration["constraint_warning"] is None
    assert "[demo] calibrate:" in result.stderr
    fitted = stages["fit"]
    assert "[demo] fit cotton (20 steps):" in result.stderr
    assert fitted["material"] == "cotton" and fitted["iterations"] == 20 and fitted["parameters"] != fitted["initial"]
    renders = stages["render"]["renders"]
    from render_backend.models.registry import MODELS

    assert len(renders) == 6 * len(MODELS) and {r["material"] for r in renders} == {"silk", "cotton"}
    assert {r["model"] for r in renders} == set(MODELS)
    assert all(r["spp"] == 16 and r["fibers_kept"] > 0 for r in renders)
    # every model renders cotton with the fit's parameters, silk with its preset's
    assert {r["fit_id"] for r in renders if r["material"] == "cotton"} == {fitted["fit_id"]}
    assert {r["fit_id"] for r in renders if r["material"] == "silk"} == {None}
    assert "[demo] compare:" in result.stderr
    comparisons = stages["compare"]["comparisons"]
    assert len(comparisons) == 6 * len(MODELS) and {c["status"] for c in comparisons} == {"compared"}
    assert {(a["material"], a["split"]) for a in stages["compare"]["aggregates"]} == {
        (m, s) for m in ("silk", "cotton") for s in ("fit", "holdout")
    }
    # The photographs are the truth model's, not any model's: no comparison is near exact. The fitted
    # material's colour is much closer than the unfitted one's (make demo: 2.3 against 19.4 for the fiber model).
    assert min(c["rmse"] for c in comparisons) > 0.05
    colour = {(a["material"], a["model"], a["split"]): a["delta_e"] for a in stages["compare"]["aggregates"]}
    assert colour["cotton", "fiber", "holdout"] < 0.5 * colour["silk", "fiber", "holdout"]
    with Workspace(workspace) as ws:
        rows = ws.database.execute(
            "SELECT r.width, r.height, i.width, i.height, r.object_sha256 FROM renders r"
            " JOIN images i ON r.image_id = i.id"
        ).fetchall()
        assert len(rows) == 6 * len(MODELS) + 3  # and the fit's evaluation render of each cotton shot
        for render_w, render_h, image_w, image_h, sha in rows:
            assert (render_w, render_h) == (image_w, image_h)  # the photograph's own pixel grid
            image = ws.objects.get(sha)["RGB"]
            assert image.shape == (image_h, image_w, 3) and np.isfinite(image).all() and image.mean() > 0
    check = run_cli("check", "--workspace", str(workspace), "--rehash")
    assert check.returncode == 0 and "workspace is consistent" in check.stdout
    # Ingest again is a no-op; a render of an unknown session says what exists.
    again = run_cli("ingest", str(workspace / "demo"), "--workspace", str(workspace), "--json", "--demosaic", "half")
    assert {shot["status"] for shot in json.loads(again.stdout)["shots"]} == {"unchanged"}
    missing = run_cli("render", "nope", "--workspace", str(workspace))
    assert missing.returncode == 1 and "no session 'nope'" in missing.stderr and "demo" in missing.stderr
