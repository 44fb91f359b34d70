"""The gallery over HTTP (Starlette's test client): pages, the JSON API, image serving, and its security."""

import hashlib
import io
import json
import os
import re
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
from conftest import REFERENCE, capture, gradient_scene, run_cli
from gallery_workspace import MATRIX, SESSION, SHOTS, gallery_workspace  # noqa: F401  (a fixture)
from starlette.testclient import TestClient

from catalog import Workspace
from configuration.vocabulary import MODEL_NAMES
from ingest.dng_writer import write_dng
from render_backend.models.registry import MODELS
from web import create_app, gallery_data
from web.app import url_segment

EVIL = "<script>alert(1)</script>"


@pytest.fixture(scope="module")
def client(demo_workspace):
    return TestClient(create_app(demo_workspace))


def sample_rows(workspace):
    with Workspace(workspace, read_only=True) as ws:
        return [asdict(r) for r in ws.images.of_session("demo") if r.role == "sample"]


def test_navigation_sessions_materials_configurations_shot_calibration(client, demo_workspace):
    index = client.get("/")
    assert index.status_code == 200 and 'href="/s/demo"' in index.text
    session = client.get("/s/demo")
    assert session.status_code == 200
    for material in ("silk", "cotton"):
        assert f'href="/s/demo/m/{material}"' in session.text
    assert session.text.count('<tr class="holdout">') == 2 * len(MODELS)  # one held-out row per material and model
    material = client.get("/s/demo/m/silk")
    assert material.status_code == 200 and material.text.count('class="card ') == 16  # silk's 8 + 8 shots
    assert material.text.count('<span class="back-lit">back-lit</span>') == 6
    shot_id = sample_rows(demo_workspace)[0]["shot_id"]
    shot = client.get(f"/s/demo/shot/{shot_id}")
    assert shot.status_code == 200 and shot.text.count('class="pane-canvas"') == 1 + len(MODELS)  # photo + models
    assert 'src="/static/viewer.js"' in shot.text and "http" not in shot.text.split("<body>")[1].split("/static")[0]
    calibration = client.get("/s/demo/calibration")
    assert calibration.status_code == 200 and calibration.text.count('<tr class="patch') == 24
    assert client.get("/s/nope").status_code == 404 and client.get("/s/demo/m/wool").status_code == 404
    assert client.get("/s/demo/shot/999999").status_code == 404


def test_the_api_serves_the_same_data_sorted_filtered_and_paginated(client, monkeypatch):
    materials = client.get("/api/s/demo").json()
    assert [m["name"] for m in materials["materials"]] == ["cotton", "silk"] and materials["models"] == list(MODELS)
    errors = materials["materials"][0]["errors"]["fiber"]
    assert errors["fit"]["flip"] is not None and errors["holdout"]["flip"] is not None
    by_flip = client.get("/api/s/demo/m/silk?sort=flip&order=desc").json()
    flips = [item["metrics"]["fiber"]["flip"] for item in by_flip["items"]]
    assert flips == sorted(flips, reverse=True) and len(flips) == 16
    # each card says where light and camera stood: 3 of each split's 8 shots lit from under the sample
    lit = [item["lighting"] for item in by_flip["items"]]
    assert sum(light["back_lit"] for light in lit) == 6 and all(light["back_lit"] == (light["light_deg"] < 0) for light in lit)
    assert {light["camera_deg"] for light in lit} == {54, 30}
    held_out = client.get("/api/s/demo/m/silk?split=holdout").json()
    assert {item["split"] for item in held_out["items"]} == {"holdout"} and held_out["total"] == 8
    assert client.get("/api/s/demo/m/silk?sort=colour").status_code == 400
    assert client.get("/api/s/demo/m/silk?page=x").status_code == 400
    monkeypatch.setattr(gallery_data, "PAGE_SIZE", 6)
    first, third = (client.get(f"/api/s/demo/m/silk?page={n}").json() for n in (1, 3))
    assert (first["pages"], len(first["items"]), len(third["items"])) == (3, 6, 4)
    assert {i["shot_id"] for i in first["items"]}.isdisjoint(i["shot_id"] for i in third["items"])
    assert client.get("/api/sessions").json()["sessions"][0]["name"] == "demo"
    assert len(client.get("/api/s/demo/calibration").json()["patches"]) == 24


def test_linear_images_arrive_as_half_floats_of_the_stored_values(client, demo_workspace):
    shot_id = sample_rows(demo_workspace)[0]["shot_id"]
    panes = client.get(f"/api/s/demo/shot/{shot_id}").json()["panes"]
    assert [p["key"] for p in panes] == ["photo", *MODELS]
    assert set(panes[1]["diffs"]) == {"relative", "false_colour", "flip"}
    with Workspace(demo_workspace, read_only=True) as ws:
        stored = ws.objects.get(panes[1]["object"])["RGB"]
    response = client.get(f"/objects/{panes[1]['object']}.f16")
    assert response.status_code == 200
    width, height = int(response.headers["X-Width"]), int(response.headers["X-Height"])
    assert (height, width) == stored.shape[:2]
    received = np.frombuffer(response.content, dtype="<f2").reshape(height, width, 3)
    np.testing.assert_array_equal(received, stored.astype(np.float16))
    thumbnail = client.get(f"/thumbs/{panes[0]['object']}.png?w=64")
    assert thumbnail.status_code == 200 and thumbnail.content[:8] == b"\x89PNG\r\n\x1a\n"
    assert client.get(f"/thumbs/{panes[0]['object']}.png?w=100000").status_code == 400


