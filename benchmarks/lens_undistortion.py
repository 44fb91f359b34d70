"""What undistorting a photograph at ingest does to its pixels, and what it costs (docs/design.md: lens distortion).

For a mild and a strong lens (OpenCV's model, at 1440 x 1080): how far the undistortion moves pixels, how
linear interpolation changes white noise (its standard deviation and the correlation it puts between
neighbours), and its time per image; the time being what
distorting every render instead would cost per render (the same remap, on every render and fit step).

    python benchmarks/lens_undistortion.py
"""

from __future__ import annotations

import time

import numpy as np

from configuration import CameraIntrinsics
from ingest.raw_decode import LinearImage
from ingest.undistortion import undistort_linear_image, undistortion_maps

SIZE = (1440, 1080)
LENSES = {
    "mild (k1 -0.05, k2 0.01)": dict(k1=-0.05, k2=0.01),
    "strong (k1 -0.12, k2 0.05, p 1e-3)": dict(k1=-0.12, k2=0.05, p1=0.001, p2=-0.0005),
    "square pixels only (fy = 1.003 fx)": dict(fy_ratio=1.003),
}


def lens(k1=0.0, k2=0.0, p1=0.0, p2=0.0, fy_ratio=1.0) -> CameraIntrinsics:
    focal = 1260.0
    return CameraIntrinsics(fx=focal, fy=focal * fy_ratio, cx=731.0, cy=534.0, width_px=SIZE[0], height_px=SIZE[1],
                            k1=k1, k2=k2, p1=p1, p2=p2)  # fmt: skip


def main() -> None:
    rng = np.random.default_rng(0)
    width, height = SIZE
    noise = rng.normal(0.0, 1.0, (height, width, 3)).astype(np.float32)
    y, x = np.mgrid[0:height, 0:width]
    none = np.zeros((height, width), bool)
    print(f"{'lens':38s} {'moved px: median':>16s} {'max':>6s} {'noise std':>9s} {'neighbour corr':>14s} {'seconds':>8s}")
    for name, parameters in LENSES.items():
        intrinsics = lens(**parameters)
        map_x, map_y = undistortion_maps(intrinsics, SIZE)
        moved = np.hypot(map_x - x, map_y - y)
        inside = ~undistort_linear_image(LinearImage(noise, none), intrinsics).clipped
        started = time.perf_counter()
        result = undistort_linear_image(LinearImage(noise, none), intrinsics)
        seconds = time.perf_counter() - started
        resampled = result.rgb[inside][:, 0]
        neighbours = (
            result.rgb[:, :-1, 0][inside[:, :-1] & inside[:, 1:]],
            result.rgb[:, 1:, 0][inside[:, :-1] & inside[:, 1:]],
        )
        correlation = float(np.corrcoef(*neighbours)[0, 1])
        print(f"{name:38s} {np.median(moved):16.2f} {moved.max():6.1f} {resampled.std():9.3f} {correlation:14.3f}"
              f" {seconds:8.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
