"""swatchlab's white-constrained matrix, least squares and ΔE00 objectives, against OpenCV's and colour-science's colour corrections.

    python benchmarks/calibration_vs_peers.py [--cameras ...] [--illuminants D65 A FL2 FL11] [--poses ...]
        [--no-loo] [--pipeline-shot] [--markdown benchmarks/out/calibration_vs_peers.md]

Cases: camera x illuminant x chart pose. The cameras are colour-science's
measured spectral sensitivities: the two of `colour.MSDS_CAMERA_SENSITIVITIES`
(Nikon 5100 and Sigma SDMerill, NPL), and the Canon EOS 5D Mark II of the
rawtoaces data colour-science ships (`colour.characterisation.aces_it`), a
third maker; sensitivities are zero outside their measured range. Illuminants
are `colour.SDS_ILLUMINANTS`' D65, A, FL2 and FL11. A pose is a `Configuration`:
the point light's place over the chart and the chart's turn, which set each
patch's irradiance.

`swatchlab.demo.chart.simulate_chart_photo` takes a camera by its name in
`MSDS_CAMERA_SENSITIVITIES` only (not the Canon) and renders two Mitsuba images
per shot, so the patches are computed here directly from the spectra, as that
simulation does per pixel: camera RGB = E_i sum_l rho_i(l) S(l) c(l) (rho the
BabelColor Average reflectance, S the illuminant, c the sensitivity, E_i the
patch's irradiance, cos / r^2 from the point light averaged over the patch's
central half, as `calibrate_chart` samples a hand-placed chart), scaled so the
brightest channel of any patch is 0.8 (the demo's chart exposure); the target
is what the spectral render writes: E_i sum_l rho_i S xyz-bar / sum_l S y-bar
(the light at the luminance of D65 whatever its spectrum, as
`render_backend.chart_scene` scales it) through the CIE 1931 observer to linear
Rec.709, no chromatic adaptation. No noise: every method fits the same exact
24 patch pairs. `--pipeline-shot` adds the benchmark's earlier case, one noisy
1440x1080 shot of the demo camera under D65 through the whole pipeline
(Mitsuba renders, DNG, AHD decode, detection and sampling).

ΔE00 is the pipeline's: CIELAB with D65 white at the rendered white patch's
luminance over its reference Y (`calib.calibrate`). The peers fit the target
divided by that luminance, so OpenCV's CIE2000 distance (its Lab white is
Y = 1) minimises exactly the ΔE00 reported; OpenCV's Nelder-Mead is run to
convergence (epsilon 1e-10, 100000 steps: its defaults stop at 1e-4 and do not
even reach the least-squares minimum with DISTANCE_RGBL). Per method: mean and
max ΔE00, the white's ΔE00 and relative residual, and leave-one-out mean ΔE00
(fit on 23 patches, test on the 24th; the white left out, neutral 8 anchors).
"unconstrained ΔE00 optimum" is not a peer: the same minimiser as swatchlab's
"ciede2000" over all nine entries, from the unconstrained least squares, to
show what the white constraint costs.

Goal: on every case the white exact (relative residual <= 1e-12) and the
"ciede2000" objective's mean ΔE00 at most the best unconstrained 3x3 peer's
+ 0.05.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from calib.calibrate import _white_reference_y
from calib.chart_detection import PATCH_NAMES, WHITE_INDEX
from calib.constrained_solve import solve_white_constrained
from calib.objectives import delta_e_2000, minimise_mean_delta_e
from calib.reference_chart import WAVELENGTHS_NM, reference_reflectances
from configuration import Camera, ChartPlacement, Configuration, Light, Spectrum
from configuration.vocabulary import REC709_LUMINANCE
from render_backend.chart_scene import patch_corners_world

REFERENCE = "BabelColor Average"
CANON = "Canon EOS 5D Mark II (rawtoaces)"
CAMERAS = ("Nikon 5100 (NPL)", "Sigma SDMerill (NPL)", CANON)
ILLUMINANTS = ("D65", "A", "FL2", "FL11")
_VIEW = Camera((0.08, -0.3, 0.42), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 45.0)
_CHART = (0.2794, 0.2159)
POSES = {
    # The earlier benchmark's shot: light above and in front, chart turned 20 degrees.
    "front": Configuration(camera=_VIEW, light=Light((0.1, -0.2, 0.5), Spectrum("d65"), 0.3),
                           chart=ChartPlacement((0.0, 0.0, 0.0), 20.0, _CHART, REFERENCE)),
    # Light straight over the chart's centre: nearly even.
    "overhead": Configuration(camera=_VIEW, light=Light((0.0, 0.0, 0.7), Spectrum("d65"), 0.3),
                              chart=ChartPlacement((0.0, 0.0, 0.0), 0.0, _CHART, REFERENCE)),
    # Light low at one side: the irradiance falls about 2.5x across the chart.
    "raking": Configuration(camera=_VIEW, light=Light((-0.3, 0.1, 0.22), Spectrum("d65"), 0.3),
                            chart=ChartPlacement((0.0, 0.0, 0.0), -15.0, _CHART, REFERENCE)),
}  # fmt: skip
CAMERA_EXPOSURE = 0.8
GOAL_MARGIN = 0.05
WHITE_EXACT = 1e-12
OURS = ("swatchlab lsq (white exact)", "swatchlab ciede2000 (white exact)")
PEERS = ("OpenCV CCM linear, RGBL", "OpenCV CCM linear, CIE2000", "colour Cheung 2004, 3 terms",
         "colour Finlayson 2015, degree 1")  # fmt: skip
FLOOR = "unconstrained ΔE00 optimum (not a peer)"


# -- the chart's patches from spectra -------------------------------------------------------------------------


def _sampled(wavelengths, values) -> np.ndarray:
    return np.interp(WAVELENGTHS_NM, wavelengths, values, left=0.0, right=0.0)


def camera_sensitivities(camera: str) -> np.ndarray:
    """K x 3 at WAVELENGTHS_NM, zero outside the measured range."""
    import colour

    if camera == CANON:
        from colour.characterisation.aces_it import ROOT_RESOURCES_RAWTOACES

        sds = colour.read_sds_from_csv_file(
            Path(ROOT_RESOURCES_RAWTOACES) / "CANON_EOS_5DMark_II_RGB_Sensitivities.csv"
        )
        return np.column_stack([_sampled(sds[k].wavelengths, sds[k].values) for k in "RGB"])
    msds = colour.MSDS_CAMERA_SENSITIVITIES[camera]
    return np.column_stack([_sampled(msds.wavelengths, msds.values[:, k]) for k in range(3)])


def illuminant_power(name: str) -> np.ndarray:
    import colour

    sd = colour.SDS_ILLUMINANTS[name]
    return _sampled(sd.wavelengths, sd.values)


def patch_irradiance(configuration: Configuration, samples: int = 5) -> np.ndarray:
    """cos / r^2 from the point light, averaged over each patch's central half (24), relative to the white's."""
    corners = patch_corners_world(configuration)  # 24 x 4 x 3, corners in order around the patch
    s = 0.25 + 0.5 * (np.arange(samples) + 0.5) / samples
    u, v = (g.ravel() for g in np.meshgrid(s, s))
    weights = np.stack([(1 - u) * (1 - v), u * (1 - v), u * v, (1 - u) * v], axis=1)  # bilinear in the quad
    points = np.einsum("sc,pcx->psx", weights, corners)
    offset = np.asarray(configuration.light.position) - points
    r = np.linalg.norm(offset, axis=-1)
    irradiance = (offset[..., 2] / r / r**2).mean(axis=1)
    return irradiance / irradiance[WHITE_INDEX]


def chart_patches(camera: str, illuminant: str, configuration: Configuration) -> tuple[np.ndarray, np.ndarray]:
    """(camera RGB, target linear Rec.709), 24 x 3 each, of the chart in `configuration` under `illuminant`."""
    import colour

    reflectance = reference_reflectances(REFERENCE)
    power = illuminant_power(illuminant)
    irradiance = patch_irradiance(configuration)[:, None]
    camera_rgb = irradiance * ((reflectance * power) @ camera_sensitivities(camera))
    camera_rgb *= CAMERA_EXPOSURE / camera_rgb.max()
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    xyz_bar = np.column_stack([_sampled(cmfs.wavelengths, cmfs.values[:, k]) for k in range(3)])
    xyz = irradiance * ((reflectance * power) @ xyz_bar) / (power @ xyz_bar[:, 1])
    target = colour.XYZ_to_RGB(xyz, colour.RGB_COLOURSPACES["sRGB"], apply_cctf_encoding=False)
    return camera_rgb, target


def pipeline_patches(size: tuple[int, int] = (1440, 1080)) -> tuple[np.ndarray, np.ndarray]:
    """The earlier benchmark's case: one noisy shot of the demo camera through the whole pipeline."""
    import tempfile

    from calib.calibrate import calibrate_chart
    from ingest.dng_writer import write_dng
    from ingest.raw_decode import RawFile
    from ingest.synthetic_capture import mosaic_from_linear
    from swatchlab.demo.chart import simulate_chart_photo

    configuration = POSES["front"]
    photo = simulate_chart_photo(configuration, size, camera=CAMERAS[0], spp=64).image
    mosaic = mosaic_from_linear(photo, gain=0.8 * (16383 - 512), read_noise_dn=1.5, shot_noise=True,
                                electrons_per_dn=4.0, rng=np.random.default_rng(0))  # fmt: skip
    with tempfile.TemporaryDirectory() as folder:
        path = write_dng(Path(folder) / "chart.dng", mosaic)
        with RawFile.open(path) as raw:
            image = raw.decode("full")
    ours = calibrate_chart(image.rgb, image.clipped, configuration, spp=64)
    return ours.photo.mean, ours.rendered.mean


