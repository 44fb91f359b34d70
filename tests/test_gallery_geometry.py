"""The calibration page's geometry check: the RMS and max reprojection error, the verdict (the check's warning
above `calib.geometry_check.GEOMETRY_WARNING_PX`, styled as the page's other warnings), and the measured and
projected patch centres drawn over the chart photograph; calibrations stored before the check still render."""

import re

import numpy as np
import pytest
from gallery_workspace import SESSION, build_gallery_workspace
from starlette.testclient import TestClient
from test_gallery_browser import browser, serve  # noqa: F401  (a fixture)

from calib.chart_detection import PATCH_NAMES
from calib.geometry_check import GEOMETRY_WARNING_PX, GeometryCheck, geometry_warning
from catalog import Workspace
from web import create_app


def _chart_layout(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """24 patch centres on a 6 x 4 grid inside a `width` x `height` photograph, and their quads (24 x 4 x 2)."""
    pitch = min(width / 7, height / 5)
    centres = np.array([[(col + 1) * pitch, (row + 1) * pitch] for row in range(4) for col in range(6)])
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * 0.3 * pitch
    return centres, centres[:, None, :] + corners[None]


def _geometry(projected: np.ndarray, shift_px: float, unusable: int | None = None) -> dict:
    """The report's `geometry` as `calib.geometry_check` stores it: every patch measured `shift_px` right of
    (and a little below) its projection, one of them unmeasured."""
    offsets = np.random.default_rng(3).normal(0.0, 0.1, projected.shape) + np.array([shift_px, 0.3 * shift_px])
    detected = projected + offsets
    usable = np.ones(24, bool)
    if unusable is not None:
        usable[unusable] = False
    errors = np.linalg.norm(detected - projected, axis=1)[usable]
    rms = float(np.sqrt(np.mean(errors**2)))
    return GeometryCheck(detected_px=detected, projected_px=projected, usable=usable, rms_px=rms,
                         max_px=float(errors.max()), warning=geometry_warning(rms)).to_dict()  # fmt: skip


@pytest.fixture(scope="module")
def geometry_workspace(tmp_path_factory):
    """A gallery workspace and a chart layout over its chart photograph: (workspace, chart size, projected
    centres, quads). Each test adds a newer calibration, the one the page shows."""
    workspace = build_gallery_workspace(tmp_path_factory.mktemp("gallery-geometry"))
    with Workspace(workspace) as ws:
        chart = next(row for row in ws.images.of_session(SESSION) if row.role == "chart")
        image = ws.images.get(chart.image_id)
    centres, quads = _chart_layout(image.width, image.height)
    return workspace, (image.width, image.height), centres, quads


def _calibrate(workspace, size, quads, geometry) -> None:
    """A newer calibration of the session's chart (the page shows the newest) with `quads` and `geometry` in
    its report (None: left out, as in a calibration made before the geometry check)."""
    with Workspace(workspace) as ws:
        chart = next(row for row in ws.images.of_session(SESSION) if row.role == "chart")
        report = {"matrix": np.eye(3).tolist(), "anchor_index": 18, "white_residual": 0.0, "delta_e": {"mean": 0.8},
                  "verdict": "good", "image_size": list(size), "detection": "mcc",
                  "patches": [{"index": i, "name": name, "delta_e": 0.5 + 0.01 * i} for i, name in
                              enumerate(PATCH_NAMES)]}  # fmt: skip
        if quads is not None:
            report["quads"] = quads.round(2).tolist()
        if geometry is not None:
            report["geometry"] = geometry
        ws.calibrations.add(shot_id=chart.shot_id, image_id=chart.image_id, report=report, spp=1, seconds=0.0)


def _page(workspace) -> tuple[str, dict]:
    client = TestClient(create_app(workspace))
    page = client.get(f"/s/{SESSION}/calibration")
    assert page.status_code == 200
    return page.text, client.get(f"/api/s/{SESSION}/calibration").json()


def _geometry_row(page: str) -> str:
    return re.search(r'<td id="geometry">(.*?)</td>', page, re.S).group(1)


def test_a_calibration_from_before_the_check_still_renders(geometry_workspace):
    workspace, size, _, quads = geometry_workspace
    _calibrate(workspace, size, None, None)  # neither quads nor a check: the gallery workspace's own is so too
    page, data = _page(workspace)
    assert data["geometry_check"] is None and "geometry" not in data and data["overlay"] is None
    assert "not in this calibration" in _geometry_row(page) and 'id="geometry-warning"' not in page
    _calibrate(workspace, size, quads, None)  # with quads (an overlay) but no check
    page, data = _page(workspace)
    assert data["geometry_check"] is None and page.count("<polygon ") == 24
    assert "<circle" not in page and 'id="geometry-marks"' not in page and "projected from the manifest" not in page


def test_a_passing_check_shows_its_errors_verdict_and_centres_on_the_overlay(geometry_workspace):
    workspace, size, centres, quads = geometry_workspace
    geometry = _geometry(centres, 0.4, unusable=5)
    assert geometry["rms_px"] < GEOMETRY_WARNING_PX and geometry["warning"] is None
    _calibrate(workspace, size, quads, geometry)
    page, data = _page(workspace)
    check = data["geometry_check"]
    assert check["measured"] and check["rms_px"] == geometry["rms_px"] and check["max_px"] == geometry["max_px"]
    assert check["threshold_px"] == GEOMETRY_WARNING_PX and check["patches_used"] == 23 and len(check["marks"]) == 23
    row = _geometry_row(page)
    assert f"<strong>{geometry['rms_px']:.2f} px</strong> RMS (max {geometry['max_px']:.2f} px, 23 patches)" in row
    assert "agrees with the manifest" in row and f"warning above {GEOMETRY_WARNING_PX:g} px" in row
    assert 'id="geometry-warning"' not in page and '<tr class="geometry">' in page
    # One circle (measured) and one cross (projected) per measured patch, in the photograph's pixel frame.
    marks = page.split('<g id="geometry-marks">')[1].split("</g></svg>")[0]
    assert marks.count('<circle class="measured"') == 23 and marks.count('<path class="projected"') == 23
    assert 'data-index="5"' not in marks  # the unmeasured patch has no mark
    patch = geometry["patches"][0]
    cx, cy = patch["detected_px"]
    assert f'cx="{cx:.2f}" cy="{cy:.2f}"' in marks
    px, py = patch["projected_px"]
    arm = size[0] / 90
    assert f'd="M{px - arm:.2f},{py - arm:.2f} L{px + arm:.2f},{py + arm:.2f}' in marks
    assert f"{patch['error_px']:.2f} px apart" in marks
    caption = page.split("<figcaption>")[1].split("</figcaption>")[0]
    assert '<span class="key measured">' in caption and '<span class="key projected">' in caption


def test_a_failing_check_is_a_warning_like_the_pages_others(geometry_workspace):
    workspace, size, centres, quads = geometry_workspace
    geometry = _geometry(centres, 3.0)
    assert geometry["rms_px"] > GEOMETRY_WARNING_PX and geometry["warning"]
    _calibrate(workspace, size, quads, geometry)
    page, data = _page(workspace)
    assert data["geometry_check"]["warning"] == geometry["warning"]
    warning = re.search(r'<p class="warning geometry" id="geometry-warning">Warning: (.*?)\.</p>', page, re.S)
    assert warning and "--solve-pose" in warning.group(1)
    assert '<tr class="geometry warning">' in page
    assert f"off, above the {GEOMETRY_WARNING_PX:g} px warning" in _geometry_row(page)
    assert page.count('<circle class="measured"') == 24


def test_a_check_that_could_not_be_made_says_why(geometry_workspace):
    workspace, size, _, quads = geometry_workspace
    why = "no patch of the chart could be measured (too little contrast or clipped)"
    _calibrate(workspace, size, quads, {"error": why, "rms_px": None, "max_px": None, "warning": None})
    page, data = _page(workspace)
    assert data["geometry_check"] == {"measured": False, "error": why, "warning": None, "marks": []}
    assert _geometry_row(page) == f"not measured: {why}"
    assert 'id="geometry-warning"' not in page and "<circle" not in page and page.count("<polygon ") == 24


@pytest.mark.slow  # Chromium
def test_the_marks_sit_on_the_photograph_where_the_check_put_them(geometry_workspace, browser):  # noqa: F811
    """In the browser, each patch's circle is centred on its measured centre and its cross on its projected
    one, in the photograph's pixels scaled to the figure; the legend shows both keys."""
    workspace, size, centres, quads = geometry_workspace
    geometry = _geometry(centres, 1.5)
    _calibrate(workspace, size, quads, geometry)
    server = serve(workspace)
    url = next(server)
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    errors = []
    page.on("pageerror", lambda error: errors.append(str(error)))
    page.goto(f"{url}/s/{SESSION}/calibration")
    figure = page.locator("#chart-overlay image").bounding_box()
    pixel = figure["width"] / size[0]
    for patch in (geometry["patches"][0], geometry["patches"][23]):
        for kind, key in (("circle.measured", "detected_px"), ("path.projected", "projected_px")):
            box = page.locator(f'#geometry-marks g[data-index="{patch["index"]}"] {kind}').bounding_box()
            x, y = box["x"] + box["width"] / 2 - figure["x"], box["y"] + box["height"] / 2 - figure["y"]
            assert x == pytest.approx(patch[key][0] * pixel, abs=1.5), (patch["index"], kind)
            assert y == pytest.approx(patch[key][1] * pixel, abs=1.5), (patch["index"], kind)
    assert page.locator(".chart-figure figcaption .key.measured").is_visible()
    assert page.locator(".chart-figure figcaption .key.projected").is_visible()
    assert not errors, errors
    page.close()
    next(server, None)  # the server stops
