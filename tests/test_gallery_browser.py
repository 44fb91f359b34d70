"""The gallery in a real browser: Debian's Chromium driven by Playwright against `swatchlab serve`'s app.

Screenshots go to test-output/browser/ (or $SWATCHLAB_TEST_OUTPUT/browser/).
"""

import math
import os
import shutil
import socket
import threading
import time
from pathlib import Path

import pytest
from gallery_workspace import SESSION, gallery_workspace  # noqa: F401  (a fixture)

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
OUTPUT = Path(os.environ.get("SWATCHLAB_TEST_OUTPUT", Path(__file__).parent.parent / "test-output")) / "browser"


def serve(workspace):
    """`swatchlab serve`'s app for `workspace` on a free local port, in a thread: yields its URL."""
    import uvicorn

    from web import create_app

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    server = uvicorn.Server(
        uvicorn.Config(create_app(workspace), host="127.0.0.1", port=port, log_level="warning")
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        assert time.monotonic() < deadline, "the gallery did not start"
        time.sleep(0.05)
    yield f"http://127.0.0.1:{port}"
    server.should_exit = True
    thread.join(timeout=10)


@pytest.fixture(scope="module")
def gallery(demo_workspace):
    yield from serve(demo_workspace)


@pytest.fixture(scope="module")
def small_gallery(gallery_workspace):  # noqa: F811
    yield from serve(gallery_workspace)


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    assert Path(CHROMIUM).exists(), "Chromium is missing: apt-get install chromium (make test does it)"
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        yield browser
        browser.close()


PIXELS_JS = """([selector, points]) => {
  const canvas = document.querySelector(selector);
  const context = canvas.getContext('2d');
  return points.map(([x, y]) => Array.from(context.getImageData(x, y, 1, 1).data.slice(0, 3)));
}"""


def linear(value: float) -> float:
    v = value / 255
    return v / 12.92 if v <= 0.04045 else ((v + 0.055) / 1.055) ** 2.4


def grid(width: int, height: int, n: int = 12):
    return [[int(width * (i + 0.5) / n), int(height * (j + 0.5) / n)] for i in range(n) for j in range(n)]


def test_browse_expose_flip_compare_and_zoom(gallery, browser):
    OUTPUT.mkdir(parents=True, exist_ok=True)
    page = browser.new_page(viewport={"width": 1400, "height": 1100})
    errors = []
    page.on("pageerror", lambda error: errors.append(str(error)))
    page.goto(gallery + "/")
    page.click("text=demo")
    page.wait_for_selector("section.material")
    page.screenshot(path=str(OUTPUT / "1-session.png"), full_page=True)
    page.click("h2 >> text=silk")
    page.wait_for_selector("#configurations .card")
    assert page.locator("#configurations .card").count() == 16  # silk's 8 fit and 8 held-out shots
    page.screenshot(path=str(OUTPUT / "2-material.png"), full_page=True)
    page.locator("#configurations .card").first.click()
    page.wait_for_selector('#viewer[data-ready="1"]', timeout=30000)
    from render_backend.models.registry import MODELS

    assert page.locator(".pane-canvas").count() == 1 + len(MODELS)
    page.screenshot(path=str(OUTPUT / "3-viewer.png"), full_page=True)

    # Exposure: +1 EV (E twice) doubles every unclipped pixel's linear value.
    points = grid(720, 540)
    before = page.evaluate(PIXELS_JS, ["#large", points])
    ev_before = float(page.get_attribute("#viewer", "data-ev"))
    page.keyboard.press("e")
    page.keyboard.press("e")
    assert float(page.get_attribute("#viewer", "data-ev")) == pytest.approx(ev_before + 1.0)
    after = page.evaluate(PIXELS_JS, ["#large", points])
    ratios = [linear(a) / linear(b) for pb, pa in zip(before, after, strict=True) for b, a in zip(pb, pa, strict=True)
              if b >= 40 and a <= 230]  # fmt: skip
    assert len(ratios) > 20
    ratios.sort()
    median = ratios[len(ratios) // 2]
    print(f"exposure +1 EV: median ratio {median:.3f} over {len(ratios)} channel values")
    assert median == pytest.approx(2.0, rel=0.04)
    # The slider is the same control: dragging it back restores the first picture.
    page.fill("#exposure", f"{ev_before}")
    page.dispatch_event("#exposure", "input")
    assert page.evaluate(PIXELS_JS, ["#large", points]) == before

    # Key 2: the large view switches from the photograph to the fiber render.
    assert page.get_attribute("#large", "data-pane") == "photo"
    page.keyboard.press("2")
    assert page.get_attribute("#large", "data-pane") == "fiber"
    assert "fiber" in page.inner_text("#large-label")
    render_pixels = page.evaluate(PIXELS_JS, ["#large", points])
    assert render_pixels != before
    page.screenshot(path=str(OUTPUT / "4-render.png"), full_page=True)

    # Difference mode: D, then false colour from the menu; the large view shows the error image.
    page.keyboard.press("d")
    assert page.get_attribute("#viewer", "data-diff") == "relative"
    relative_pixels = page.evaluate(PIXELS_JS, ["#large", points])
    assert relative_pixels != render_pixels
    page.select_option("#diff", "false_colour")
    assert page.get_attribute("#viewer", "data-diff") == "false_colour"
    false_colour = page.evaluate(PIXELS_JS, ["#large", points])
    assert false_colour != relative_pixels
    page.screenshot(path=str(OUTPUT / "5-false-colour.png"), full_page=True)
    page.select_option("#diff", "")

    # Zoom one pane: every pane and the large view follow.
    second_before = page.evaluate(PIXELS_JS, [".pane-canvas[data-index='1']", grid(240, 180)])
    box = page.locator(".pane-canvas[data-index='0']").bounding_box()
    page.mouse.move(box["x"] + box["width"] * 0.3, box["y"] + box["height"] * 0.4)
    for _ in range(3):
        page.mouse.wheel(0, -120)
    page.wait_for_function("() => document.querySelector('#large').dataset.zoom > 1.5")
    zooms = {page.get_attribute(selector, "data-zoom") for selector in
             ("#large", ".pane-canvas[data-index='0']", ".pane-canvas[data-index='1']")}  # fmt: skip
    assert len(zooms) == 1 and math.isclose(float(zooms.pop()), 1.25**3, rel_tol=1e-3)
    centres = {(page.get_attribute(s, "data-cx"), page.get_attribute(s, "data-cy")) for s in (".pane-canvas[data-index='0']", ".pane-canvas[data-index='1']")}  # fmt: skip
    assert len(centres) == 1
    assert page.evaluate(PIXELS_JS, [".pane-canvas[data-index='1']", grid(240, 180)]) != second_before
    # Pixel values under the pointer, from the linear data.
    assert "1 photograph" in page.inner_text("#readout") and "2 fiber" in page.inner_text("#readout")
    page.screenshot(path=str(OUTPUT / "6-zoomed.png"), full_page=True)
    assert not errors, errors
    page.close()


def test_the_viewer_needs_nothing_from_outside(gallery, browser):
    """Every request the viewer makes goes to the gallery itself: vendored JS and CSS, no CDN."""
    page = browser.new_page()
    requests = []
    page.on("request", lambda request: requests.append(request.url))
    page.goto(gallery + "/s/demo/m/cotton")
    page.locator("#configurations .card").first.click()
    page.wait_for_selector('#viewer[data-ready="1"]', timeout=30000)
    assert requests and all(url.startswith(gallery) for url in requests), [
        u for u in requests if not u.startswith(gallery)
    ]
    page.close()


def test_the_calibration_page_shows_the_matrix_worst_patches_quads_and_cost(gallery, browser):
    import re

    OUTPUT.mkdir(parents=True, exist_ok=True)
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    errors, failed = [], []
    page.on("pageerror", lambda error: errors.append(str(error)))
    page.on("response", lambda response: failed.append(response.url) if response.status >= 400 else None)
    page.goto(gallery + "/s/demo")
    page.click("text=colour calibration")
    page.wait_for_selector("#chart-overlay")
    page.wait_for_load_state("networkidle")
    page.screenshot(path=str(OUTPUT / "7-calibration.png"))
    page.screenshot(path=str(OUTPUT / "7-calibration-full.png"), full_page=True)
    # The matrix as a 3x3 matrix, to five decimals.
    values = page.locator("#matrix tr.matrix-row td.value")
    assert page.locator("#matrix tr.matrix-row").count() == 3 and values.count() == 9
    assert all(re.fullmatch(r"-?\d+\.\d{5}", values.nth(k).inner_text().strip()) for k in range(9))
    # The worst patches marked, on the swatches, in the table and on the photograph's quads.
    worst = page.locator("#swatches g.swatch.worst")
    assert worst.count() == 3 and page.locator('#swatches g[data-worst="1"]').count() == 1
    first = float(page.locator('#swatches g[data-worst="1"] text.delta').text_content().removeprefix("ΔE "))
    shown = [float(t.removeprefix("ΔE ")) for t in page.locator("#swatches text.delta").all_text_contents()
             if t != "excluded"]  # fmt: skip
    assert first == max(shown)
    assert page.locator("#patches tr.patch.worst").count() == 3
    # The quads over the calibrated photograph: 24 polygons inside the image's frame, the worst drawn apart.
    assert page.locator("#chart-overlay polygon.quad").count() == 24
    assert page.locator("#chart-overlay polygon.worst").count() == 3
    box, image = (page.locator(s).bounding_box() for s in ("#chart-overlay", "#chart-overlay image"))
    assert box["width"] > 400 and abs(image["width"] - box["width"]) < 3
    stroke = page.eval_on_selector("#chart-overlay polygon.worst", "p => getComputedStyle(p).stroke")
    assert stroke != page.eval_on_selector("#chart-overlay polygon.fitted", "p => getComputedStyle(p).stroke")
    # The constraint's cost, the white residual in a few digits, and the report PNG behind its link.
    assert re.search(r"\d+\.\d\d mean ΔE00: white exact \d+\.\d\d against \d+\.\d\d", page.inner_text("#constraint-cost"))
    assert re.fullmatch(r"\d\.\de-\d\d", page.inner_text("#white-residual"))
    assert "ciede2000" in page.inner_text("#objective") and "MCC" in page.inner_text("#detection")
    report = page.request.get(gallery + page.get_attribute("#report-link", "href"))
    assert report.status == 200 and report.headers["content-type"] == "image/png" and report.body()[:4] == b"\x89PNG"
    assert not errors and not failed, (errors, failed)
    page.close()


# -- at a laptop's window (1280 x 720), on the small gallery workspace (tests/gallery_workspace.py) ------------------

WINDOW = {"width": 1280, "height": 720}


def _in_window(box) -> bool:
    return box is not None and box["x"] >= 0 and box["y"] >= 0 and box["x"] + box["width"] <= WINDOW["width"] \
        and box["y"] + box["height"] <= WINDOW["height"]  # fmt: skip


def _open_viewer(browser, url):
    page = browser.new_page(viewport=WINDOW)
    errors = []
    page.on("pageerror", lambda error: errors.append(str(error)))
    page.goto(url)
    page.wait_for_selector('#viewer[data-ready="1"]', timeout=30000)
    return page, errors


def _first_shot(small_gallery, browser, material="cotton") -> str:
    page = browser.new_page(viewport=WINDOW)
    page.goto(f"{small_gallery}/s/{SESSION}/m/{material}")
    href = page.get_attribute("#configurations .card", "href")
    page.close()
    return small_gallery + href


@pytest.mark.slow  # Chromium
def test_the_readout_and_the_legend_stay_in_the_window_while_hovering_the_large_view(small_gallery, browser):
    """At 1280 x 720, unscrolled: the pointer anywhere over the large view, the readout beside it gives every
    pane's linear RGB there; with a difference on, its legend is in the window too."""
    from render_backend.models.registry import MODELS

    page, errors = _open_viewer(browser, _first_shot(small_gallery, browser))
    box = page.locator("#large").bounding_box()
    assert _in_window(box), box
    for fx, fy in ((0.5, 0.5), (0.1, 0.9), (0.9, 0.1), (0.95, 0.95)):
        page.mouse.move(box["x"] + fx * box["width"], box["y"] + fy * box["height"])
        text = page.inner_text("#readout")
        assert text.startswith("pixel ("), text
        assert "1 photograph" in text and all(f"{i + 2} {name}" in text for i, name in enumerate(MODELS)), text
        assert _in_window(page.locator("#readout").bounding_box()), page.locator("#readout").bounding_box()
    assert page.locator("#legend").is_hidden()
    page.select_option("#diff", "flip")
    assert page.locator("#legend").is_visible() and _in_window(page.locator("#legend").bounding_box())
    assert _in_window(page.locator("#configuration").bounding_box())
    OUTPUT.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(OUTPUT / "8-viewer-1280x720.png"))
    assert not errors, errors
    page.close()


LEGEND_JS = """() => {
  const bar = document.querySelector('#legend-bar');
  const data = bar.getContext('2d').getImageData(0, 7, bar.width, 1).data;
  const colours = [];
  for (let x = 0; x < bar.width; x++) colours.push([data[4 * x], data[4 * x + 1], data[4 * x + 2]]);
  return colours;
}"""


@pytest.mark.slow  # Chromium
def test_each_legend_is_the_scale_the_large_view_paints_with(small_gallery, browser):
    """Display-referred error images: every colour the large view shows on the sample lies on the legend's bar,
    and the bar is the server's colour scale with its ends labelled. The relative error, drawn through the
    exposure: a grey ramp whose white end's label halves at one stop brighter."""
    import json

    from configuration.vocabulary import ERROR_IMAGE_SCALES
    from web.images import legend_colours

    page, errors = _open_viewer(browser, _first_shot(small_gallery, browser))
    page.keyboard.press("2")  # the fiber render's pane, whose error images the large view then shows
    for name in ("false_colour", "flip"):
        page.select_option("#diff", name)
        bar = page.evaluate(LEGEND_JS)
        served = legend_colours(name)
        assert [bar[0], bar[-1]] == [served[0], served[-1]] and bar[128] == served[128]
        shown = [pixel for pixel in page.evaluate(PIXELS_JS, ["#large", grid(720, 540, 24)]) if any(pixel)]
        assert len(shown) > 100
        far = [p for p in shown if min(sum((a - b) ** 2 for a, b in zip(p, c, strict=True)) for c in bar) > 3 * 2**2]
        assert not far, (name, far[:5])
        scale = ERROR_IMAGE_SCALES[name]
        assert page.inner_text("#legend-title").startswith(f"{scale.label}: {scale.quantity}")
        assert scale.low_means in page.inner_text("#legend-means")
    ticks = [page.inner_text(f"#legend-{end}") for end in ("low", "mid", "high")]
    assert ticks == ["0.0", "0.50", "≥ 1.0"], ticks  # FLIP: 0 to 1
    page.select_option("#diff", "false_colour")
    assert [page.inner_text(f"#legend-{end}") for end in ("low", "high")] == ["≤ -50%", "≥ +50%"]
    page.select_option("#diff", "relative")
    bar = page.evaluate(LEGEND_JS)
    assert bar[0] == [0, 0, 0] and bar[-1] == [255, 255, 255] and all(len(set(c)) == 1 for c in bar)
    before = float(page.get_attribute("#legend", "data-high"))
    assert before == pytest.approx(2 ** -float(page.get_attribute("#viewer", "data-ev")))
    page.keyboard.press("e")
    page.keyboard.press("e")
    assert float(page.get_attribute("#legend", "data-high")) == pytest.approx(before / 2)
    assert json.loads(page.get_attribute("#viewer", "data-legends"))["relative"]["linear"] is True
    assert not errors, errors
    page.close()


MEAN_JS = """([width, height]) => {
  const canvas = document.querySelector('#large');
  const scale = Math.min(canvas.width / width, canvas.height / height);
  const w = Math.round(width * scale), h = Math.round(height * scale);
  const x0 = Math.round((canvas.width - w) / 2), y0 = Math.round((canvas.height - h) / 2);
  const data = canvas.getContext('2d').getImageData(x0 + 1, y0 + 1, w - 2, h - 2).data;
  const linear = (v) => { v /= 255; return v <= 0.04045 ? v / 12.92 : Math.pow((v + 0.055) / 1.055, 2.4); };
  const sum = [0, 0, 0];
  for (let q = 0; q < data.length; q += 4) for (let c = 0; c < 3; c++) sum[c] += linear(data[q + c]);
  return sum.map((s) => s / (data.length / 4));
}"""


@pytest.mark.slow  # Chromium
def test_a_thumbnail_looks_like_the_viewers_photograph(small_gallery, browser):
    """The grid's thumbnail and the viewer's photograph at the exposure it opens at: the same mean colour in
    linear light, channel by channel, within 2%."""
    import io

    import numpy as np
    from PIL import Image

    page = browser.new_page(viewport=WINDOW)
    page.goto(f"{small_gallery}/s/{SESSION}/m/silk")
    card = page.locator("#configurations .card").first
    thumbnail = page.request.get(small_gallery + card.locator("img").get_attribute("src"))
    encoded = np.asarray(Image.open(io.BytesIO(thumbnail.body())).convert("RGB"), dtype=np.float64).reshape(-1, 3) / 255
    decoded = np.where(encoded <= 0.04045, encoded / 12.92, ((encoded + 0.055) / 1.055) ** 2.4)
    thumb_mean = decoded.mean(axis=0).tolist()
    card.click()
    page.wait_for_selector('#viewer[data-ready="1"]', timeout=30000)
    width, height = int(page.get_attribute("#viewer", "data-width")), int(page.get_attribute("#viewer", "data-height"))
    viewer_mean = page.evaluate(MEAN_JS, [width, height])
    print(f"thumbnail mean {thumb_mean}, viewer mean {viewer_mean}")
    assert thumb_mean == pytest.approx(viewer_mean, rel=0.02)
    page.close()
