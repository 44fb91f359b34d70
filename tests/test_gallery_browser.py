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

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
OUTPUT = Path(os.environ.get("SWATCHLAB_TEST_OUTPUT", Path(__file__).parent.parent / "test-output")) / "browser"


@pytest.fixture(scope="module")
def gallery(demo_workspace):
    import uvicorn

    from web import create_app

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    server = uvicorn.Server(
        uvicorn.Config(create_app(demo_workspace), host="127.0.0.1", port=port, log_level="warning")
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
    assert page.locator("#configurations .card").count() == 3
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