def test_only_catalogued_objects_are_served_by_hash(client, demo_workspace):
    shot_id = sample_rows(demo_workspace)[0]["shot_id"]
    sha = client.get(f"/api/s/demo/shot/{shot_id}").json()["panes"][0]["object"]
    attempts = [
        "/objects/../../etc/passwd",
        "/objects/..%2f..%2fcatalog.sqlite.f16",
        "/objects/%2e%2e%2f%2e%2e%2fcatalog.sqlite.f16",
        "/objects//etc/passwd.f16",
        "/objects/%2Fetc%2Fpasswd.f16",
        f"/objects/{sha.upper()}.f16",
        f"/objects/{sha[:-1]}.f16",
        f"/objects/{sha}x.f16",
        "/objects/" + "0" * 64 + ".f16",
        f"/thumbs/..%2f{sha}.png",
        "/static/../catalog.sqlite",
        "/static/%2e%2e/catalog.sqlite",
        "/static/..%2f..%2fcatalog.sqlite",
    ]
    for path in attempts:
        response = client.get(path)
        assert response.status_code == 404, (path, response.status_code)
        assert b"root:" not in response.content and b"SQLite format" not in response.content


def test_a_symlink_or_a_stray_file_in_the_store_is_refused(tmp_path, demo_workspace):
    import shutil

    workspace = tmp_path / "copy"
    shutil.copytree(demo_workspace, workspace)
    client = TestClient(create_app(workspace))
    shot_id = sample_rows(workspace)[0]["shot_id"]
    sha = client.get(f"/api/s/demo/shot/{shot_id}").json()["panes"][0]["object"]
    assert client.get(f"/objects/{sha}.f16").status_code == 200
    with Workspace(workspace, read_only=True) as ws:
        path = ws.objects.path(sha)
        stray = ws.objects.path(hashlib.sha256(b"stray").hexdigest())
    secret = tmp_path / "secret.exr"
    shutil.copy(path, secret)
    path.unlink()
    os.symlink(secret, path)  # a catalogued name that now points outside the store
    assert client.get(f"/objects/{sha}.f16").status_code == 404
    assert client.get(f"/thumbs/{sha}.png").status_code == 404
    stray.parent.mkdir(exist_ok=True)
    shutil.copy(secret, stray)  # a well-named file the catalogue never stored
    assert client.get(f"/objects/{stray.parent.name}{stray.stem}.f16").status_code == 404


def test_names_from_manifests_are_escaped(tmp_path):
    root = tmp_path / "session"
    root.mkdir()
    write_dng(root / "a.dng", capture(gradient_scene()))
    (root / "session.toml").write_text(
        f'name = "{EVIL}"\n[reference_exposure]\niso = {REFERENCE.iso}\nexposure_s = {REFERENCE.exposure_s}\n'
        f"f_number = {REFERENCE.f_number}\n[apparatus]\nsample_size_m = [0.05, 0.05]\n"
        "[camera]\nposition = [0.0, -0.3, 0.3]\ntarget = [0.0, 0.0, 0.0]\nup = [0.0, 0.0, 1.0]\nfov_deg = 20.0\n"
        '[light]\nposition = [0.2, 0.0, 0.4]\nspectrum = "D65"\n'
        f'[materials."{EVIL}"]\npreset = "silk"\n'
        f'[[shots]]\nfile = "a.dng"\nrole = "sample"\nmaterial = "{EVIL}"\nsplit = "fit"\n'
    )
    workspace = tmp_path / "workspace"
    assert run_cli("ingest", str(root), "--workspace", str(workspace)).returncode == 0
    client = TestClient(create_app(workspace))
    quoted = url_segment(EVIL)  # "/" in a name survives the server's decoding of the path
    assert "/" not in quoted and "%" not in quoted and url_segment("demo") == "demo"
    pages = ["/", f"/s/{quoted}", f"/s/{quoted}/m/{quoted}"]
    with Workspace(workspace, read_only=True) as ws:
        shot_id = ws.images.of_session(EVIL)[0].shot_id
    pages.append(f"/s/{quoted}/shot/{shot_id}")
    for page in pages:
        response = client.get(page)
        assert response.status_code == 200, page
        assert EVIL not in response.text and "&lt;script&gt;alert(1)&lt;/script&gt;" in response.text
    assert json.loads(client.get(f"/api/s/{quoted}").text)["materials"][0]["name"] == EVIL  # JSON keeps it as data


def test_no_route_changes_state_and_the_default_bind_is_local(client, demo_workspace):
    before = hashlib.sha256((demo_workspace / "catalog.sqlite").read_bytes()).hexdigest()
    shot_id = sample_rows(demo_workspace)[0]["shot_id"]
    calibration_id = client.get("/api/s/demo/calibration").json()["id"]
    routes = ["/", "/s/demo", "/s/demo/m/silk", f"/s/demo/shot/{shot_id}", "/s/demo/calibration", "/api/sessions",
              "/api/s/demo", "/api/s/demo/m/silk", f"/api/s/demo/shot/{shot_id}", "/api/s/demo/calibration",
              f"/s/demo/calibration/{calibration_id}/chart.png", f"/s/demo/calibration/{calibration_id}/report.png"]  # fmt: skip
    for route in routes:
        assert client.get(route).status_code == 200, route
        for method in ("post", "put", "delete", "patch"):
            assert getattr(client, method)(route).status_code == 405, (method, route)
    assert hashlib.sha256((demo_workspace / "catalog.sqlite").read_bytes()).hexdigest() == before
    from swatchlab.cli import build_parser

    assert build_parser().parse_args(["serve"]).host == "127.0.0.1"
    assert build_parser().parse_args(["demo"]).host == "127.0.0.1"
    # Each command keeps its own render defaults (argparse parents share actions; demo's once leaked).
    render, demo = build_parser().parse_args(["render", "s"]), build_parser().parse_args(["demo"])
    assert (render.model, render.quality, demo.model, demo.quality) == ("fiber", "standard", "all", "preview")


