"""The geometry check from the chart: a chart photographed from the manifest's geometry lands where the manifest
projects it (< 1 px); a camera moved by 1 cm or turned by 1 degree is seen (> 2 px, warned); solvePnP finds the
true camera; a chart too small or too oblique is refused. The photographs are spectral renders of the chart in
the manifest's configuration (as the demo's chart shots), and for the command, DNGs of them."""

import dataclasses
import json
import math

import numpy as np
import pytest
from conftest import SessionFolder, base_manifest, run_cli

from calib import detect_chart
from calib.geometry_check import (
    GEOMETRY_WARNING_PX,
    PoseError,
    check_geometry,
    polygon_centroid,
    solve_camera_pose,
)
from configuration import Camera, ChartPlacement, Configuration, Light, Spectrum
from ingest.dng_writer import write_dng
from ingest.synthetic_capture import mosaic_from_linear

# 640 x 480: a 1 cm move of a camera 0.5 m away moves the chart by about 3.7 px (at 320 x 240, 1.9: too close
# to the 2 px warning to test it).
RESOLUTION = (640, 480)
CAMERA = {"position": [0.03, -0.3, 0.45], "target": [0.0, 0.0, 0.0], "up": [0.0, 0.0, 1.0], "fov_deg": 45.0}
LIGHT = {"position": [0.1, -0.2, 0.5], "spectrum": "D65", "intensity_w_sr": 0.3}
CHART = {"center_m": [0.005, 0.0, 0.0], "rotation_deg": 10.0}
POSE_TOLERANCE_M = 0.003  # measured: 0.5-0.8 mm at 320 x 240 and 640 x 480


def configuration_of(camera: dict = CAMERA) -> Configuration:
    return Configuration(
        camera=Camera(tuple(camera["position"]), tuple(camera["target"]), tuple(camera["up"]), camera["fov_deg"]),
        light=Light(tuple(LIGHT["position"]), Spectrum("d65"), LIGHT["intensity_w_sr"]),
        chart=ChartPlacement(tuple(CHART["center_m"]), CHART["rotation_deg"], (0.2794, 0.2159), "BabelColor Average"),
    )


def moved(configuration: Configuration, offset_m, *, target_too: bool = False) -> Configuration:
    """The camera moved by `offset_m`, looking at the same target (or the whole rig moved, `target_too`)."""
    camera = configuration.camera
    position = tuple(p + o for p, o in zip(camera.position, offset_m, strict=True))
    target = tuple(p + o for p, o in zip(camera.target, offset_m, strict=True)) if target_too else camera.target
    return dataclasses.replace(configuration, camera=dataclasses.replace(camera, position=position, target=target))


def turned(configuration: Configuration, degrees: float) -> Configuration:
    """The camera panned by `degrees` about the world's z axis through its own position."""
    camera = configuration.camera
    angle = math.radians(degrees)
    view = np.subtract(camera.target, camera.position)
    rotation = np.array([[math.cos(angle), -math.sin(angle), 0], [math.sin(angle), math.cos(angle), 0], [0, 0, 1]])
    target = tuple(float(v) for v in np.add(camera.position, rotation @ view))
    return dataclasses.replace(configuration, camera=dataclasses.replace(camera, target=target))


@pytest.fixture(scope="module")
def chart_photo():
    from swatchlab.demo.chart import simulate_chart_photo

    return simulate_chart_photo(configuration_of(), RESOLUTION, spp=8).image


def test_polygon_centroid_of_a_triangle_and_a_trapezoid():
    np.testing.assert_allclose(polygon_centroid(np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 3.0]])), [1.0, 1.0])
    # A trapezoid: x-centroid of its area, not of its corners (the corners' mean would be 1.5).
    trapezoid = np.array([[0.0, 0.0], [4.0, 0.0], [3.0, 1.0], [1.0, 1.0]])
    np.testing.assert_allclose(polygon_centroid(trapezoid), [2.0, (1 * 4 + 2 * 2) / (3 * (4 + 2))])


def test_the_chart_lands_where_the_manifest_projects_it(chart_photo):
    configuration = configuration_of()
    check = check_geometry(chart_photo, None, detect_chart(chart_photo), configuration)
    assert check.usable.sum() >= 20  # black 2 sits on the holder's own darkness: it may not be measured
    assert check.rms_px < 1.0 and check.max_px < 1.5 and check.warning is None, (check.rms_px, check.max_px)
    stored = check.to_dict()
    assert stored["rms_px"] == check.rms_px and stored["threshold_px"] == GEOMETRY_WARNING_PX
    assert len(stored["patches"]) == 24 and stored["patches"][0]["name"] == "dark skin"


@pytest.mark.parametrize(("what", "wrong"), [
    ("moved 1 cm along x", lambda c: moved(c, (0.01, 0.0, 0.0))),
    ("camera and target 1 cm higher", lambda c: moved(c, (0.0, 0.0, 0.01), target_too=True)),
    ("turned 1 degree", lambda c: turned(c, 1.0)),
])  # fmt: skip
def test_a_wrong_camera_is_seen_and_warned_about(chart_photo, what, wrong):
    """Measured here: 3.8 px (x, target kept), 7.6 px (the rig higher), 7.7 px (panned 1 degree). Less visible, and not
    tested: 1 cm along the view axis only rescales the chart (1.7 px), 1 cm along the camera's up with the
    target kept mostly turns the view about the chart's centre (0.9 px)."""
    check = check_geometry(chart_photo, None, detect_chart(chart_photo), wrong(configuration_of()))
    assert check.rms_px > GEOMETRY_WARNING_PX, (what, check.rms_px)
    assert "--solve-pose" in check.warning and f"{check.rms_px:.1f} px" in check.warning


