"""The built-in demo capture session: a chart shot, a dark frame and sample shots of two materials, as DNGs.

The chart shot is a spectral camera's photograph of the chart in the shot's own
configuration (`swatchlab.demo.chart`: measured camera sensitivities,
the chart's spectra, the light's spectrum). The sample shots are photographs
of a more detailed truth model than any the pipeline fits
(`swatchlab.demo.truth`: every fiber of another fabric than the pipeline
renders, shifted by a fraction of a yarn, Mitsuba's `hair` BSDF with its TRT
lobe, a spectral render through the same camera's sensitivities), so the
gallery shows real differences between the models. All go through one camera
(`CAMERA`, `ingest.synthetic_capture.CameraModel`: the lens's diffraction at the
shot's f-number and a little defocus, the 4-spot optical low-pass filter, the
Bayer mosaic, photon shot noise and read noise at the shot's ISO, 14 bits) at
varied ISO / shutter / aperture, so that exposure normalisation matters.

Framing: each DNG is a 320 x 240 crop of a 4.78 um-photosite sensor behind a
100 mm macro lens 0.43 m from the sample (`SAMPLE_FOV_DEG`, 0.88 degrees: 21 um
of fabric per photosite, 41 um per pixel after `--demosaic half`), so a yarn
spans several pixels (cotton's 0.30 mm about 7, silk's 0.12 mm about 3); the
chart shot is a 45 degree view of the whole chart.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ingest.dng_writer import DngExposure, write_dng
from ingest.synthetic_capture import CameraModel, LensModel, SensorModel
from swatchlab.demo.truth import HairFiber, TruthSettings

REFERENCE = DngExposure(iso=100, exposure_s=1 / 60, f_number=8.0)
BLACK_LEVELS = (512, 514, 510, 512)
CAMERA = CameraModel(sensor=SensorModel(black_levels=BLACK_LEVELS, bits=14), lens=LensModel(),
                     reference_exposure_s=REFERENCE.exposure_s, reference_f_number=REFERENCE.f_number)  # fmt: skip
WHITE_LEVEL = CAMERA.sensor.white_level
RAW_SIZE = (240, 320)  # height, width of the mosaic: the truth renders are the demo's slowest step
TRUTH_SPP = 32  # the truth photographs' samples per pixel (their render noise; `demo --truth-spp`)
# Captures rendered once at high spp by scripts/make_demo_captures.py, used when present and no spp is asked for
SHIPPED_CAPTURES = Path(__file__).with_name("shipped")
FOCAL_LENGTH_M = 0.100  # a macro lens: the 320-photosite crop then sees 6.6 mm of fabric
SAMPLE_FOV_DEG = math.degrees(2 * math.atan(RAW_SIZE[1] * CAMERA.sensor.pixel_pitch_m / (2 * FOCAL_LENGTH_M)))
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
    ("cotton_03.dng", "cotton", "holdout", 180.0, DngExposure(100, 1 / 250, 5.6)),
)


def _capture(scene: np.ndarray, exposure: DngExposure, rng: np.random.Generator) -> np.ndarray:
    return CAMERA.capture(scene, iso=exposure.iso, exposure_s=exposure.exposure_s, f_number=exposure.f_number,
                          rng=rng)  # fmt: skip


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
        f"fov_deg = {SAMPLE_FOV_DEG:.6f}",  # 6.6 mm of the 5 cm sample: a scene holds only what the camera sees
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


def write_manifest(folder: str | Path) -> Path:
    """The demo session's `session.toml` in `folder` (temp file, then renamed); its path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    manifest = folder / "session.toml"
    tmp = manifest.with_suffix(".toml.tmp")
    tmp.write_text(_manifest())
    tmp.replace(manifest)
    return manifest