def test_serving_a_missing_workspace_says_what_to_do(tmp_path):
    result = run_cli("serve", "--workspace", str(tmp_path / "none"), "--port", "0")
    assert result.returncode == 1 and "no catalog.sqlite" in result.stderr and "swatchlab ingest" in result.stderr
    assert not (tmp_path / "none").exists()  # nothing was created


def an_object(client, demo_workspace) -> str:
    shot_id = sample_rows(demo_workspace)[0]["shot_id"]
    return client.get(f"/api/s/demo/shot/{shot_id}").json()["panes"][0]["object"]


def test_immutable_images_answer_a_matching_if_none_match_with_304(client, demo_workspace):
    sha = an_object(client, demo_workspace)
    for url in (f"/objects/{sha}.f16", f"/thumbs/{sha}.png?w=64"):
        first = client.get(url)
        etag = first.headers["ETag"]
        assert first.status_code == 200 and first.content and etag.startswith('"') and sha in etag
        for tags in (etag, f"W/{etag}", f'"other", {etag}', f'W/"other",W/{etag}', "*"):
            again = client.get(url, headers={"If-None-Match": tags})
            assert again.status_code == 304 and again.content == b"", (url, tags)
            assert again.headers["ETag"] == etag and "immutable" in again.headers["Cache-Control"]
        other = client.get(url, headers={"If-None-Match": '"other", W/"0"'})
        assert other.status_code == 200 and other.content == first.content and other.headers["ETag"] == etag
    # A thumbnail's tag names its width and display flag: another rendering is not "the same".
    tags = {client.get(f"/thumbs/{sha}.png?{query}").headers["ETag"] for query in ("w=64", "w=96", "w=64&display=1")}
    assert len(tags) == 3
    small = client.get(f"/thumbs/{sha}.png?w=64").headers["ETag"]
    assert client.get(f"/thumbs/{sha}.png?w=96", headers={"If-None-Match": small}).status_code == 200
    assert client.get(f"/objects/{sha}.f16", headers={"If-None-Match": small}).status_code == 200


def test_an_unknown_or_malformed_hash_is_404_whatever_if_none_match_says(client, demo_workspace):
    sha = an_object(client, demo_workspace)
    for name in ("0" * 64, sha.upper(), sha[:-1], f"..%2f{sha}"):
        for tags in ("*", f'"{name}"', f'"{name}-w160-scene"'):
            for url in (f"/objects/{name}.f16", f"/thumbs/{name}.png"):
                response = client.get(url, headers={"If-None-Match": tags})
                assert response.status_code == 404, (url, tags, response.status_code)


def test_handlers_doing_io_run_in_the_thread_pool(client, demo_workspace):
    import inspect
    import threading
    from concurrent.futures import ThreadPoolExecutor

    from starlette.routing import Route

    endpoints = [route.endpoint for route in client.app.routes if isinstance(route, Route)]
    assert len(endpoints) == 14 and not any(inspect.iscoroutinefunction(e) for e in endpoints)
    sha = an_object(client, demo_workspace)
    app = create_app(demo_workspace)
    assert app.state.thumbnail is not client.app.state.thumbnail  # each app its own cache
    entered, release = threading.Event(), threading.Event()

    def slow_thumbnail(sha, width, display):
        entered.set()
        release.wait(10)
        return b"png"

    app.state.thumbnail = slow_thumbnail
    with TestClient(app) as shared, ThreadPoolExecutor(1) as pool:  # one event loop serves both requests
        slow = pool.submit(shared.get, f"/thumbs/{sha}.png?w=32")
        assert entered.wait(10)
        assert shared.get("/static/gallery.css").status_code == 200
        assert not slow.done()  # the static file came while the thumbnail was still being made
        release.set()
        assert slow.result(timeout=10).content == b"png"


def test_the_viewer_takes_the_error_images_from_the_vocabulary(client, demo_workspace):
    from configuration.vocabulary import DISPLAY_REFERRED_IMAGES, ERROR_IMAGES

    page = client.get(f"/s/demo/shot/{sample_rows(demo_workspace)[0]['shot_id']}").text
    assert f"data-error-images='{json.dumps(list(ERROR_IMAGES))}'" in page
    assert f"data-display-referred='{json.dumps(list(DISPLAY_REFERRED_IMAGES))}'" in page
    assert all(f'<option value="{name}">' in page for name in ERROR_IMAGES)
    viewer = client.get("/static/viewer.js").text
    assert all(f'"{name}"' not in viewer for name in ERROR_IMAGES)  # no copy of the list in the script


def test_the_calibration_page_shows_the_matrix_quads_swatches_and_the_constraints_cost(client):
    data = client.get("/api/s/demo/calibration").json()
    assert data["objective"] == "ciede2000" and data["report_available"] is True
    assert data["constraint_cost"] == pytest.approx(data["delta_e"]["mean"] - data["unconstrained"]["delta_e"]["mean"])
    worst = sorted((p for p in data["swatches"] if p["worst"]), key=lambda p: p["worst"])
    measured = sorted((p["delta_e"] for p in data["patches"] if p["delta_e"] is not None), reverse=True)
    assert [p["delta_e"] for p in worst] == measured[: gallery_data.WORST_PATCHES]
    assert all(p["photo_colour"].startswith("#") and len(p["render_colour"]) == 7 for p in data["swatches"])
    overlay = data["overlay"]
    assert (overlay["width"], overlay["height"]) == (data["chart_width"], data["chart_height"])
    assert len(overlay["polygons"]) == 24 and {q["kind"] for q in overlay["polygons"]} <= {"fitted", "worst", "excluded"}
    page = client.get("/s/demo/calibration").text
    assert page.count('<tr class="matrix-row">') == 3 and page.count('<td class="value">') == 9
    assert f'{data["matrix"][0][0]:.5f}' in page
    assert f'<span id="white-residual">{data["white_residual"]:.1e}</span>' in page  # not 20 digits
    assert page.count("<polygon ") == 24 and page.count('class="quad worst"') == gallery_data.WORST_PATCHES
    assert page.count('data-worst="') == gallery_data.WORST_PATCHES
    assert f"<strong>{data['constraint_cost']:.2f}</strong> mean ΔE00" in page
    assert "OpenCV&#39;s MCC detector" in page and "BabelColor Average" in page and "32 spp" in page
    assert "white 9.5 (patch 18)" in page
    assert f'href="/s/demo/calibration/{data["id"]}/report.png"' in page
    assert f'href="/s/demo/calibration/{data["id"]}/chart.png"' in page
    assert "http" not in page.split("<body>")[1]  # nothing from outside


