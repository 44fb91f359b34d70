"""The built-in demo capture session, as a lab shoots one: a chart shot, a dark frame, flat fields, sample shots
of two materials (one of them bracketed), through a lens with vignetting and mild distortion, as DNGs.

The chart shot is a spectral camera's photograph of the chart in the shot's own
configuration (`swatchlab.demo.chart`: measured camera sensitivities,
the chart's spectra, the light's spectrum). The sample shots are photographs
of a more detailed truth model than any the pipeline fits
(`swatchlab.demo.truth`: every fiber of another fabric than the pipeline
renders, shifted by a fraction of a yarn, Mitsuba's `hair` BSDF with its TRT
lobe, a spectral render through the same camera's sensitivities), so the
gallery shows real differences between the models. All go through one camera
(`CAMERA`, `ingest.synthetic_capture.CameraModel`: the lens's cos^4 vignetting,
`CORNER_FALLOFF` of the light at the frame's corners, its diffraction at the
shot's f-number and a little defocus, the 4-spot optical low-pass filter, the
Bayer mosaic, photon shot noise and read noise at the shot's ISO, 14 bits) at
varied ISO / shutter / aperture, so that exposure normalisation matters.

What a lab's session has besides, each used by ingest:

- **Flat fields** (`role = "flat"`): a uniformly lit white target (`FLAT_TARGET`) through the same camera, one
  exposure at about 60 % of the raw range. Ingest refuses a flat shot at another aperture than the shot it
  divides, so the sample camera has one flat per aperture its shots use (`SAMPLE_FLATS`: f/5.6, f/8, f/11),
  each shot naming its own. The chart shot's camera (45 degrees) is another camera setting, which no sample
  flat may divide (the manifest refuses a flat of another camera); its corners darken as much, which would
  bias the corner patches' colours, so it has its own flat (`CHART_FLAT`) rather than none.
- **A calibrated lens** (`[camera.intrinsics]` on the sample camera, `LENS`): the macro lens's pinhole with its
  principal point a few photosites off the frame's centre and a mild barrel distortion. The truth
  photographs render through that pinhole (Mitsuba's perspective sensor with the principal point offset) and
  are then distorted by the lens (`ingest.synthetic_capture.distort_linear_image`, on the linear image,
  before the camera's optics), so ingest's undistortion gives the pinhole image back. The chart's camera has
  no intrinsics (a field of view only).
- **An exposure bracket** (`BRACKETS`): silk_01, exposed for silk's body so that its glints clip, also taken
  one and two stops darker: the same truth render through the camera at the other shutter times. The merge
  takes the glints from the shorter exposures; `[sensor]` gives it the camera's noise at ISO 100
  (`sensor_lines`).

Framing: each DNG is a 320 x 240 crop of a 4.78 um-photosite sensor behind a
100 mm macro lens 0.43 m from the sample (`SAMPLE_FOV_DEG`, 0.88 degrees: 21 um
of fabric per photosite, 41 um per pixel after `--demosaic half`), so a yarn
spans several pixels (cotton's 0.30 mm about 7, silk's 0.12 mm about 3); the
chart shot is a 45 degree view of the whole chart. The vignetting and the distortion are stated over the
DNG's frame, as if it were the lens's whole field: a 100 mm lens's natural falloff over a 1.5 mm crop would
be 0.02 % and a k1 of -0.05 would move its corners 0.001 px, too little for the flat and the undistortion to
show their work.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from configuration import CameraIntrinsics
from ingest.dng_writer import DngExposure, write_dng
from ingest.synthetic_capture import CameraModel, LensModel, SensorModel, distort_linear_image
from swatchlab.demo.truth import HairFiber, TruthSettings

REFERENCE = DngExposure(iso=100, exposure_s=1 / 60, f_number=8.0)
BLACK_LEVELS = (512, 514, 510, 512)
CORNER_FALLOFF = 0.2  # the vignetting: a fifth of the light lost at the frame's corners (cos^4 law)
CAMERA = CameraModel(sensor=SensorModel(black_levels=BLACK_LEVELS, bits=14),
                     lens=LensModel(corner_falloff=CORNER_FALLOFF), reference_exposure_s=REFERENCE.exposure_s,
                     reference_f_number=REFERENCE.f_number)  # fmt: skip
WHITE_LEVEL = CAMERA.sensor.white_level
RAW_SIZE = (240, 320)  # height, width of the mosaic: the truth renders are the demo's slowest step
TRUTH_SPP = 32  # the truth photographs' samples per pixel (their render noise; `demo --truth-spp`)
# Captures rendered once at high spp by scripts/make_demo_captures.py, used when present and no spp is asked for
SHIPPED_CAPTURES = Path(__file__).with_name("shipped")
FOCAL_LENGTH_M = 0.100  # a macro lens: the 320-photosite crop then sees 6.6 mm of fabric
SAMPLE_FOV_DEG = math.degrees(2 * math.atan(RAW_SIZE[1] * CAMERA.sensor.pixel_pitch_m / (2 * FOCAL_LENGTH_M)))
# The sample camera's calibrated lens, stated at the DNG's size: the macro lens's focal length in photosites, the
# principal point (+3, -2) photosites off the frame's centre, a barrel distortion of 1.0 % at the frame's corners
# (OpenCV's k1 is per normalised radius squared, and this long lens's corner lies at r = 0.0096 of its focal
# length: k1 -110 moves the corners 2 photosites inward).
_FOCAL_PX = round(FOCAL_LENGTH_M / CAMERA.sensor.pixel_pitch_m, 4)
LENS = CameraIntrinsics(fx=_FOCAL_PX, fy=_FOCAL_PX, cx=(RAW_SIZE[1] - 1) / 2 + 3, cy=(RAW_SIZE[0] - 1) / 2 - 2,
                        width_px=RAW_SIZE[1], height_px=RAW_SIZE[0], k1=-110.0)  # fmt: skip
# The truth fibers: absorption from a colour by Chiang et al.'s mapping at beta_n (silk pale gold, cotton dyed
# blue); silk smooth and shiny, cotton rough.
MATERIALS = {
    "silk": HairFiber(sigma_a=(0.0024, 0.0066, 0.0418), beta_m=0.2, beta_n=0.35, alpha_deg=2.0),
    "cotton": HairFiber(sigma_a=(0.0554, 0.0318, 0.0075), beta_m=0.35, beta_n=0.5, alpha_deg=3.0),
}
# (file, material, split, light azimuth deg, exposure)
SAMPLE_SHOTS = (
    # silk's glints need two stops less than the chart, cotton one; silk_01 is exposed for silk's body instead (two
    # stops more than the chart: its glints clip) and bracketed (BRACKETS) for its glints
    ("silk_01.dng", "silk", "fit", 0.0, DngExposure(100, 1 / 15, 8.0)),
    ("silk_02.dng", "silk", "fit", 60.0, DngExposure(200, 1 / 500, 8.0)),
    ("silk_03.dng", "silk", "holdout", 120.0, DngExposure(400, 1 / 500, 11.0)),
    ("cotton_01.dng", "cotton", "fit", 0.0, DngExposure(100, 1 / 60, 11.0)),
    ("cotton_02.dng", "cotton", "fit", 90.0, DngExposure(200, 1 / 125, 11.0)),
    ("cotton_03.dng", "cotton", "holdout", 180.0, DngExposure(100, 1 / 250, 5.6)),
)
# The white target of the flats, as a scene value: 60 % of the raw range at the reference exposure (and at each
# flat's own, their shutter times keeping t / N^2 near the reference's), no pixel near white.
FLAT_TARGET = 0.75
# (file, exposure): the sample camera's flats, one per aperture of its shots (vignetting is measured at the
# aperture it is shot at); the chart camera's flat at the chart's exposure.
SAMPLE_FLATS = (
    ("flat_f5.6.dng", DngExposure(100, 1 / 125, 5.6)),
    ("flat_f8.dng", DngExposure(100, 1 / 60, 8.0)),
    ("flat_f11.dng", DngExposure(100, 1 / 30, 11.0)),
)
CHART_FLAT = ("flat_chart.dng", REFERENCE)
# A shot's other exposures (file, exposure): silk_01 one and two stops darker, from the same truth render.
BRACKETS = {
    "silk_01.dng": (
        ("silk_01_m1.dng", DngExposure(100, 1 / 30, 8.0)),
        ("silk_01_m2.dng", DngExposure(100, 1 / 60, 8.0)),
    ),
}


def _capture(scene: np.ndarray, exposure: DngExposure, rng: np.random.Generator) -> np.ndarray:
    return CAMERA.capture(scene, iso=exposure.iso, exposure_s=exposure.exposure_s, f_number=exposure.f_number,
                          rng=rng)  # fmt: skip


def flat_of(exposure: DngExposure) -> str:
    """The sample camera's flat shot at `exposure`'s aperture."""
    return next(file for file, flat in SAMPLE_FLATS if flat.f_number == exposure.f_number)


def sensor_lines() -> list[str]:
    """The manifest's `[sensor]`: `CAMERA`'s electrons per DN at ISO 100 and its read noise in DN there (before
    and after the gain, and quantisation's 1/12), which a bracket's merge weights by."""
    sensor = CAMERA.sensor
    gain = sensor.electrons_per_dn(100.0)
    read_noise_dn = math.sqrt(sensor.noise_variance_dn2(0.0, 100.0))
    return ["[sensor]", f"electrons_per_dn = {gain:.4f}", f"read_noise_dn = {read_noise_dn:.4f}"]


def capture_files() -> list[str]:
    """Every DNG of the session, in the order `write_captures` takes them."""
    return ["chart.dng", "dark_100_60.dng", *(file for file, *_ in SAMPLE_SHOTS), *(file for file, _ in SAMPLE_FLATS),
            CHART_FLAT[0], *(file for members in BRACKETS.values() for file, _ in members)]  # fmt: skip


def _manifest() -> str:
    lens = LENS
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
        *sensor_lines(),
        "",
        "[camera]",
        "position = [0.0, -0.25, 0.35]",
        "target = [0.0, 0.0, 0.0]",
        "up = [0.0, 0.0, 1.0]",
        # The lens's pinhole sees 6.6 mm of the 5 cm sample (`SAMPLE_FOV_DEG`): a scene holds only what the camera sees
        "[camera.intrinsics]",
        *(f"{key} = {getattr(lens, key)!r}" for key in ("fx", "fy", "cx", "cy", "width_px", "height_px", "k1")),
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
        f'flat = "{CHART_FLAT[0]}"',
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
    for file, _ in SAMPLE_FLATS:
        lines += ["[[shots]]", f'file = "{file}"', 'role = "flat"', ""]
    lines += ["[[shots]]", f'file = "{CHART_FLAT[0]}"', 'role = "flat"', "[shots.camera]", "fov_deg = 45.0", ""]
    for file, material, split, azimuth, exposure in SAMPLE_SHOTS:
        x, y = 0.45 * math.cos(math.radians(azimuth)), 0.45 * math.sin(math.radians(azimuth))
        lines += [
            "[[shots]]",
            f'file = "{file}"',
            'role = "sample"',
            f'material = "{material}"',
            f'split = "{split}"',
            f'flat = "{flat_of(exposure)}"',
        ]
        if file in BRACKETS:
            lines.append("bracket = [" + ", ".join(f'"{member}"' for member, _ in BRACKETS[file]) + "]")
        lines += [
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
    (deterministic: one noise seed), the sample shots (and their brackets) first distorted by `LENS`, the
    dark frame at the reference exposure, the flats of a white target of `FLAT_TARGET`."""
    folder = Path(folder)
    rng = np.random.default_rng(20261212)
    height, width = images["chart.dng"].shape[:2]
    photographs = {file: distort_linear_image(images[file], LENS) for file, *_ in SAMPLE_SHOTS}
    written = {
        "chart.dng": (images["chart.dng"], REFERENCE),
        "dark_100_60.dng": (np.zeros((height, width, 3)), REFERENCE),
    }
    written.update((file, (photographs[file], exposure)) for file, *_, exposure in SAMPLE_SHOTS)
    white = np.full((height, width, 3), FLAT_TARGET)
    written.update((file, (white, exposure)) for file, exposure in (*SAMPLE_FLATS, CHART_FLAT))
    written.update((member, (photographs[file], exposure)) for file, members in BRACKETS.items()
                   for member, exposure in members)  # fmt: skip
    for file, (image, exposure) in written.items():
        write_dng(folder / file, _capture(image, exposure, rng), black_levels=BLACK_LEVELS, white_level=WHITE_LEVEL,
                  exposure=exposure)  # fmt: skip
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
    files = ["session.toml", "settings.json", *capture_files()]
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