def truth_images(folder: str | Path, truth: TruthSettings | dict[str, TruthSettings], *,
                 raw_size: tuple[int, int] = RAW_SIZE,
                 render_seconds: dict[str, dict] | None = None) -> dict[str, np.ndarray]:  # fmt: skip
    """Linear camera RGB (on the chart photograph's footing) of every sample shot of the session in `folder`
    (its manifest written), by file name, rendered as `truth` says (one for all, or one per material) at
    `raw_size` (height, width: photosites);
    and the chart photo's as "chart.dng". `render_seconds` receives each sample shot's render times
    (`truth_photos`'s wall and CPU seconds)."""
    from ingest.manifest import load_session
    from swatchlab.demo.chart import simulate_chart_photo
    from swatchlab.demo.truth import truth_photos

    height, width = raw_size
    shots = {shot.file: shot for shot in load_session(folder).shots}
    chart_shot = next(shot for shot in shots.values() if shot.role == "chart")
    chart = simulate_chart_photo(chart_shot.configuration, (width, height), spp=32)
    images = {"chart.dng": chart.image}
    for material, fiber in MATERIALS.items():
        mine = [file for file, m, _, _, _ in SAMPLE_SHOTS if m == material]
        seconds: list[dict] = []
        photos = truth_photos([shots[file].configuration for file in mine], material, fiber, (width, height),
                              scale=chart.scale, settings=truth[material] if isinstance(truth, dict) else truth,
                              render_seconds=seconds)  # fmt: skip
        images.update(zip(mine, photos, strict=True))
        if render_seconds is not None:
            render_seconds.update(zip(mine, seconds, strict=True))
    return images


def write_captures(folder: str | Path, images: dict[str, np.ndarray]) -> Path:
    """The session's DNGs from its linear images (`truth_images`): each through `CAMERA` at its exposure
    (deterministic: one noise seed), the dark frame at the reference exposure."""
    folder = Path(folder)
    rng = np.random.default_rng(20261212)
    height, width = images["chart.dng"].shape[:2]
    exposures = {"chart.dng": REFERENCE, **{file: exposure for file, *_, exposure in SAMPLE_SHOTS}}
    written = {"chart.dng": images["chart.dng"], "dark_100_60.dng": np.zeros((height, width, 3))}
    written.update((file, images[file]) for file, *_ in SAMPLE_SHOTS)
    for file, image in written.items():
        write_dng(folder / file, _capture(image, exposures.get(file, REFERENCE), rng), black_levels=BLACK_LEVELS,
                  white_level=WHITE_LEVEL, exposure=exposures.get(file, REFERENCE))  # fmt: skip
    return folder


def copy_shipped_captures(source: str | Path, folder: str | Path) -> Path:
    """Copy a session written by `swatchlab.demo.captures.write_demo_captures` (its manifest, DNGs and
    settings.json) into `folder`, each file through a temp file and a rename. Refused, saying what to run,
    when its manifest is not the one this code writes (made for another framing or shot list)."""
    source, folder = Path(source), Path(folder)
    manifest = source / "session.toml"
    if not (source / "settings.json").is_file() or not manifest.is_file():
        raise FileNotFoundError(f"shipped demo captures {source}: no session.toml and settings.json there; "
                                "write them with scripts/make_demo_captures.py")  # fmt: skip
    if manifest.read_text() != _manifest():
        raise ValueError(f"shipped demo captures {manifest}: not the manifest this swatchlab writes (another "
                         "framing or shot list); write them again with scripts/make_demo_captures.py")  # fmt: skip
    files = ["session.toml", "settings.json", "chart.dng", "dark_100_60.dng", *(file for file, *_ in SAMPLE_SHOTS)]
    missing = [name for name in files if not (source / name).is_file()]
    if missing:
        raise FileNotFoundError(f"shipped demo captures {source}: {', '.join(missing)} missing; write them again "
                                "with scripts/make_demo_captures.py")  # fmt: skip
    folder.mkdir(parents=True, exist_ok=True)
    for name in files:
        tmp = folder / f".{name}.tmp"
        tmp.write_bytes((source / name).read_bytes())
        tmp.replace(folder / name)
    return folder


def write_demo_session(folder: str | Path, *, truth_spp: int | None = None, truth: TruthSettings | None = None,
                       shipped: str | Path | None = SHIPPED_CAPTURES) -> Path:  # fmt: skip
    """Write the demo session (deterministic: the same bytes every time) into `folder`; `truth_spp` is the
    sample photographs' samples per pixel (`truth`, when given, says every dial of their renders). With
    neither, the captures in `shipped` (`scripts/make_demo_captures.py`'s) are copied when that folder holds
    a settings.json (`copy_shipped_captures`), else the photographs render at TRUTH_SPP."""
    folder = Path(folder)
    if truth is None and truth_spp is None and shipped is not None and (Path(shipped) / "settings.json").is_file():
        return copy_shipped_captures(shipped, folder)
    write_manifest(folder)
    return write_captures(folder, truth_images(folder, truth or TruthSettings(spp=truth_spp or TRUTH_SPP)))