def test_a_calibrations_pictures_are_served_by_its_id(client, demo_workspace):
    data = client.get("/api/s/demo/calibration").json()
    base = f"/s/demo/calibration/{data['id']}"
    report = client.get(f"{base}/report.png")
    assert report.status_code == 200 and report.headers["content-type"] == "image/png"
    assert report.content == Path(data["report_png"]).read_bytes()
    assert report.headers["X-Content-Type-Options"] == "nosniff"
    again = client.get(f"{base}/report.png", headers={"If-None-Match": report.headers["ETag"]})
    assert again.status_code == 304 and again.content == b""
    chart = client.get(f"{base}/chart.png")
    assert chart.status_code == 200 and chart.content[:8] == b"\x89PNG\r\n\x1a\n" and "immutable" in chart.headers[
        "Cache-Control"]  # fmt: skip
    from PIL import Image

    assert Image.open(io.BytesIO(chart.content)).size == (data["chart_width"], data["chart_height"])
    assert client.get(f"{base}/chart.png", headers={"If-None-Match": chart.headers["ETag"]}).status_code == 304
    assert client.get(f"{base}/chart.png?w=4").status_code == 400
    assert client.get(f"{base}/chart.png?w=x").status_code == 400
    for path in (f"/s/demo/calibration/{data['id'] + 1000}/report.png", f"/s/nope/calibration/{data['id']}/chart.png",
                 "/s/demo/calibration/x/report.png", "/s/demo/calibration/" + "9" * 25 + "/chart.png",
                 f"{base}/../../catalog.sqlite", f"{base}/report.png/..%2f..%2fcatalog.sqlite"):  # fmt: skip
        response = client.get(path)
        assert response.status_code == 404, (path, response.status_code)
        assert b"SQLite format" not in response.content


def test_only_a_report_png_in_the_workspaces_reports_is_served(tmp_path):
    """`calibration_report_file`: the catalogue's path, when it is a plain .png directly in reports/."""
    root = tmp_path / "workspace"
    with Workspace(root) as workspace:
        reports = root / "reports"
        reports.mkdir()
        (reports / "calibration-s-1.png").write_bytes(b"png")
        (reports / "notes.txt").write_text("x")
        outside = tmp_path / "outside.png"
        outside.write_bytes(b"secret")
        (reports / "link.png").symlink_to(outside)
        (reports / "sub").mkdir()
        (reports / "sub" / "deep.png").write_bytes(b"png")

        def served(named):
            return gallery_data.calibration_report_file(workspace, {"report_png": named})

        assert served(str((reports / "calibration-s-1.png").absolute())) == reports / "calibration-s-1.png"
        assert served("reports/calibration-s-1.png") == reports / "calibration-s-1.png"
        # Moved since: the name is looked up in this workspace's reports/.
        assert served("/elsewhere/old-workspace/reports/calibration-s-1.png") == reports / "calibration-s-1.png"
        refused = [None, "", 3, str(outside), str(reports / "link.png"), str(reports / "notes.txt"),
                   str(reports / "sub" / "deep.png"), str(reports / ".." / "catalog.sqlite"),
                   str(reports / ".." / "reports" / ".." / "outside.png"), str(reports / "missing.png"),
                   str(tmp_path / "calibration-s-1.png"), "../outside.png", str(reports)]  # fmt: skip
        for named in refused:
            assert served(named) is None, named
    # A reports/ that is itself a link elsewhere serves nothing.
    other = tmp_path / "other"
    (other / "reports").mkdir(parents=True)
    (other / "reports" / "r.png").write_bytes(b"png")
    with Workspace(other) as workspace:
        (other / "reports").rename(other / "real")
        (other / "reports").symlink_to(other / "real")
        assert gallery_data.calibration_report_file(workspace, {"report_png": str(other / "reports" / "r.png")}) is None


def test_every_metric_of_the_vocabulary_is_shown_labelled_and_sortable(client):
    """The yarn-scale metrics beside the pixel ones: headed by their labels (meaning and direction on hover) on the
    session and shot pages, offered by the material page's sort, and sorted by the API with missing values last."""
    from configuration.vocabulary import METRICS

    session = client.get("/s/demo").text
    shot_id = client.get("/api/s/demo/m/cotton").json()["items"][0]["shot_id"]
    shot = client.get(f"/s/demo/shot/{shot_id}").text
    for name, metric in METRICS.items():
        direction = "lower" if metric.lower_is_better else "higher"
        head = f'data-metric="{name}" title="{html_escape(metric.meaning)} ({direction} is better)">{html_escape(metric.label)}<'
        assert head in session and head in shot
        assert f'<option value="{name}"' in client.get(f"/s/demo/m/cotton?sort={name}").text
        items = client.get(f"/api/s/demo/m/cotton?sort={name}&model=fiber").json()["items"]
        values = [item["metrics"]["fiber"][name] for item in items]
        # Missing values last: the spectrum distance is missing where a render's noise drowns every band, as a
        # firefly of the suite's 16 spp renders did once (cotton_02's fiber render at noise 10.8 per value, 24 Dec)
        known = [value for value in values if value is not None]
        assert len(known) >= len(values) - 2 and values == known + [None] * (len(values) - len(known))
        assert known == sorted(known)
    # A cotton yarn is 7.3 pixels in the suite's half-size demo (the macro framing resolves the weave): every new
    # metric is there.
    panes = client.get(f"/api/s/demo/shot/{shot_id}").json()["panes"]
    for pane in panes[1:]:
        assert pane["render"]["yarn_scale_px"] == pytest.approx(7.30, abs=0.01)
        assert all(pane["metrics"][name] is not None for name in ("yarn_scale_error", "histogram_distance",
                                                                   "spectrum_distance"))  # fmt: skip


