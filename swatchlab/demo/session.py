"""The built-in demo capture session: a chart shot, a dark frame and sample shots of two materials, as DNGs.

The chart shot is a spectral camera's photograph of the chart in the shot's own
configuration (`swatchlab.demo.chart`: measured camera sensitivities,
the chart's spectra, the light's spectrum). The sample shots are photographs
of a more detailed truth model than any the pipeline fits
(`swatchlab.demo.truth`: every fiber, Mitsuba's `hair` BSDF with its TRT
lobe, a spectral render through the same camera's sensitivities), so the
gallery shows real differences between the models. All go through the
simulated sensor (`ingest.synthetic_capture`: shot and read noise, the Bayer
mosaic) at varied ISO / shutter / aperture, so that exposure normalisation
matters. The chart shot is 640 x 480 (the detector wants the pixels), the
sample shots 320 x 240 (the truth renders are the demo's slowest step).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ingest.dng_writer import DngExposure, write_dng
from ingest.synthetic_capture import exposure_factor, mosaic_from_linear
from swatchlab.demo.truth import HairFiber

REFERENCE = DngExposure(iso=100, exposure_s=1 / 60, f_number=8.0)
BLACK_LEVELS = (512, 514, 510, 512)
WHITE_LEVEL = 16383
RAW_SIZE = (240, 320)  # height, width of the mosaic: the truth renders are the demo's slowest step
TRUTH_SPP = 32  # the truth photographs' samples per pixel (their render noise; `demo --truth-spp`)
# The truth fibers: absorption from a colour by Chiang et al.'s mapping at beta_n (silk pale gold, cotton dyed
# blue); silk smooth and shiny, cotton rough.
MATERIALS = {
    "silk": HairFiber(sigma_a=(0.0024, 0.0066, 0.0418), beta_m=0.2, beta_n=0.35, alpha_deg=2.0),
    "cotton": HairFiber(sigma_a=(0.0554, 0.0318, 0.0075), beta_m=0.35, beta_n=0.5, alpha_deg=3.0),
}
# (file, material, split, light azimuth deg, exposure)
SAMPLE_SHOTS = (
    # silk's glints need two stops less than the chart, cotton one
    ("silk_01.dng", "silk", "fit", 0.0, DngExposure(100, 1 / 250, 8.0)),
    ("silk_02.dng", "silk", "fit", 60.0, DngExposure(200, 1 / 500, 8.0)),
    ("silk_03.dng", "silk", "holdout", 120.0, DngExposure(400, 1 / 500, 11.0)),
    ("cotton_01.dng", "cotton", "fit", 0.0, DngExposure(100, 1 / 60, 11.0)),
    ("cotton_02.dng", "cotton", "fit", 90.0, DngExposure(200, 1 / 125, 11.0)),
    ("cotton_03.dng", "cotton", "holdout", 180.0, DngExposure(50, 1 / 125, 5.6)),
)


def _capture(scene: np.ndarray, exposure: DngExposure, rng: np.random.Generator) -> np.ndarray:
    gain = 0.8 * (WHITE_LEVEL - max(BLACK_LEVELS))
    gain *= exposure_factor(exposure.iso, exposure.exposure_s, exposure.f_number)
    gain /= exposure_factor(REFERENCE.iso, REFERENCE.exposure_s, REFERENCE.f_number)
    return mosaic_from_linear(
        scene,
        black_levels=BLACK_LEVELS,
        white_level=WHITE_LEVEL,
        gain=gain,
        read_noise_dn=2.0,
        shot_noise=True,
        rng=rng,
    )


def _manifest() -> str:
    lines = [
        'name = "demo"',
        "",
        "[reference_exposure]",
        f"iso = {REFERENCE.iso}",
        f"exposure_s = {REFERENCE.exposure_s!r}",
        f"f_number = {REFERENCE.f_number}",
        "",
        "[apparatus]",
        "sample_size_m = [0.05, 0.05]",
        "",
        "[camera]",
        "position = [0.0, -0.25, 0.35]",
        "target = [0.0, 0.0, 0.0]",
        "up = [0.0, 0.0, 1.0]",
        "fov_deg = 3.0",  # about 2 cm of the 5 cm sample: a scene holds only what the camera sees
        "",
        "[light]",
        "position = [0.3, 0.0, 0.4]",
        'spectrum = "D65"',
        "intensity_w_sr = 1.0",
        "",
    ]
    for name in MATERIALS:
        lines += [f"[materials.{name}]", f'preset = "{name}"', ""]
    lines += [
        "[[shots]]",
        'file = "chart.dng"',
        'role = "chart"',
        "[shots.camera]",
        "fov_deg = 45.0",
        "[shots.chart]",
        "rotation_deg = 8.0",
        "",
        "[[shots]]",
        'file = "dark_100_60.dng"',
        'role = "dark"',
        "",
    ]
    for file, material, split, azimuth, _ in SAMPLE_SHOTS:
        x, y = 0.45 * math.cos(math.radians(azimuth)), 0.45 * math.sin(math.radians(azimuth))
        lines += [
            "[[shots]]",
            f'file = "{file}"',
            'role = "sample"',
            f'material = "{material}"',
            f'split = "{split}"',
            "[shots.light]",
            f"position = [{x:.4f}, {y:.4f}, 0.4]",
            "",
        ]
    return "\n".join(lines)


def write_demo_session(folder: str | Path, *, truth_spp: int = TRUTH_SPP) -> Path:
    """Write the demo session (deterministic: the same bytes every time) into `folder`; `truth_spp` is the
    sample photographs' samples per pixel."""
    from ingest.manifest import load_session
    from swatchlab.demo.chart import simulate_chart_photo
    from swatchlab.demo.truth import truth_photos

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    manifest = folder / "session.toml"
    tmp = manifest.with_suffix(".toml.tmp")
    tmp.write_text(_manifest())
    tmp.replace(manifest)
    rng = np.random.default_rng(20261212)
    height, width = RAW_SIZE
    shots = {shot.file: shot for shot in load_session(folder).shots}
    chart_shot = next(shot for shot in shots.values() if shot.role == "chart")
    chart = simulate_chart_photo(chart_shot.configuration, (width, height), spp=32)
    write_dng(
        folder / "chart.dng",
        _capture(chart.image, REFERENCE, rng),
        black_levels=BLACK_LEVELS,
        white_level=WHITE_LEVEL,
        exposure=REFERENCE,
    )
    write_dng(
        folder / "dark_100_60.dng",
        _capture(np.zeros((height, width, 3)), REFERENCE, rng),
        black_levels=BLACK_LEVELS,
        white_level=WHITE_LEVEL,
        exposure=REFERENCE,
    )
    for material, fiber in MATERIALS.items():
        mine = [(file, exposure) for file, m, _, _, exposure in SAMPLE_SHOTS if m == material]
        photos = truth_photos([shots[file].configuration for file, _ in mine], material, fiber,
                              (width, height), scale=chart.scale, spp=truth_spp)  # fmt: skip
        for (file, exposure), photo in zip(mine, photos, strict=True):
            write_dng(folder / file, _capture(photo, exposure, rng), black_levels=BLACK_LEVELS,
                      white_level=WHITE_LEVEL, exposure=exposure)  # fmt: skip
    return folder