# -- the methods: each fits (camera, target, anchor, Lab white) and returns a function of camera RGB ------------------


def _linear(matrix: np.ndarray):
    return lambda rgb: np.asarray(rgb) @ matrix.T


def ours(objective: str):
    def fit(camera, target, white, y_n):
        return _linear(solve_white_constrained(camera, target, white, objective=objective, reference_white=y_n))

    return fit


def opencv_fit(distance_name: str):
    import cv2

    distance = getattr(cv2.ccm, distance_name)

    def fit(camera, target, white, y_n):
        model = cv2.ccm.ColorCorrectionModel(camera.reshape(-1, 1, 3), (target / y_n).reshape(-1, 1, 3),
                                             cv2.ccm.COLOR_SPACE_SRGBL)  # fmt: skip
        model.setCcmType(cv2.ccm.CCM_LINEAR)
        model.setLinearization(cv2.ccm.LINEARIZATION_IDENTITY)
        model.setDistance(distance)
        model.setEpsilon(1e-10)
        model.setMaxCount(100000)
        model.compute()
        return _linear(y_n * np.asarray(model.getColorCorrectionMatrix()).T)  # OpenCV: dst = src @ ccm

    return fit


def colour_fit(method: str, **options):
    import colour

    def fit(camera, target, white, y_n):
        matrix = colour.characterisation.matrix_colour_correction(camera, target / y_n, method=method, **options)
        return lambda rgb: y_n * colour.characterisation.apply_matrix_colour_correction(rgb, matrix, method=method,
                                                                                        **options)  # fmt: skip

    return fit