# -- the small gallery workspace (tests/gallery_workspace.py): legends, directions, thumbnails, configuration, fits --


@pytest.fixture(scope="module")
def small(gallery_workspace):  # noqa: F811
    return TestClient(create_app(gallery_workspace))


def _srgb_to_linear(encoded: np.ndarray) -> np.ndarray:
    v = np.asarray(encoded, dtype=np.float64) / 255
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def test_each_legend_is_the_colour_scale_compare_draws_its_error_image_with():
    """The legend's colour bar, sampled at its positions, against `compare`'s own error images of photographs
    and renders made to have exactly those errors; beyond the scale's ends the image saturates to the end colours."""
    from compare.error_images import error_images
    from configuration.vocabulary import ERROR_IMAGE_SCALES, ERROR_IMAGES
    from web.images import LEGEND_SAMPLES, legend_colours

    assert set(ERROR_IMAGE_SCALES) == set(ERROR_IMAGES)
    positions = np.linspace(0.0, 1.0, LEGEND_SAMPLES)
    false_colour, flip = ERROR_IMAGE_SCALES["false_colour"], ERROR_IMAGE_SCALES["flip"]
    signed = false_colour.low + positions * (false_colour.high - false_colour.low)
    beyond = np.array([false_colour.low - 0.3, false_colour.high + 0.7])  # saturate
    errors = np.concatenate([signed, beyond])
    photo = np.full((1, errors.size, 3), 0.5)
    render = photo * (1 + errors)[None, :, None]  # the same relative error in every channel, so in luminance
    flip_error = np.concatenate([flip.low + positions * (flip.high - flip.low), [flip.high + 1.0, flip.low - 1.0]])
    maps = error_images(photo, render, np.ones((1, errors.size), bool), flip_error[None, :], epsilon=1e-9)
    for name, drawn in (("false_colour", maps["false_colour"][0]), ("flip", maps["flip"][0])):
        bar = np.array(legend_colours(name))
        assert bar.shape == (LEGEND_SAMPLES, 3)
        shown = np.round(drawn.astype(np.float64) * 255)  # as the viewer paints a display-referred image
        np.testing.assert_allclose(shown[:LEGEND_SAMPLES], bar, atol=1)
        np.testing.assert_allclose(shown[LEGEND_SAMPLES:], bar[[0, -1]] if name == "false_colour" else bar[[-1, 0]],
                                   atol=1)  # fmt: skip
    assert not np.allclose(legend_colours("false_colour")[0], legend_colours("false_colour")[-1])
    assert legend_colours("relative") is None  # linear: the viewer draws its bar through the exposure


def test_every_page_heads_each_metric_with_its_direction_and_meaning(small):
    """Session, material (table, sort menu, cards) and shot pages: every metric of the vocabulary, its label, an
    arrow for its direction, and on hover its meaning with the direction in words."""
    from configuration.vocabulary import METRICS

    shot_id = small.get(f"/api/s/{SESSION}/m/cotton").json()["items"][0]["shot_id"]
    pages = {"session": f"/s/{SESSION}", "material": f"/s/{SESSION}/m/cotton", "shot": f"/s/{SESSION}/shot/{shot_id}"}
    for page, url in pages.items():
        html = small.get(url).text
        heads = dict(re.findall(r'<th class="metric" data-metric="([a-z_]+)" title="([^"]*)">', html))
        assert set(heads) == set(METRICS), page
        for name, metric in METRICS.items():
            words = "lower is better" if metric.lower_is_better else "higher is better"
            arrow = "↓" if metric.lower_is_better else "↑"
            assert heads[name] == html_escape(f"{metric.meaning} ({words})"), (page, name)
            label = re.search(rf'data-metric="{name}" title="[^"]*">(?:<a [^>]*>)?([^<]*)(?:</a>)?'
                              rf'<span class="direction" aria-label="{words}">{arrow}</span>', html)  # fmt: skip
            assert label and label.group(1) == html_escape(metric.label), (page, name)
    material = small.get(pages["material"] + "?sort=ssim").text
    for name, metric in METRICS.items():
        words = "lower is better" if metric.lower_is_better else "higher is better"
        assert f'<option value="{name}" title="{html_escape(metric.meaning)}">{html_escape(metric.label)} ({words})' \
               f"</option>" in material.replace(" selected", "")  # fmt: skip
    card = re.search(r'<span class="metric" title="([^"]*)">([^<]*)</span>', material)
    assert card.group(1) == html_escape(f"{METRICS['ssim'].meaning} (higher is better)") and "↑" in card.group(2)


def html_escape(text: str) -> str:
    import html

    return html.escape(text, quote=True).replace("&#x27;", "&#39;")


def _table_rows(html: str) -> list[str]:
    body = re.search(r'<table class="metrics" id="configuration-table">.*?<tbody>(.*?)</tbody>', html, re.S).group(1)
    return re.findall(r'<tr class="(fit|holdout)" data-shot="(\d+)">', body)


