"""Gallery page load times for a workspace of 500 generated configurations, in Chromium.

    python benchmarks/gallery_load.py [--configurations 500] [--repeats 5]

The workspace is written through the catalogue's own API (shots, 64 x 48
images, fiber renders and their comparisons with error images), then served
by `swatchlab serve`'s app. Each page is loaded `--repeats` times in a fresh
browser page; the time is from navigation to the page's content being there
(every thumbnail on it decoded; for the viewer, every image fetched and drawn).
Medians. The first load of a material page is cold (thumbnails made on
request); later ones hit the in-memory thumbnail cache.
"""

from __future__ import annotations

import argparse
import hashlib
import shutil
import socket
import statistics
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from catalog import ComparisonRecord, ImageRecord, RenderRecord, Workspace
from fit.synthetic_targets import apparatus_configuration

WAIT_THUMBNAILS = "() => Array.from(document.images).every((img) => img.complete && img.naturalWidth > 0)"


def build_workspace(root: Path, count: int) -> None:
    rng = np.random.default_rng(0)
    with Workspace(root) as ws:
        _, manifest = ws.images.add_manifest("bench", str(root), 'name = "bench"', hashlib.sha256(b"bench").hexdigest())
        configuration = apparatus_configuration(60, 90, 60).to_dict()
        for index in range(count):
            material = ("wool", "silk")[index % 2]
            split = "holdout" if index % 5 == 0 else "fit"
            shot = ws.images.add_shot(manifest, index, file=f"shot_{index:04d}.dng", role="sample",
                                      material=material, split=split, configuration=configuration)  # fmt: skip
            photo = (0.2 + 0.1 * rng.random((48, 64, 3))).astype(np.float32)
            render = (photo * (0.8 + 0.4 * rng.random((48, 64, 3)))).astype(np.float32)
            photo_sha, photo_bytes = ws.objects.put({"RGB": photo})
            image_id = ws.images.add(ImageRecord(
                shot_id=shot, raw_sha256=hashlib.sha256(str(index).encode()).hexdigest(), raw_bytes=1, recipe={},
                object_sha256=photo_sha, object_bytes=photo_bytes, mask_sha256=None, mask_bytes=0, width=64,
                height=48, iso=100, exposure_s=0.01, f_number=8, scale=1, clipped_fraction=0, dark_image_id=None,
                seconds=0))  # fmt: skip
            render_sha, render_bytes = ws.objects.put({"RGB": render})
            render_id = ws.renders.add(RenderRecord(
                shot_id=shot, image_id=image_id, model="fiber", parameters={}, quality="preview", spp=16, seed=0,
                width=64, height=48, seconds=1, noise=0.1, fibers_kept=1, control_points=4, variant="llvm_ad_rgb",
                object_sha256=render_sha, object_bytes=render_bytes))  # fmt: skip
            maps = {name: ws.objects.put({"RGB": np.abs(render - photo).astype(np.float32) * k})
                    for k, name in enumerate(("relative", "false_colour", "flip"), start=1)}  # fmt: skip
            ws.comparisons.add(ComparisonRecord(
                render_id=render_id, image_id=image_id, shot_id=shot, calibration_id=None,
                model="fiber", split=split, aligned=False, shift_y=0.0, shift_x=0.0,
                rmse=float(rng.random()), relative_mse=float(rng.random()), relative_epsilon=0.01,
                ssim=float(rng.random()), ssim_exposure=1.0, flip=float(rng.random()),
                delta_e=float(10 * rng.random()), pixels=3072, seconds=0.0,
            ), {"photo": (photo_sha, photo_bytes), **maps})  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--configurations", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    import uvicorn
    from playwright.sync_api import sync_playwright

    from web import create_app

    folder = Path(tempfile.mkdtemp(prefix="swatchlab-gallery-bench-"))
    started = time.perf_counter()
    build_workspace(folder / "ws", args.configurations)
    print(f"workspace of {args.configurations} configurations written in {time.perf_counter() - started:.1f} s")
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(create_app(folder / "ws"), host="127.0.0.1", port=port, log_level="warning"))
    threading.Thread(target=server.run, daemon=True).start()
    while not server.started:
        time.sleep(0.05)
    base = f"http://127.0.0.1:{port}"
    with Workspace(folder / "ws", read_only=True) as ws:
        shot_id = ws.images.of_session("bench")[7].shot_id
    pages = {
        "sessions": ("/", None),
        "session: 2 materials, 500 comparisons aggregated": ("/s/bench", WAIT_THUMBNAILS),
        "material page 1 of 6 (48 thumbnails), cold": ("/s/bench/m/wool", WAIT_THUMBNAILS),
        "material page 1 of 6, warm": ("/s/bench/m/wool", WAIT_THUMBNAILS),
        "material sorted by FLIP, held-out only": ("/s/bench/m/wool?sort=flip&order=desc&split=holdout", WAIT_THUMBNAILS),
        "material page 6 of 6": ("/s/bench/m/wool?page=6", WAIT_THUMBNAILS),
        "configuration viewer (5 images)": (f"/s/bench/shot/{shot_id}", "() => document.querySelector('#viewer').dataset.ready === '1'"),
    }  # fmt: skip
    results = {}
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=shutil.which("chromium") or "/usr/bin/chromium",
                                             args=["--no-sandbox"])  # fmt: skip
        for name, (path, ready) in pages.items():
            times = []
            repeats = 1 if name.endswith("cold") else args.repeats
            for _ in range(repeats):
                context = browser.new_context()  # no browser cache between loads
                page = context.new_page()
                began = time.perf_counter()
                page.goto(base + path)
                if ready:
                    page.wait_for_function(ready, timeout=60000)
                times.append(time.perf_counter() - began)
                context.close()
            results[name] = statistics.median(times)
        browser.close()
    server.should_exit = True
    print("\n| page | median load (ms) |\n| --- | ---: |")
    for name, seconds in results.items():
        print(f"| {name} | {1000 * seconds:.0f} |")
    shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