def unconstrained_delta_e(camera, target, white, y_n):
    start = np.linalg.lstsq(camera, target, rcond=None)[0].T
    found = minimise_mean_delta_e(lambda p: p.reshape(-1, 3, 3), start.ravel(), camera, target, y_n)
    return _linear(found.reshape(3, 3))


def methods() -> dict:
    return {
        OURS[0]: ours("lsq"),
        OURS[1]: ours("ciede2000"),
        PEERS[0]: opencv_fit("DISTANCE_RGBL"),
        PEERS[1]: opencv_fit("DISTANCE_CIE2000"),
        PEERS[2]: colour_fit("Cheung 2004", terms=3),
        PEERS[3]: colour_fit("Finlayson 2015", degree=1),
        FLOOR: unconstrained_delta_e,
    }


def evaluate(fit, camera: np.ndarray, target: np.ndarray, y_n: float, *, loo: bool) -> dict:
    started = time.perf_counter()
    corrected = fit(camera, target, WHITE_INDEX, y_n)(camera)
    delta = delta_e_2000(corrected, target, y_n)
    white = target[WHITE_INDEX]
    row = {
        "mean": float(delta.mean()), "max": float(delta.max()), "worst": PATCH_NAMES[int(np.argmax(delta))],
        "white": float(delta[WHITE_INDEX]),
        "residual": float(np.linalg.norm(corrected[WHITE_INDEX] - white) / np.linalg.norm(white)),
        "loo": float("nan"),
    }  # fmt: skip
    if loo:
        errors = []
        for left_out in range(24):
            keep = np.arange(24) != left_out
            # The anchor in the 23 kept: the white, one place earlier when a patch before it left;
            # with the white itself left out, neutral 8 (which moves into its place).
            anchor = WHITE_INDEX - (left_out < WHITE_INDEX)
            predicted = fit(camera[keep], target[keep], anchor, y_n)(camera[left_out : left_out + 1])
            errors.append(float(delta_e_2000(predicted, target[left_out : left_out + 1], y_n)[0]))
        row["loo"] = float(np.mean(errors))
    row["seconds"] = time.perf_counter() - started
    return row