def test_the_configuration_table_sorts_by_every_metric_best_first_and_filters_by_split(small):
    """Each metric's heading links to the table sorted by it, best first (ascending where lower is better), and
    again reversed; the rows are the API's, in the order of their values; a split shows only its shots."""
    from configuration.vocabulary import METRICS

    base = f"/s/{SESSION}/m/cotton"
    for name, metric in METRICS.items():
        first = small.get(f"{base}?model=volume-bcsdf").text
        link = re.search(rf'data-metric="{name}" title="[^"]*"><a href="([^"]*)">', first).group(1).replace("&amp;", "&")
        best_first = "order=asc" if metric.lower_is_better else "order=desc"
        assert f"sort={name}" in link and best_first in link and "model=volume-bcsdf" in link
        sorted_page = small.get(base + link).text
        api = small.get(f"/api/s/{SESSION}/m/cotton" + link).json()
        values = [item["metrics"]["volume-bcsdf"][name] for item in api["items"]]
        assert None not in values and values == sorted(values, reverse=not metric.lower_is_better), name
        assert [int(shot) for _, shot in _table_rows(sorted_page)] == [item["shot_id"] for item in api["items"]]
        again = re.search(rf'data-metric="{name}" title="[^"]*"><a href="([^"]*)">', sorted_page).group(1)
        assert ("order=desc" if metric.lower_is_better else "order=asc") in again  # a second click reverses
    held_out = small.get(f"{base}?split=holdout&sort=spectrum_distance").text
    assert {split for split, _ in _table_rows(held_out)} == {"holdout"}
    assert len(_table_rows(held_out)) == sum(1 for s in SHOTS if s[1] == "cotton" and s[2] == "holdout")


def test_thumbnails_are_the_viewers_calibrated_photograph_at_the_viewers_exposure(small, gallery_workspace):  # noqa: F811
    """The grid's and the session's thumbnail of a shot is the object the viewer shows (the photograph with the
    calibration's matrix applied), exposed as the viewer opens it (its 99th percentile of luminance white)."""
    from PIL import Image

    from web.images import auto_exposure_ev

    configurations = small.get(f"/api/s/{SESSION}/m/cotton").json()["items"]
    with Workspace(gallery_workspace, read_only=True) as ws:
        raw = {r.shot_id: ws.objects.get(r.object_sha256)["RGB"] for r in ws.images.of_session(SESSION)}
        for item in configurations:
            shot = small.get(f"/api/s/{SESSION}/shot/{item['shot_id']}").json()
            assert item["photo"] == shot["panes"][0]["object"] and item["calibrated"] is True
            photo = ws.objects.get(item["photo"])["RGB"].astype(np.float64)
            np.testing.assert_allclose(photo, raw[item["shot_id"]] @ MATRIX.T, rtol=1e-5, atol=1e-6)
            ev = shot["auto_ev"]
            assert ev == auto_exposure_ev(photo) and round(ev * 10) == pytest.approx(ev * 10)
            luminance = photo.reshape(-1, 3) @ np.array([0.2126, 0.7152, 0.0722])
            assert np.percentile(luminance, 99) * 2**ev == pytest.approx(1.0, abs=0.04)  # white, to 0.05 EV
            png = small.get(f"/thumbs/{item['photo']}.png?w={photo.shape[1] // 2}")
            thumb = _srgb_to_linear(np.asarray(Image.open(io.BytesIO(png.content)).convert("RGB")))
            expected = np.minimum(photo * 2**ev, 1.0).reshape(-1, 3).mean(axis=0)
            np.testing.assert_allclose(thumb.reshape(-1, 3).mean(axis=0), expected, rtol=0.02)
    session = small.get(f"/api/s/{SESSION}").json()
    assert session["materials"][0]["thumbnail"] == configurations[0]["photo"]
    assert auto_exposure_ev(np.zeros((4, 4, 3))) == 0.0 and auto_exposure_ev(np.full((4, 4, 3), 2.0**-20)) == 16.0


def test_the_viewer_page_says_the_shots_configuration_and_exposure(small):
    for file, material, split, exposure, light in SHOTS:
        item = next(i for i in small.get(f"/api/s/{SESSION}/m/{material}").json()["items"] if i["file"] == file)
        html = small.get(f"/s/{SESSION}/shot/{item['shot_id']}").text
        facts = dict(re.findall(r'<td id="config-([a-z]+)">(.*?)</td>', html, re.S))
        assert facts["split"].startswith("held out" if split == "holdout" else "fit")
        assert "at (0.000, -0.120, 0.120) m, looking at (0.000, 0.000, 0.000) m" in facts["camera"]
        assert "field of view 3.00°" in facts["camera"]
        assert f"at ({light[0]:.3f}, {light[1]:.3f}, {light[2]:.3f}) m; 2 W/sr" in facts["light"]
        assert "D65" in facts["light"] and facts["sample"] == "size 50 × 50 mm; rotation 0°"
        shutter = f"1/{round(1 / exposure.exposure_s)} s"
        assert facts["exposure"].startswith(f"ISO {exposure.iso}, {shutter}, f/{exposure.f_number:g};"), facts
        scale = (REFERENCE.iso / exposure.iso) * (REFERENCE.exposure_s / exposure.exposure_s) * (
            exposure.f_number / REFERENCE.f_number) ** 2  # fmt: skip
        assert f"normalised ×{scale:.4g}" in facts["exposure"]


