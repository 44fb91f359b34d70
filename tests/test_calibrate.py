"""`swatchlab calibrate` on chart DNGs from a spectral camera simulation: white exact, ΔE small, extremes, refusals."""

import json
import math
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from chart_fixtures import tone_curved
from conftest import SessionFolder, base_manifest, run_cli

from configuration import Camera, ChartPlacement, Configuration, Light, Spectrum
from ingest.dng_writer import write_dng
from ingest.synthetic_capture import mosaic_from_linear, weave_scene
from swatchlab.demo.chart import simulate_chart_photo

RESOLUTION = (1440, 1080)
CAMERA = {"position": [0.08, -0.3, 0.42], "target": [0.0, 0.0, 0.0], "up": [0.0, 0.0, 1.0], "fov_deg": 45.0}
LIGHT = {"position": [0.1, -0.2, 0.5], "spectrum": "D65", "intensity_w_sr": 0.3}
CHART = {"center_m": [0.0, 0.0, 0.0], "rotation_deg": 20.0}
# Peak of the white patch as a share of the sensor's range: nominal, very dark, near clipping, clipped white.
EXPOSURES = {"nominal.dng": 0.8, "dark.dng": 0.01, "bright.dng": 0.97, "clipped.dng": 1.3}


@pytest.fixture(scope="module")
def chart_session(tmp_path_factory):
    root = tmp_path_factory.mktemp("calibrate") / "session"
    root.mkdir()
    folder = SessionFolder(root=root, manifest=base_manifest(camera=CAMERA, light=LIGHT, chart=CHART))
    configuration = Configuration(
        camera=Camera(tuple(CAMERA["position"]), tuple(CAMERA["target"]), tuple(CAMERA["up"]), CAMERA["fov_deg"]),
        light=Light(tuple(LIGHT["position"]), Spectrum("d65"), LIGHT["intensity_w_sr"]),
        chart=ChartPlacement((0.0, 0.0, 0.0), 20.0, (0.2794, 0.2159), "BabelColor Average"),
    )
    photo = simulate_chart_photo(configuration, RESOLUTION, spp=32).image
    for index, (file, peak) in enumerate(EXPOSURES.items()):
        mosaic = mosaic_from_linear(photo, gain=peak * (16383 - 512), read_noise_dn=1.5, shot_noise=True,
                                    electrons_per_dn=4.0, rng=np.random.default_rng(index))  # fmt: skip
        write_dng(root / file, mosaic)
        folder.manifest["shots"].append({"file": file, "role": "chart"})
    # A camera JPEG's tone curve on the same chart (white at 0.8 of the range before the curve).
    jpeg = mosaic_from_linear(tone_curved(photo), gain=16383 - 512, read_noise_dn=1.5, shot_noise=True,
                              electrons_per_dn=4.0, rng=np.random.default_rng(9))  # fmt: skip
    write_dng(root / "jpeg.dng", jpeg)
    folder.manifest["shots"].append({"file": "jpeg.dng", "role": "chart"})
    no_chart = weave_scene(RESOLUTION[1], RESOLUTION[0], (0.5, 0.4, 0.3), 0.0)
    write_dng(root / "nochart.dng", mosaic_from_linear(no_chart, gain=0.5 * (16383 - 512)))
    folder.manifest["shots"].append({"file": "nochart.dng", "role": "chart"})
    folder.write()
    workspace = root.parent / "workspace"
    assert run_cli("ingest", str(root), "--workspace", str(workspace)).returncode == 0
    return workspace


def calibrate(workspace, shot, *extra):
    result = run_cli("calibrate", "test-session", "--workspace", str(workspace), "--shot", shot, "--json", "--spp",
                     "32", *extra)  # fmt: skip
    return result.returncode, json.loads(result.stdout) if result.returncode == 0 else None, result.stderr


@pytest.fixture(scope="module")
def nominal_report(chart_session) -> dict:
    """One ΔE00 calibration of the nominal chart (no report file), for the tests that compare against it:
    each calibration is a chart render and a solve (10-20 s on 2 cores)."""
    code, report, stderr = calibrate(chart_session, "nominal.dng", "--no-report")
    assert code == 0, stderr
    return report


def count_calibrations(workspace) -> int:
    return sqlite3.connect(workspace / "catalog.sqlite").execute("SELECT COUNT(*) FROM calibrations").fetchone()[0]


