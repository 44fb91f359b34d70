"""The built-in demo capture session: a chart shot, a dark frame and sample shots of two materials, as DNGs.

The chart shot is a spectral camera's photograph of the chart in the shot's own
configuration (`swatchlab.chart_simulation`: measured camera sensitivities,
the chart's spectra, the light's spectrum); the sample shots are a shaded
plain-weave texture per material. All go through the simulated sensor of the
test fixtures (`ingest.synthetic_capture`) at varied ISO / shutter / aperture,
so that exposure normalisation matters. Later stages replace the texture with
renders of a more detailed truth model.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ingest.dng_writer import DngExposure, write_dng
from ingest.synthetic_capture import exposure_factor, mosaic_from_linear

REFERENCE = DngExposure(iso=100, exposure_s=1 / 60, f_number=8.0)
BLACK_LEVELS = (512, 514, 510, 512)
WHITE_LEVEL = 16383
RAW_SIZE = (480, 640)  # height, width of the mosaic
MATERIALS = {"silk": (0.75, 0.62, 0.30), "cotton": (0.25, 0.35, 0.60)}
# (file, material, split, light azimuth deg, exposure)
SAMPLE_SHOTS = (
    ("silk_01.dng", "silk", "fit", 0.0, DngExposure(100, 1 / 60, 8.0)),
    ("silk_02.dng", "silk", "fit", 60.0, DngExposure(200, 1 / 125, 8.0)),
    ("silk_03.dng", "silk", "holdout", 120.0, DngExposure(400, 1 / 125, 11.0)),
    ("cotton_01.dng", "cotton", "fit", 0.0, DngExposure(100, 1 / 30, 11.0)),
    ("cotton_02.dng", "cotton", "fit", 90.0, DngExposure(200, 1 / 60, 11.0)),
    ("cotton_03.dng", "cotton", "holdout", 180.0, DngExposure(50, 1 / 60, 5.6)),
)


def weave_scene(height: int, width: int, albedo: tuple[float, float, float], light_azimuth_deg: float) -> np.ndarray:
    """A shaded plain weave: yarns along x and y alternating over/under, lit from an azimuth."""
    y, x = np.mgrid[0:height, 0:width] / 24.0
    warp_on_top = (np.floor(x) + np.floor(y)) % 2 == 0
    across = np.where(warp_on_top, x % 1.0, y % 1.0)
    profile = np.sin(np.pi * across)
    azimuth = math.radians(light_azimuth_deg)
    facing = np.where(warp_on_top, math.cos(azimuth), math.sin(azimuth))
    shade = 0.35 + 0.55 * profile * (0.6 + 0.4 * np.abs(facing))
    highlight = 0.25 * profile**8 * np.abs(facing)
    return shade[..., None] * np.asarray(albedo) + highlight[..., None]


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


def write_demo_session(folder: str | Path) -> Path:
    """Write the demo session (deterministic: the same bytes every time) into `folder`."""
    from ingest.manifest import load_session
    from swatchlab.chart_simulation import simulate_chart_photo

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    manifest = folder / "session.toml"
    tmp = manifest.with_suffix(".toml.tmp")
    tmp.write_text(_manifest())
    tmp.replace(manifest)
    rng = np.random.default_rng(20261212)
    height, width = RAW_SIZE
    chart_shot = next(shot for shot in load_session(folder).shots if shot.role == "chart")
    chart_photo = simulate_chart_photo(chart_shot.configuration, (width, height), spp=32)
    write_dng(
        folder / "chart.dng",
        _capture(chart_photo, REFERENCE, rng),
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
    for file, material, _, azimuth, exposure in SAMPLE_SHOTS:
        scene = weave_scene(height, width, MATERIALS[material], azimuth)
        write_dng(
            folder / file,
            _capture(scene, exposure, rng),
            black_levels=BLACK_LEVELS,
            white_level=WHITE_LEVEL,
            exposure=exposure,
        )
    return folder