def test_the_viewer_marks_renders_that_are_more_noise_than_texture(small, gallery_workspace, tmp_path):  # noqa: F811
    """Each model's row carries its render's recorded noise; a render above `SPECKLE_NOISE` is marked, and a note
    under the table names it and the command that renders it to a lower noise."""
    import shutil
    import sqlite3

    item = small.get(f"/api/s/{SESSION}/m/cotton").json()["items"][0]
    quiet = small.get(f"/s/{SESSION}/shot/{item['shot_id']}").text
    assert "<th title=\"the render's Monte Carlo noise" in quiet and 'id="speckle-note"' not in quiet
    copy = tmp_path / "workspace"
    shutil.copytree(gallery_workspace, copy)
    with sqlite3.connect(copy / "catalog.sqlite") as db:
        db.execute("UPDATE renders SET noise = 0.83 WHERE model = 'fiber'")
        db.execute("UPDATE renders SET noise = 0.31 WHERE model = 'volume-bcsdf'")
    html = TestClient(create_app(copy)).get(f"/s/{SESSION}/shot/{item['shot_id']}").text
    rows = dict(re.findall(r"<tr><td>([a-z-]+)</td>(.*?)</tr>", html, re.S))
    assert '<td class="speckle">0.83</td>' in rows["fiber"] and "<td>0.31</td>" in rows["volume-bcsdf"]
    (note,) = re.findall(r'<p class="warning" id="speckle-note">(.*?)</p>', html, re.S)
    assert note.startswith(f"fiber: noise above {gallery_data.SPECKLE_NOISE} of the mean") and "volume" not in note
    assert f"swatchlab render {SESSION} --model M --target-noise 0.2" in note


def test_the_viewer_gives_each_renders_weave_period_and_marks_one_off_the_photographs(small, gallery_workspace, tmp_path):  # noqa: F811
    """The weave period column: each render's, the photograph's in the heading; a render more than
    `PERIOD_TOLERANCE` off it is marked, and a note names it."""
    import shutil
    import sqlite3

    item = small.get(f"/api/s/{SESSION}/m/cotton").json()["items"][0]
    copy = tmp_path / "workspace"
    shutil.copytree(gallery_workspace, copy)
    with sqlite3.connect(copy / "catalog.sqlite") as db:
        db.execute("UPDATE comparisons SET photo_period_px = 7.5, render_period_px = 7.0 WHERE model = 'fiber'")
        db.execute("UPDATE comparisons SET photo_period_px = 7.5, render_period_px = 10.0 WHERE model = 'microflake'")
        db.execute("UPDATE comparisons SET photo_period_px = 7.5, render_period_px = NULL WHERE model = 'volume-bcsdf'")
        db.execute("UPDATE comparisons SET weave_direction_deg = 90.0")
    html = TestClient(create_app(copy)).get(f"/s/{SESSION}/shot/{item['shot_id']}").text
    assert "weave px</th>" in html and "(90° from the image's x axis; the photograph's period there: 7.5 px)" in html
    rows = dict(re.findall(r"<tr><td>([a-z-]+)</td>(.*?)</tr>", html, re.S))
    assert rows["fiber"].rstrip().endswith("<td>7</td>") and '<td class="off-period">10</td>' in rows["microflake"]
    (note,) = re.findall(r'<p class="note" id="period-note">(.*?)</p>', html, re.S)
    assert note.startswith("microflake: along the photograph's strongest direction (90°), the render's weave period"
                           " is more than 20 % off the photograph's 7.5 px")  # fmt: skip
    assert "volume-bcsdf" not in note and "<td>–</td></tr>" in rows["volume-bcsdf"] + "</tr>"  # unknown: not marked


def test_every_page_of_the_session_says_what_the_background_refinement_has_done(small, gallery_workspace, tmp_path):  # noqa: F811
    """No refinement, no line. While one runs (`catalog.refinement_status`, as `swatchlab demo` writes it) the
    session, material and shot pages say which models are quieter already, which one is at work and which
    come next; finished and stopped say so, a stopped one with the commands that go on with it."""
    import shutil

    from catalog.refinement_status import write_status

    item = small.get(f"/api/s/{SESSION}/m/cotton").json()["items"][0]
    pages = (f"/s/{SESSION}", f"/s/{SESSION}/m/cotton", f"/s/{SESSION}/shot/{item['shot_id']}")
    assert all('id="refinement"' not in small.get(page).text for page in pages)
    copy = tmp_path / "workspace"
    shutil.copytree(gallery_workspace, copy)
    client = TestClient(create_app(copy))
    status = {"state": "running", "target_noise": 0.2, "max_seconds": 30, "models": list(MODEL_NAMES),
              "done": ["fiber"], "current": "volume-bcsdf", "step": "render"}  # fmt: skip
    write_status(copy, SESSION, status)
    for page in pages:
        (line,) = re.findall(r'<p class="note refinement running" id="refinement">(.*?)</p>', client.get(page).text, re.S)
        assert "noise is at most 0.2 of the mean per value (at most 30 s a render)" in line
        assert "Done: fiber." in line and "At work: volume-bcsdf (rendering)." in line and "Then: microflake." in line
    write_status(copy, SESSION, {**status, "state": "finished", "done": list(MODEL_NAMES), "current": None})
    (line,) = re.findall(r'<p class="note refinement finished" id="refinement">(.*?)</p>', client.get(pages[2]).text, re.S)
    assert line.strip().startswith("Refined: fiber, volume-bcsdf, microflake rendered again")
    # With a second pass: said while running, its models "again" in the queue, each model once when finished.
    again = [f"{m} again" for m in MODEL_NAMES]
    second = {**status, "second_pass_seconds": 120, "models": [*MODEL_NAMES, *again], "done": [*MODEL_NAMES],
              "current": "fiber again"}  # fmt: skip
    write_status(copy, SESSION, second)
    (line,) = re.findall(r'<p class="note refinement running" id="refinement">(.*?)</p>', client.get(pages[0]).text, re.S)
    assert '(at most 30 s a render; then, "again", those still above it at most 120 s a render)' in line
    assert "At work: fiber again (rendering)." in line and "Then: volume-bcsdf again, microflake again." in line
    write_status(copy, SESSION, {**second, "state": "finished", "done": [*MODEL_NAMES, *again], "current": None})
    (line,) = re.findall(r'<p class="note refinement finished" id="refinement">(.*?)</p>', client.get(pages[2]).text, re.S)
    assert line.strip().startswith("Refined: fiber, volume-bcsdf, microflake rendered again") and "120 s for" in line
    write_status(copy, SESSION, {**status, "state": "stopped", "current": None})
    (line,) = re.findall(r'<p class="note refinement stopped" id="refinement">(.*?)</p>', client.get(pages[0]).text, re.S)
    assert "stopped after fiber" in line and f"swatchlab render {SESSION} --model M --target-noise 0.2" in line
    assert "the others show the renders they had" in line  # a first pass's, or the demo's own
    (copy / "refinement" / f"{SESSION}.json").write_text("{half a file")  # unreadable: no line, no error
    assert 'id="refinement"' not in client.get(pages[0]).text