@pytest.mark.slow
def test_nominal_chart_white_exact_and_small_delta_e(chart_session, tmp_path):
    report_png = tmp_path / "report.png"
    code, report, stderr = calibrate(chart_session, "nominal.dng", "--report", str(report_png))
    assert code == 0, stderr
    assert set(report) >= {"shot", "matrix", "objective", "anchor_index", "anchor_name", "white_residual", "delta_e",
                           "unconstrained", "constraint_cost", "constraint_warning", "patches", "verdict", "detection",
                           "quads", "image_size", "reference", "report_png"}  # fmt: skip
    assert report["objective"] == "ciede2000"  # the default
    assert report["anchor_index"] == 18 and report["anchor_name"] == "white 9.5" and report["anchor_warning"] is None
    assert report["white_residual"] <= 1e-9
    assert report["delta_e"]["mean"] <= 1.5 and report["verdict"] in ("very good", "good")
    assert report["delta_e_before"]["mean"] > 3 * report["delta_e"]["mean"]  # the matrix does the work
    # Linear raw data: the white constraint costs little beside the unconstrained ΔE00-optimal 3x3.
    free = report["unconstrained"]
    assert free["objective"] == "ciede2000" and np.array(free["matrix"]).shape == (3, 3)
    assert report["constraint_cost"] == pytest.approx(report["delta_e"]["mean"] - free["delta_e"]["mean"])
    assert 0 <= report["constraint_cost"] < 0.5 and report["constraint_warning"] is None
    assert free["white_delta_e"] > 0
    assert [p["index"] for p in report["patches"]] == list(range(24))
    assert report["patches"][0]["name"] == "dark skin" and not any(p["excluded"] for p in report["patches"])
    assert all(len(p["calibrated_rgb"]) == 3 and len(p["rendered_rgb"]) == 3 for p in report["patches"])
    assert np.array(report["quads"]).shape == (24, 4, 2) and report["image_size"] == list(RESOLUTION)
    assert report["reference"] == {"chart": "BabelColor Average", "light_spectrum": "D65", "spp": 32, "seed": 0,
                                   "render_seconds": report["reference"]["render_seconds"]}  # fmt: skip
    assert report["report_png"] == str(report_png)
    assert report_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and report_png.stat().st_size > 20_000
    before = count_calibrations(chart_session)
    code, report, _ = calibrate(chart_session, "nominal.dng")
    assert code == 0
    assert count_calibrations(chart_session) == before + 1  # a new calibration, never an overwrite
    # By default the report goes into the workspace's reports/, a new file each time, as the catalogue says.
    written = Path(report["report_png"])
    assert written.parent == (chart_session / "reports").absolute() and written.is_file()
    assert written.name.startswith("calibration-test-session-") and written.suffix == ".png"
    assert not list(written.parent.glob(".*tmp*"))  # written atomically: no temporary file left
    from catalog import Workspace

    with Workspace(chart_session) as workspace:
        latest = workspace.calibrations.newest("test-session")
        assert latest.id == workspace.database.execute("SELECT MAX(id) FROM calibrations").fetchone()[0]
        assert latest.matrix.tolist() == latest.report["matrix"]
        assert latest.report["report_png"] == str(written)
        assert workspace.calibrations.get(latest.id).report == latest.report
        assert workspace.calibrations.get(10**6) is None
        assert workspace.calibrations.newest("no-such-session") is None
    reports = set(written.parent.iterdir())
    code, report, _ = calibrate(chart_session, "nominal.dng", "--no-report")
    assert code == 0 and report["report_png"] is None and set(written.parent.iterdir()) == reports


@pytest.mark.slow
def test_least_squares_is_selectable_and_the_summary_shows_the_constraint(chart_session, nominal_report):
    result = run_cli("calibrate", "test-session", "--workspace", str(chart_session), "--shot", "nominal.dng",
                     "--spp", "32", "--objective", "lsq", "--no-report")  # fmt: skip
    assert result.returncode == 0, result.stderr
    from catalog import Workspace

    with Workspace(chart_session, read_only=True) as workspace:
        report = workspace.calibrations.newest("test-session").report
    assert report["objective"] == "lsq" and report["white_residual"] <= 1e-9
    lines = result.stdout.splitlines()
    assert any(line.startswith("objective lsq, white exact on white 9.5 (residual ") for line in lines)
    cost_line = next(line for line in lines if line.startswith("unconstrained ΔE00-optimal 3x3: mean "))
    assert f"the white constraint costs {report['constraint_cost']:.2f} mean ΔE00" in cost_line
    assert not any(line.startswith("warning:") for line in result.stderr.splitlines())
    assert "report:" not in result.stdout
    # Least squares pays more for the white than the ΔE00 objective does (it minimises another error).
    ciede = nominal_report
    assert ciede["delta_e"]["mean"] < report["delta_e"]["mean"]
    assert ciede["constraint_cost"] < report["constraint_cost"]


