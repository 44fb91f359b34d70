"""swatchlab's white-constrained matrix against OpenCV's and colour-science's colour corrections, same patches.

    python benchmarks/calibration_vs_peers.py [--camera "Nikon 5100 (NPL)"] [--size 1440x1080]

One chart shot from the spectral camera simulation (sensor noise, full AHD
decode), sampled once; every method fits the same 24 patch pairs. Printed per
method: mean and max CIEDE2000, the white patch's CIEDE2000 and relative
residual, and leave-one-out CIEDE2000 (fit on 23 patches, test on the 24th).
Goal: white exact while mean CIEDE2000 stays within 0.15 of the best
unconstrained peer.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from calib.calibrate import _white_reference_y, calibrate_chart, rec709_to_lab
from calib.chart_detection import WHITE_INDEX
from calib.constrained_solve import solve_white_constrained
from configuration import Camera, ChartPlacement, Configuration, Light, Spectrum
from configuration.vocabulary import REC709_LUMINANCE
from ingest.dng_writer import write_dng
from ingest.raw_decode import RawFile
from ingest.synthetic_capture import mosaic_from_linear
from swatchlab.demo.chart import simulate_chart_photo


def opencv_fit(distance_name: str):
    import cv2

    distance = getattr(cv2.ccm, distance_name)

    def fit(camera: np.ndarray, target: np.ndarray, white: int) -> np.ndarray:
        model = cv2.ccm.ColorCorrectionModel(camera.reshape(-1, 1, 3), target.reshape(-1, 1, 3),
                                             cv2.ccm.COLOR_SPACE_SRGBL)  # fmt: skip
        model.setCcmType(cv2.ccm.CCM_LINEAR)
        model.setLinearization(cv2.ccm.LINEARIZATION_IDENTITY)
        model.setDistance(distance)
        model.compute()
        return np.asarray(model.getColorCorrectionMatrix()).T  # OpenCV applies row vectors: dst = src @ ccm

    return fit


def colour_fit(method: str, **options):
    import colour

    def fit(camera: np.ndarray, target: np.ndarray, white: int):
        matrix = colour.characterisation.matrix_colour_correction(camera, target, method=method, **options)
        return lambda rgb: colour.characterisation.apply_matrix_colour_correction(rgb, matrix, method=method,
                                                                                  **options)  # fmt: skip

    return fit


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--camera", default="Nikon 5100 (NPL)")
    parser.add_argument("--size", default="1440x1080")
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    import colour

    configuration = Configuration(
        camera=Camera((0.08, -0.3, 0.42), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 45.0),
        light=Light((0.1, -0.2, 0.5), Spectrum("d65"), 0.3),
        chart=ChartPlacement((0.0, 0.0, 0.0), 20.0, (0.2794, 0.2159), "BabelColor Average"),
    )
    photo = simulate_chart_photo(configuration, (width, height), camera=args.camera, spp=64).image
    mosaic = mosaic_from_linear(photo, gain=0.8 * (16383 - 512), read_noise_dn=1.5, shot_noise=True,
                                electrons_per_dn=4.0, rng=np.random.default_rng(0))  # fmt: skip
    with tempfile.TemporaryDirectory() as folder:
        path = write_dng(Path(folder) / "chart.dng", mosaic)
        with RawFile.open(path) as raw:
            image = raw.decode("full")
    ours = calibrate_chart(image.rgb, image.clipped, configuration, spp=64)
    camera, target = ours.photo.mean, ours.rendered.mean
    white_y = float(target[WHITE_INDEX] @ np.array(REC709_LUMINANCE)) / _white_reference_y("BabelColor Average")
    lab_target = rec709_to_lab(target, white_y)

    def as_function(fitted):
        return fitted if callable(fitted) else (lambda rgb, m=fitted: np.asarray(rgb) @ m.T)

    methods = {
        "swatchlab white-constrained": solve_white_constrained,
        "OpenCV CCM linear, RGBL": opencv_fit("DISTANCE_RGBL"),
        "OpenCV CCM linear, CIE2000": opencv_fit("DISTANCE_CIE2000"),
        "colour Cheung 2004, 3 terms": colour_fit("Cheung 2004", terms=3),
        "colour Finlayson 2015, degree 1": colour_fit("Finlayson 2015", degree=1),
    }
    rows = []
    for name, fit in methods.items():
        corrected = as_function(fit(camera, target, WHITE_INDEX))(camera)
        delta = colour.delta_E(rec709_to_lab(corrected, white_y), lab_target, method="CIE 2000")
        residual = float(
            np.linalg.norm(corrected[WHITE_INDEX] - target[WHITE_INDEX]) / np.linalg.norm(target[WHITE_INDEX])
        )
        loo = []
        for left_out in range(24):
            keep = np.arange(24) != left_out
            # The anchor in the 23 kept: the white, one place earlier when a patch before it left;
            # with the white itself left out, neutral 8 (which moves into its place).
            white = WHITE_INDEX - (left_out < WHITE_INDEX)
            fitted = fit(camera[keep], target[keep], white)
            predicted = as_function(fitted)(camera[left_out : left_out + 1])
            lab = rec709_to_lab(predicted, white_y)
            loo.append(float(colour.delta_E(lab, lab_target[left_out : left_out + 1], method="CIE 2000")[0]))
        rows.append((name, float(delta.mean()), float(delta.max()), float(delta[WHITE_INDEX]), residual,
                     float(np.mean(loo))))  # fmt: skip
    print(f"camera {args.camera}, {width}x{height}, one noisy chart shot, 24 patches")
    print("\n| method | mean ΔE00 | max ΔE00 | white ΔE00 | white relative residual | leave-one-out mean ΔE00 |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for name, mean, worst, white, residual, loo in rows:
        print(f"| {name} | {mean:.3f} | {worst:.3f} | {white:.3f} | {residual:.1e} | {loo:.3f} |")
    best_peer = min(mean for name, mean, *_ in rows if not name.startswith("swatchlab"))
    ours_mean = rows[0][1]
    print(
        f"\nswatchlab mean ΔE00 - best unconstrained peer = {ours_mean - best_peer:+.3f} (goal <= 0.15), "
        f"white residual {rows[0][4]:.1e}"
    )


if __name__ == "__main__":
    main()