def test_the_material_page_shows_each_models_newest_fit_with_its_bounds_and_errors(small, gallery_workspace, tmp_path):  # noqa: F811
    """Per model its newest fit: the parameters (a value at an end of its domain said so), and the mean of its
    per-shot errors on fit and held-out shots, recomputed here from the stored renders and photographs."""
    import shutil

    from catalog import FitRecord
    from configuration import FIBER_PARAMETER_DOMAIN
    from configuration.sample_region import sample_region_mask

    data = small.get(f"/api/s/{SESSION}/m/cotton").json()
    assert [fit["model"] for fit in data["fits"]] == ["fiber", "volume-bcsdf"]
    html = small.get(f"/s/{SESSION}/m/cotton").text
    sections = dict(re.findall(r'<section class="fit-summary" data-model="([a-z-]+)">(.*?)</section>', html, re.S))
    assert set(sections) == {"fiber", "volume-bcsdf"}
    bound_rows = re.findall(r'<tr class="parameter at-bound" data-parameter="([a-z_]+)">.*?ended at its (\w+) bound',
                            sections["fiber"], re.S)  # fmt: skip
    assert bound_rows == [("beta_tt_deg", "upper")] and f"[{FIBER_PARAMETER_DOMAIN['beta_tt_deg'][0]:g}, 45]" in \
        sections["fiber"]  # fmt: skip
    assert "at-bound" not in sections["volume-bcsdf"]
    with Workspace(gallery_workspace, read_only=True) as ws:
        photos = {c.shot_id: c.photo_sha256 for c in ws.comparisons.of_session(SESSION)}
        rows = {r.shot_id: r for r in ws.images.of_session(SESSION)}
        for fit in data["fits"]:
            per_split = {}
            for evaluation in ws.fits.evaluations(fit["id"]):
                photo = ws.objects.get(photos[evaluation.shot_id])["RGB"].astype(np.float64)
                render = ws.objects.get(evaluation.render_sha256)["RGB"].astype(np.float64)
                row = rows[evaluation.shot_id]
                usable = sample_region_mask(row.configuration, (row.width, row.height))
                per_split.setdefault(evaluation.split, []).append(np.sqrt(((render - photo)[usable] ** 2).mean()))
            for split, rmse in per_split.items():
                assert fit["errors"][split]["shots"] == len(rmse)
                assert fit["errors"][split]["rmse"] == pytest.approx(np.mean(rmse), rel=1e-5)
                assert f"<td>{fit['errors'][split]['rmse']:.3g}</td>" in sections[fit["model"]]
    # Silk's fits stored what ended at a bound (the fit's own figure, per channel) and which parameters they moved:
    # its microflake fit moved only its own two, and held the fiber parameters at their starting values.
    silk = dict(re.findall(r'<section class="fit-summary" data-model="([a-z-]+)">(.*?)</section>',
                           small.get(f"/s/{SESSION}/m/silk").text, re.S))  # fmt: skip
    assert list(silk) == ["fiber", "microflake"]
    assert re.findall(r'<tr class="parameter at-bound" data-parameter="([a-z_]+)">.*?<span class="at-bound">(.*?)</span>',
                      silk["fiber"], re.S) == [
        ("c_tt", "B: ended at its lower bound")]  # fmt: skip
    held = re.findall(r'<tr class="parameter held" data-parameter="([a-z_]+)"', silk["microflake"])
    assert held == list(FIBER_PARAMETER_DOMAIN) and "at-bound" not in silk["microflake"]
    assert re.search(r'data-parameter="sggx_sigma"><td>sggx_sigma</td><td>0.3</td>\s*<td>–</td>', silk["microflake"])
    assert '<p class="warning fit-warning">the photographs hardly constrain sggx_sigma' in silk["microflake"]
    assert '<p class="warning fit-warning">c_tt[b] ended at its lower bound</p>' in silk["fiber"]  # the fit's words
    # A newer fit of a model replaces the older on the page: here one whose beta_TT left the bound.
    copy = tmp_path / "copy"
    shutil.copytree(gallery_workspace, copy)
    with Workspace(copy) as ws:
        old = ws.fits.newest_of_each_model(SESSION, "cotton")[0]
        moved = {**old.parameters, "beta_tt_deg": 30.0}
        newer = ws.fits.add(FitRecord(session=SESSION, material="cotton", model="fiber", calibration_id=None,
                                      parameters=moved, initial=old.parameters, settings={}, history={}, loss=old.loss,
                                      iterations=1, seconds=0.0, variant="synthetic", plot=None), [])  # fmt: skip
    page = TestClient(create_app(copy)).get(f"/s/{SESSION}/m/cotton").text
    assert f"fit {newer}:" in page and f"fit {old.id}:" not in page and "ended at its" not in page


def test_the_gallery_datas_doctests_hold():
    """`gallery_data`'s examples (a card's lighting) are part of its docs; the suite's doctest collection (tests and
    calib) does not reach the web package."""
    import doctest

    failures, tried = doctest.testmod(gallery_data)
    assert tried >= 4 and failures == 0
