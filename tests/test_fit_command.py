"""`swatchlab fit` end to end: DNG photographs of a fabric rendered from known parameters, ingested, calibrated
with a known matrix, fitted, evaluated on a held-out shot, and used by the next `swatchlab render`."""

import json
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from conftest import BLACK, WHITE, SessionFolder, base_manifest, run_cli
from test_fitting import START, TRUTH

from catalog import Workspace
from ingest.dng_writer import write_dng
from ingest.synthetic_capture import mosaic_from_linear
from render_backend.fitting import parameter_error
from render_backend.render import render
from render_backend.synthetic_targets import apparatus_configuration

# (file, split, camera elevation, light azimuth, light elevation)
SHOTS = (
    ("front.dng", "fit", 60, 90, 60),
    ("grazing.dng", "fit", 60, 90, 20),
    ("behind.dng", "fit", 60, -90, 45),
    ("side.dng", "fit", 60, 0, 30),
    ("under.dng", "fit", 60, 90, -40),
    ("under_side.dng", "fit", 60, 45, -60),
    ("low_under.dng", "holdout", 35, 90, -20),
    ("low_under_behind.dng", "holdout", 35, -90, -50),
)
PHOTO_GAIN = 0.5  # the camera records half the render's values; the calibration's matrix (2 I) undoes it


def cli(workspace, *args):
    return run_cli(*args, "--workspace", str(workspace))


@pytest.fixture(scope="module")
def fitted_session(tmp_path_factory):
    root = tmp_path_factory.mktemp("fit") / "session"
    root.mkdir()
    folder = SessionFolder(root=root, manifest=base_manifest(materials={"wool": {"preset": "cotton"}}))
    for file, split, *angles in SHOTS:
        configuration = apparatus_configuration(*angles)
        photo = render(configuration, "fiber", TRUTH, "preview", resolution=(64, 48), fabric="cotton", seed=777,
                       spp=256).image  # fmt: skip
        mosaic = mosaic_from_linear(photo, black_levels=BLACK, white_level=WHITE,
                                    gain=PHOTO_GAIN * (WHITE - min(BLACK)))  # fmt: skip
        write_dng(root / file, mosaic, black_levels=BLACK, white_level=WHITE)
        camera, light = configuration.camera, configuration.light
        folder.manifest["shots"].append({
            "file": file, "role": "sample", "material": "wool", "split": split,
            "camera": {"position": list(camera.position), "target": [0.0, 0.0, 0.0], "up": [0.0, 0.0, 1.0],
                       "fov_deg": camera.fov_deg},
            "light": {"position": list(light.position), "spectrum": "D65", "intensity_w_sr": light.intensity_w_sr},
        })  # fmt: skip
    folder.add_dng("chart.dng", shot={"file": "chart.dng", "role": "chart"})
    folder.write()
    workspace = root.parent / "workspace"
    result = cli(workspace, "ingest", str(root), "--demosaic", "half")
    assert result.returncode == 0, result.stderr

    uncalibrated = cli(workspace, "fit", "test-session", "--material", "wool", "--iterations", "2")
    unknown = cli(workspace, "fit", "test-session", "--material", "silk", "--iterations", "2")
    with Workspace(workspace) as ws:
        chart = next(row for row in ws.images_of_session("test-session") if row["role"] == "chart")
        # A calibration as `swatchlab calibrate` stores it, with a known matrix.
        report = {"matrix": (np.eye(3) / PHOTO_GAIN).tolist(), "anchor_index": 18, "white_residual": 0.0,
                  "delta_e": {"mean": 0.0}, "verdict": "good"}  # fmt: skip
        ws.add_calibration(shot_id=chart["shot_id"], image_id=chart["id"], report=report, spp=1, seconds=0.0)
    fitted = cli(workspace, "fit", "test-session", "--material", "wool", "--iterations", "30", "--learning-rate",
                 "0.1", "--spp", "8", "--max-width", "32", "--json")  # fmt: skip
    return workspace, uncalibrated, unknown, fitted


def test_a_fit_needs_a_calibration_and_a_known_material(fitted_session):
    _workspace, uncalibrated, unknown, _ = fitted_session
    assert uncalibrated.returncode == 1
    assert "swatchlab calibrate test-session" in uncalibrated.stderr and "nothing was stored" in uncalibrated.stderr
    assert unknown.returncode == 1 and "no material 'silk'" in unknown.stderr and "wool" in unknown.stderr


def test_the_fit_moves_toward_the_truth_and_is_catalogued_with_its_evaluation(fitted_session):
    workspace, _, _, fitted = fitted_session
    assert fitted.returncode == 0, fitted.stderr
    report = json.loads(fitted.stdout)
    before, after = parameter_error(START, TRUTH), parameter_error(report["parameters"], TRUTH)
    print("error before", np.round(before, 3), "\nerror after ", np.round(after, 3))
    assert after.mean() < 0.5 * before.mean()
    assert report["calibration_id"] is not None
    db = sqlite3.connect(workspace / "catalog.sqlite")
    db.row_factory = sqlite3.Row
    (fit,) = db.execute("SELECT * FROM fits").fetchall()
    assert fit["material"] == "wool" and fit["iterations"] == 30
    assert json.loads(fit["parameters"]) == report["parameters"]
    history = json.loads(fit["history"])
    assert len(history["losses"]) == 30 and len(history["trajectory"]) == 30
    assert history["losses"][-1] < history["losses"][0]
    evaluations = db.execute("SELECT * FROM fit_evaluations WHERE fit_id = ?", (fit["id"],)).fetchall()
    assert sorted(e["split"] for e in evaluations) == ["fit"] * 6 + ["holdout"] * 2
    assert all(np.isfinite(e["loss"]) and e["pixels"] == 32 * 24 for e in evaluations)
    held_out = report["mean_loss"]["holdout"]
    print(f"mean loss: fit {report['mean_loss']['fit']:.4f}, held-out {held_out:.4f}")
    assert held_out is not None and held_out < 1.0
    png = fit["plot"]
    assert png == report["plot"] and Path(png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_later_renders_use_the_latest_fit(fitted_session):
    workspace, _, _, fitted = fitted_session
    fit_id = json.loads(fitted.stdout)["fit_id"]
    result = cli(workspace, "render", "test-session", "--quality", "preview", "--spp", "4", "--json")
    assert result.returncode == 0, result.stderr
    assert {r["fit_id"] for r in json.loads(result.stdout)["renders"]} == {fit_id}
    db = sqlite3.connect(workspace / "catalog.sqlite")
    fitted_parameters = db.execute("SELECT parameters FROM fits WHERE id = ?", (fit_id,)).fetchone()[0]
    rows = db.execute("SELECT parameters FROM renders WHERE fit_id = ? AND id NOT IN"
                      " (SELECT render_id FROM fit_evaluations)", (fit_id,)).fetchall()  # fmt: skip
    assert len(rows) == len(SHOTS) and all(json.loads(r[0]) == json.loads(fitted_parameters) for r in rows)
    assert cli(workspace, "check").returncode == 0
