"""The viewer's "processing" row: what ingest did to the photograph (dark frame, flat field, bracket merge,
undistortion), read from its image's recipe."""

import re

import pytest
from gallery_workspace import SESSION, build_gallery_workspace
from starlette.testclient import TestClient

from web import create_app
from web.gallery_data import processing

# An image recipe as ingest stores one for a flat-fielded, bracketed, undistorted shot (the demo's silk_01).
RECIPE = {
    "dark_raw_sha256": None,
    "flat": {"file": "flat_f8.dng", "gain_sha256": "ab" * 32, "raw_sha256": "cd" * 32},
    "bracket": [
        {"file": "silk_01_m1.dng", "exposure": {"exposure_s": 1 / 30, "f_number": 8.0, "iso": 100.0}},
        {"file": "silk_01_m2.dng", "exposure": {"exposure_s": 1 / 60, "f_number": 8.0, "iso": 100.0}},
    ],
    "undistortion": {"fx": 20920.5, "fy": 20920.5, "cx": 162.5, "cy": 117.5, "width_px": 320, "height_px": 240,
                     "k1": -110.0, "k2": 0.0, "p1": 0.0, "p2": 0.0, "k3": 0.0},
}


def test_processing_says_each_step_ingest_took():
    steps = processing(RECIPE)
    assert steps["dark"] is False and steps["flat"] == "flat_f8.dng"
    assert [m["file"] for m in steps["bracket"]] == ["silk_01_m1.dng", "silk_01_m2.dng"]
    assert steps["bracket"][0]["exposure_s"] == 1 / 30
    assert steps["undistortion"]["k1"] == -110.0 and steps["undistortion"]["width_px"] == 320


def test_processing_of_a_plain_shot_says_none_was_taken():
    steps = processing({"dark_raw_sha256": "ef" * 32, "demosaic": "half"})
    assert steps == {"dark": True, "flat": None, "bracket": [], "undistortion": None}


@pytest.mark.slow  # builds a small gallery workspace (about 10 s)
def test_the_viewer_shows_the_processing_row(tmp_path):
    workspace = build_gallery_workspace(tmp_path)
    client = TestClient(create_app(workspace))
    material = client.get(f"/s/{SESSION}/m/cotton")
    shot = re.search(rf'href="(/s/{SESSION}/shot/\d+)"', material.text).group(1)
    page = client.get(shot)
    assert page.status_code == 200
    row = re.search(r'id="config-processing">(.*?)</td>', page.text, re.S).group(1)
    assert "no flat field" in row and "one exposure" in row and "not undistorted" in row
    assert "dark frame" in row