def test_solve_pose_recovers_the_true_camera(chart_photo):
    truth = configuration_of()
    wrong = turned(moved(truth, (0.02, -0.01, 0.015)), 2.0)
    solution = solve_camera_pose(chart_photo, None, detect_chart(chart_photo), wrong)
    assert np.linalg.norm(np.subtract(solution.camera.position, truth.camera.position)) < POSE_TOLERANCE_M
    # The solved view direction and roll are the true camera's (within a tenth of a degree).
    _, forward, right, _ = solution.camera.basis()
    _, true_forward, true_right, _ = truth.camera.basis()
    assert math.degrees(math.acos(min(1.0, forward @ true_forward))) < 0.1
    assert math.degrees(math.acos(min(1.0, right @ true_right))) < 0.1
    assert solution.before.rms_px > 5 * GEOMETRY_WARNING_PX and solution.after.rms_px < 1.0
    assert solution.camera.target[2] == pytest.approx(0.0, abs=1e-9)  # where the axis meets the apparatus
    lines = solution.manifest_lines()
    assert lines[0] == "[camera]" and lines[1].startswith("position = [")


@pytest.mark.slow
def test_a_chart_too_small_or_too_oblique_gives_no_pose():
    from swatchlab.demo.chart import simulate_chart_photo

    far = configuration_of({**CAMERA, "position": [0.1, -1.2, 1.8], "fov_deg": 45.0})
    small = simulate_chart_photo(far, (320, 240), spp=4).image
    with pytest.raises((PoseError, ValueError), match=r"too small|no ColorChecker|neutral row"):
        solve_camera_pose(small, None, detect_chart(small), far)
    grazing = configuration_of({**CAMERA, "position": [0.0, -0.5, 0.12], "fov_deg": 45.0})
    oblique = simulate_chart_photo(grazing, RESOLUTION, spp=4).image
    with pytest.raises((PoseError, ValueError), match=r"face-on|no ColorChecker|neutral row"):
        solve_camera_pose(oblique, None, detect_chart(oblique), grazing)


@pytest.fixture(scope="module")
def chart_workspace(tmp_path_factory, chart_photo):
    """A session with the chart photographed from CAMERA, and the same DNG under a manifest camera 1 cm off."""
    root = tmp_path_factory.mktemp("geometry") / "session"
    root.mkdir()
    folder = SessionFolder(root=root, manifest=base_manifest(camera=CAMERA, light=LIGHT, chart=CHART))
    mosaic = mosaic_from_linear(chart_photo, gain=0.8 * (16383 - 512), read_noise_dn=1.5, shot_noise=True,
                                electrons_per_dn=4.0, rng=np.random.default_rng(0))  # fmt: skip
    for file in ("right.dng", "wrong.dng"):
        write_dng(root / file, mosaic)
    folder.manifest["shots"] += [
        {"file": "right.dng", "role": "chart"},
        {"file": "wrong.dng", "role": "chart", "camera": {"position": [0.04, -0.3, 0.45]}},
    ]
    folder.write()
    workspace = root.parent / "workspace"
    assert run_cli("ingest", str(root), "--workspace", str(workspace)).returncode == 0
    return workspace


@pytest.mark.slow
def test_calibrate_reports_and_stores_the_geometry_check(chart_workspace):
    from catalog import Workspace

    common = ("calibrate", "test-session", "--workspace", str(chart_workspace), "--spp", "8", "--no-report")
    right = run_cli(*common, "--shot", "right.dng", "--json")
    assert right.returncode == 0, right.stderr
    geometry = json.loads(right.stdout)["geometry"]
    assert geometry["rms_px"] < 1.0 and geometry["warning"] is None
    with Workspace(chart_workspace) as workspace:
        assert workspace.calibrations.newest("test-session").report["geometry"] == geometry
    wrong = run_cli(*common, "--shot", "wrong.dng")
    assert wrong.returncode == 0, wrong.stderr
    assert "geometry check: the chart's patch centres lie" in wrong.stdout and "see the warning" in wrong.stdout
    assert "warning: the chart lies" in wrong.stderr and "--solve-pose" in wrong.stderr

    pose = run_cli("calibrate", "test-session", "--workspace", str(chart_workspace), "--shot", "wrong.dng",
                   "--solve-pose", "--json")  # fmt: skip
    assert pose.returncode == 0, pose.stderr
    solved = json.loads(pose.stdout)
    assert np.linalg.norm(np.subtract(solved["position"], CAMERA["position"])) < POSE_TOLERANCE_M
    assert solved["before"]["rms_px"] > GEOMETRY_WARNING_PX and solved["after"]["rms_px"] < 1.0
    printed = run_cli("calibrate", "test-session", "--workspace", str(chart_workspace), "--shot", "wrong.dng",
                      "--solve-pose")  # fmt: skip
    assert (
        printed.returncode == 0
        and "[camera]\nposition = [" in printed.stdout
        and "put in session.toml" in printed.stdout
    )