# -- the tables ---------------------------------------------------------------------------------------------------


def case_table(results: dict) -> list[str]:
    lines = ["| case | method | mean ΔE00 | max ΔE00 (patch) | white ΔE00 | white rel. residual | LOO mean ΔE00 |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]  # fmt: skip
    for case, rows in results.items():
        for name, r in rows.items():
            lines.append(f"| {case} | {name} | {r['mean']:.3f} | {r['max']:.2f} ({r['worst']}) | {r['white']:.3f} | "
                         f"{r['residual']:.1e} | {r['loo']:.3f} |")  # fmt: skip
    return lines


def summary_table(results: dict) -> list[str]:
    lines = [f"| method | mean of mean ΔE00 ({len(results)} cases) | worst case mean | mean of max ΔE00 | "
             "mean white ΔE00 | worst white ΔE00 | mean LOO ΔE00 | worst LOO |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]  # fmt: skip
    for name in next(iter(results.values())):
        col = {k: np.array([rows[name][k] for rows in results.values()]) for k in ("mean", "max", "white", "loo")}
        lines.append(f"| {name} | {col['mean'].mean():.3f} | {col['mean'].max():.3f} | {col['max'].mean():.2f} | "
                     f"{col['white'].mean():.3f} | {col['white'].max():.3f} | {col['loo'].mean():.3f} | "
                     f"{col['loo'].max():.3f} |")  # fmt: skip
    return lines


def goal_check(results: dict) -> tuple[list[str], list[str]]:
    lines = ["| case | lsq mean | ciede2000 mean | best peer (mean) | ciede2000 - best peer | lsq - best peer | "
             "white residual | goal |", "| --- | ---: | ---: | --- | ---: | ---: | ---: | --- |"]  # fmt: skip
    misses = []
    for case, rows in results.items():
        best = min(PEERS, key=lambda name: rows[name]["mean"])
        ciede, lsq = rows[OURS[1]], rows[OURS[0]]
        gap = ciede["mean"] - rows[best]["mean"]
        exact = max(ciede["residual"], lsq["residual"]) <= WHITE_EXACT
        met = exact and gap <= GOAL_MARGIN
        if not met:
            why = [] if exact else [f"white residual {ciede['residual']:.1e}"]
            if gap > GOAL_MARGIN:
                floor = rows[FLOOR]["mean"]
                why.append(f"{gap:+.3f} behind {best} (the unconstrained ΔE00 optimum is {floor:.3f}: the white "
                           f"constraint costs {ciede['mean'] - floor:.3f} here)")  # fmt: skip
            misses.append(f"{case}: " + "; ".join(why))
        lines.append(f"| {case} | {lsq['mean']:.3f} | {ciede['mean']:.3f} | {best} ({rows[best]['mean']:.3f}) | "
                     f"{gap:+.3f} | {lsq['mean'] - rows[best]['mean']:+.3f} | {ciede['residual']:.1e} | "
                     f"{'met' if met else 'MISSED'} |")  # fmt: skip
    return lines, misses


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cameras", nargs="+", default=list(CAMERAS))
    parser.add_argument("--illuminants", nargs="+", default=list(ILLUMINANTS))
    parser.add_argument("--poses", nargs="+", default=list(POSES), choices=list(POSES))
    parser.add_argument("--no-loo", action="store_true", help="skip leave-one-out (24 more fits per method and case)")
    parser.add_argument("--pipeline-shot", action="store_true", help="add the noisy full-pipeline shot (Mitsuba)")
    parser.add_argument("--markdown", type=Path, default=Path(__file__).parent / "out" / "calibration_vs_peers.md")
    args = parser.parse_args()

    cases = {}
    if args.pipeline_shot:
        cases[f"{CAMERAS[0]} / D65 / front, noisy pipeline shot"] = pipeline_patches()
    for camera in args.cameras:
        for illuminant in args.illuminants:
            for pose in args.poses:
                cases[f"{camera} / {illuminant} / {pose}"] = chart_patches(camera, illuminant, POSES[pose])
    fits = methods()
    results, seconds = {}, dict.fromkeys(fits, 0.0)
    white_y = _white_reference_y(REFERENCE)
    for case, (camera, target) in cases.items():
        y_n = float(target[WHITE_INDEX] @ np.array(REC709_LUMINANCE)) / white_y
        results[case] = {name: evaluate(fit, camera, target, y_n, loo=not args.no_loo) for name, fit in fits.items()}
        for name, row in results[case].items():
            seconds[name] += row["seconds"]
        raw = delta_e_2000(camera * (target[WHITE_INDEX, 1] / camera[WHITE_INDEX, 1]), target, y_n).mean()
        print(f"{case}: mean ΔE00 uncorrected {raw:.2f}, lsq {results[case][OURS[0]]['mean']:.3f}, "
              f"ciede2000 {results[case][OURS[1]]['mean']:.3f}", flush=True)  # fmt: skip

    checks, misses = goal_check(results)
    verdict = (f"goal met on all {len(results)} cases" if not misses else
               f"goal missed on {len(misses)} of {len(results)} cases:\n" + "\n".join(f"- {m}" for m in misses))  # fmt: skip
    timing = ", ".join(f"{name} {s:.1f} s" for name, s in seconds.items())
    text = "\n".join([
        "## Cases", "", *case_table(results), "", "## Summary over the cases", "", *summary_table(results), "",
        f"## Goal check: white residual <= {WHITE_EXACT:.0e} and ciede2000 mean <= best peer + {GOAL_MARGIN}", "",
        *checks, "", verdict, "", f"Fit time, all cases{'' if args.no_loo else ' with leave-one-out'}: {timing}", "",
    ])  # fmt: skip
    print("\n" + text)
    args.markdown.parent.mkdir(parents=True, exist_ok=True)
    args.markdown.write_text("# swatchlab calibration vs peers\n\n" + text, encoding="utf-8")
    print(f"written {args.markdown}")


if __name__ == "__main__":
    main()