@pytest.mark.slow
def test_a_tone_curved_chart_is_calibrated_with_the_constraints_cost_warned(chart_session, tmp_path):
    """A camera JPEG's chart: no 3x3 maps its white and its other patches together; the report says why."""
    report_png = tmp_path / "jpeg.png"
    result = run_cli("calibrate", "test-session", "--workspace", str(chart_session), "--shot", "jpeg.dng",
                     "--spp", "32", "--report", str(report_png))  # fmt: skip
    assert result.returncode == 0, result.stderr
    from catalog import Workspace

    with Workspace(chart_session, read_only=True) as workspace:
        report = workspace.calibrations.newest("test-session").report
    assert report["shot"] == "jpeg.dng" and report["white_residual"] <= 1e-9
    assert report["constraint_cost"] > 1.0
    assert report["delta_e"]["mean"] - report["unconstrained"]["delta_e"]["mean"] == pytest.approx(
        report["constraint_cost"])  # fmt: skip
    warning = report["constraint_warning"]
    assert "JPEG" in warning and "flare" in warning and "clipped or underexposed" in warning and "raw file" in warning
    assert f"warning: {warning}" in result.stderr
    verdict_line = next(line for line in result.stdout.splitlines() if line.startswith("jpeg.dng: ΔE00 mean"))
    assert f"and the white constraint costs {report['constraint_cost']:.2f} mean ΔE00" in verdict_line
    assert report_png.stat().st_size > 20_000


@pytest.mark.slow
def test_dark_and_near_clipping_exposures_solve_like_the_nominal(chart_session, nominal_report):
    nominal = nominal_report["delta_e"]["mean"]
    for shot in ("dark.dng", "bright.dng"):
        code, report, stderr = calibrate(chart_session, shot)
        assert code == 0, stderr
        assert report["white_residual"] <= 1e-9
        assert abs(report["delta_e"]["mean"] - nominal) <= 0.3, (shot, report["delta_e"]["mean"], nominal)


@pytest.mark.slow
def test_a_clipped_white_falls_back_to_the_next_neutral(chart_session):
    code, report, stderr = calibrate(chart_session, "clipped.dng")
    assert code == 0, stderr
    assert report["anchor_index"] == 19 and "white" in report["anchor_warning"]
    assert report["patches"][18]["excluded"] and "clipped" in report["patches"][18]["reason"]
    assert "anchored on neutral 8" in stderr or report["anchor_warning"].endswith("neutral 8")
    assert report["delta_e"]["mean"] <= 1.5


def test_no_chart_is_a_clear_error_and_nothing_is_stored(chart_session):
    before = count_calibrations(chart_session)
    code, _, stderr = calibrate(chart_session, "nochart.dng")
    assert code == 1 and "no ColorChecker found" in stderr and "nothing was stored" in stderr
    assert count_calibrations(chart_session) == before
    code, _, stderr = calibrate(chart_session, "missing.dng")
    assert code == 1 and "no chart shot 'missing.dng'" in stderr


def test_verdict_bands():
    from calib.calibrate import verdict_for

    assert [verdict_for(v) for v in (0.5, 1.2, 2.0, 3.4, 3.5, math.inf)] == [
        "very good", "very good", "good", "passable", "bad", "bad"]  # fmt: skip


def test_a_false_chart_is_refused_not_calibrated(tmp_path):
    """A target with a grey row in order but other colours (a false positive) must not become a calibration."""
    import cv2
    from chart_fixtures import COLORCHECKER_SRGB8, srgb_to_linear

    from calib import ChartNotFound, quads_from_corners
    from calib.calibrate import calibrate_chart

    width, height = 640, 480
    corners = [[80, 80], [560, 80], [560, 400], [80, 400]]
    colours = srgb_to_linear(np.array(COLORCHECKER_SRGB8))
    colours[:18] = np.random.default_rng(4).permutation(colours[:18])[:, ::-1]  # shuffled and channel-swapped
    image = np.full((height, width, 3), 0.02, np.float32)
    for quad, colour in zip(quads_from_corners(corners), colours, strict=True):
        cv2.fillConvexPoly(image, np.round(quad).astype(np.int32), [float(c) for c in colour])
    configuration = Configuration(
        camera=Camera((0.0, -0.001, 0.5), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 40.0),
        light=Light((0.0, 0.0, 0.6), Spectrum("d65"), 0.3),
        chart=ChartPlacement((0.0, 0.0, 0.0), 0.0, (0.2794, 0.2159), "BabelColor Average", tuple(map(tuple, corners))),
    )
    with pytest.raises(ChartNotFound, match="implausible"):
        calibrate_chart(image, None, configuration, spp=8)


def test_the_settings_defaults_are_the_librarys():
    """CalibrateSettings (the command line's defaults) and calibrate_chart agree: ciede2000, 64 spp, seed 0."""
    import inspect

    from calib.calibrate import DEFAULT_OBJECTIVE, calibrate_chart
    from swatchlab.sessions.calibration import CalibrateSettings

    library = {name: p.default for name, p in inspect.signature(calibrate_chart).parameters.items()
               if p.kind is p.KEYWORD_ONLY}  # fmt: skip
    settings = CalibrateSettings()
    assert library == {"spp": settings.spp, "seed": settings.seed, "objective": settings.objective}
    assert settings.objective == DEFAULT_OBJECTIVE == "ciede2000" and settings.write_report and settings.report is None
