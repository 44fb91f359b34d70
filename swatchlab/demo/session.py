"""The built-in demo capture session, as a lab shoots one: a chart shot, a dark frame, flat fields, sample shots
of two materials (16 each, one of them bracketed), through a lens with vignetting and mild distortion, as DNGs.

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
  divides, and the manifest one of another camera setting, so the sample camera has one flat per aperture and
  arm position its shots use (`SAMPLE_FLATS`: f/5.6, f/8, f/11, each at both elevations), each shot naming
  its own. The chart shot's camera (45 degrees) is another camera setting, which no sample flat may divide;
  its corners darken as much, which would bias the corner patches' colours, so it has its own flat
  (`CHART_FLAT`) rather than none.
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

The shots: for each material 8 fit and 8 held-out configurations laid out as a gonioreflectometer would
(`LAYOUT`, `configuration.apparatus_layout`): the light 0.6 m from the sample over the upper hemisphere, its
lowest grazing at 18 degrees, and for 3 shots of each split under the sample (back-lit: the photograph is of
the light the fabric transmits); the camera on its arm at 54.5 degrees (the session's `[camera]`) and at a
grazing 30 degrees (`[shots.camera]`), in turn. Each shot has its own ISO and aperture and a metered shutter
time (`SAMPLE_EXPOSURES`).

Framing: each DNG is a 160 x 120 crop of a 4.78 um-photosite sensor behind a
100 mm macro lens 0.43 m from the sample (`SAMPLE_FOV_DEG`, 0.44 degrees: 21 um
of fabric per photosite, 41 um per pixel after `--demosaic half`), so a yarn
spans several pixels (cotton's 0.30 mm about 7, silk's 0.12 mm about 3, less along the view from the low
camera); the chart shot is a 45 degree view of the whole chart. The crop is small because the truth renders
cost per pixel: at 160 x 120 the 32 photographs render at 4 times the samples per pixel of 320 x 240's for
the same time, and the demo's renders and fits of 32 shots fit its 5 minutes. The vignetting and the distortion
are stated over the DNG's frame, as if it were the lens's whole field: a 100 mm lens's natural falloff over a
0.8 mm crop would be 0.001 % and a k1 of -0.05 would move its corners 0.0001 px, too little for the flat and
the undistortion to show their work.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from configuration import CameraIntrinsics
from configuration.apparatus_layout import ApparatusShot, direction, gonioreflectometer_layout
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
RAW_SIZE = (120, 160)  # height, width of the mosaic: the truth renders are the demo's slowest step
TRUTH_SPP = 32  # the truth photographs' samples per pixel (their render noise; `demo --truth-spp`)
# Captures rendered once at high spp by scripts/make_demo_captures.py, used when present and no spp is asked for
SHIPPED_CAPTURES = Path(__file__).with_name("shipped")
FOCAL_LENGTH_M = 0.100  # a macro lens: the 160-photosite crop then sees 3.3 mm of fabric
SAMPLE_FOV_DEG = math.degrees(2 * math.atan(RAW_SIZE[1] * CAMERA.sensor.pixel_pitch_m / (2 * FOCAL_LENGTH_M)))
# The sample camera's calibrated lens, stated at the DNG's size: the macro lens's focal length in photosites, the
# principal point (+3, -2) photosites off the frame's centre, a barrel distortion of 1.0 % at the frame's corners
# (OpenCV's k1 is per normalised radius squared, and this long lens's corner lies at r = 0.0048 of its focal
# length: k1 -440 moves the corners 1 photosite inward).
_FOCAL_PX = round(FOCAL_LENGTH_M / CAMERA.sensor.pixel_pitch_m, 4)
LENS = CameraIntrinsics(fx=_FOCAL_PX, fy=_FOCAL_PX, cx=(RAW_SIZE[1] - 1) / 2 + 3, cy=(RAW_SIZE[0] - 1) / 2 - 2,
                        width_px=RAW_SIZE[1], height_px=RAW_SIZE[0], k1=-440.0)  # fmt: skip
# The truth fibers: absorption from a colour by Chiang et al.'s mapping at beta_n (silk pale gold, cotton dyed
# blue); silk smooth and shiny, cotton rough.
MATERIALS = {
    "silk": HairFiber(sigma_a=(0.0024, 0.0066, 0.0418), beta_m=0.2, beta_n=0.35, alpha_deg=2.0),
    "cotton": HairFiber(sigma_a=(0.0554, 0.0318, 0.0075), beta_m=0.35, beta_n=0.5, alpha_deg=3.0),
}
# The sample camera's arm: its distance from the sample's centre, and its two elevations (degrees): the session's
# `[camera]` (0, -0.25, 0.35) and a lower, grazing view that a shot's `[shots.camera]` moves it to.
CAMERA_DISTANCE_M = math.hypot(0.25, 0.35)
CAMERA_ELEVATIONS_DEG = (round(math.degrees(math.atan2(0.35, 0.25)), 3), 30.0)
LIGHT_DISTANCE_M = 0.6
SHOTS_PER_SPLIT = 8  # fit and held-out shots of each material
# Each material's shots as a gonioreflectometer lays them out (`configuration.apparatus_layout`): per split, the
# light over the upper hemisphere down to a grazing 18 degrees and, for 3 of the 8, under the sample (back-lit:
# transmission), the camera at both elevations in turn. Files <material>_01.. are the fit shots, then the held-out.
LAYOUT = gonioreflectometer_layout(SHOTS_PER_SPLIT, SHOTS_PER_SPLIT, CAMERA_ELEVATIONS_DEG)
# Each shot's ISO and aperture, varied in turn so that exposure normalisation matters; its shutter time is metered
# (SAMPLE_EXPOSURES).
_ISOS = (100, 200, 400)
_F_NUMBERS = (8.0, 11.0, 5.6)
# Each shot's exposure, as a lab chooses one from a preview: the standard third-stop shutter time that puts the
# shot's 99.5th percentile nearest EXPOSURE_FILL of the raw range at its ISO and aperture (`metered_exposure` of
# the image the lens and OLPF pass, `swatchlab.demo.captures.metered`: measured on a 16-spp preview by
# `scripts/make_demo_captures.py --meter`, and for each shot rendered again with `--redo` on its own final render,
# which the preview's noise had under-exposed by 1 to 2.3 stops); silk's first shot is exposed two stops over that, for
# silk's body (its glints clip), and bracketed (BRACKETS).
EXPOSURE_FILL = 0.6
# A camera's third-stop shutter times, seconds
SHUTTER_TIMES_S = (*(1.0 / d for d in (8000, 6400, 5000, 4000, 3200, 2500, 2000, 1600, 1250, 1000, 800, 640, 500, 400,
                                       320, 250, 200, 160, 125, 100, 80, 60, 50, 40, 30, 25, 20, 15, 13, 10, 8, 6, 5, 4,
                                       3, 2.5, 2, 1.6, 1.3)),
                   1.0, 1.3, 1.6, 2.0, 2.5, 3.2, 4.0, 5.0, 6.0, 8.0, 10.0, 13.0, 15.0, 20.0, 25.0, 30.0)  # fmt: skip
SAMPLE_EXPOSURES = {
    "silk_01.dng": DngExposure(100, 1 / 10, 8.0),
    "silk_02.dng": DngExposure(200, 1 / 80, 11.0),
    "silk_03.dng": DngExposure(400, 1 / 400, 5.6),
    "silk_04.dng": DngExposure(100, 1 / 25, 11.0),
    "silk_05.dng": DngExposure(200, 1 / 100, 5.6),
    "silk_06.dng": DngExposure(400, 1 / 20, 8.0),
    "silk_07.dng": DngExposure(100, 1 / 400, 5.6),
    "silk_08.dng": DngExposure(200, 1 / 100, 8.0),
    "silk_09.dng": DngExposure(400, 1 / 100, 11.0),
    "silk_10.dng": DngExposure(100, 1 / 30, 8.0),
    "silk_11.dng": DngExposure(200, 1 / 40, 11.0),
    "silk_12.dng": DngExposure(400, 1 / 4000, 5.6),
    "silk_13.dng": DngExposure(100, 1 / 13, 11.0),
    "silk_14.dng": DngExposure(200, 1 / 30, 5.6),
    "silk_15.dng": DngExposure(400, 1 / 320, 8.0),
    "silk_16.dng": DngExposure(100, 1 / 80, 5.6),
    "cotton_01.dng": DngExposure(100, 1 / 125, 8.0),
    "cotton_02.dng": DngExposure(200, 1 / 160, 11.0),
    "cotton_03.dng": DngExposure(400, 1 / 1000, 5.6),
    "cotton_04.dng": DngExposure(100, 1 / 80, 11.0),
    "cotton_05.dng": DngExposure(200, 1 / 200, 5.6),
    "cotton_06.dng": DngExposure(400, 1 / 60, 8.0),
    "cotton_07.dng": DngExposure(100, 1 / 250, 5.6),
    "cotton_08.dng": DngExposure(200, 1 / 125, 8.0),
    "cotton_09.dng": DngExposure(400, 1 / 250, 11.0),
    "cotton_10.dng": DngExposure(100, 1 / 125, 8.0),
    "cotton_11.dng": DngExposure(200, 1 / 125, 11.0),
    "cotton_12.dng": DngExposure(400, 1 / 1600, 5.6),
    "cotton_13.dng": DngExposure(100, 1 / 20, 11.0),
    "cotton_14.dng": DngExposure(200, 1 / 80, 5.6),
    "cotton_15.dng": DngExposure(400, 1 / 250, 8.0),
    "cotton_16.dng": DngExposure(100, 1 / 100, 5.6),
}
BRACKETED = "silk_01.dng"


def _sample_shots() -> tuple:
    shots = []
    for material in MATERIALS:
        numbered = [*(("fit", shot) for shot in LAYOUT["fit"]), *(("holdout", shot) for shot in LAYOUT["holdout"])]
        for k, (split, shot) in enumerate(numbered):
            file = f"{material}_{k + 1:02d}.dng"
            iso, f_number = _ISOS[k % 3], _F_NUMBERS[(k + k // 3) % 3]
            # unmetered (a new layout, before `make_demo_captures.py --meter`): the reference shutter time
            exposure = SAMPLE_EXPOSURES.get(file, DngExposure(iso, REFERENCE.exposure_s, f_number))
            if (exposure.iso, exposure.f_number) != (iso, f_number):
                raise ValueError(f"SAMPLE_EXPOSURES[{file!r}] is at ISO {exposure.iso}, f/{exposure.f_number:g}; "
                                 f"the shot is at ISO {iso}, f/{f_number:g}: meter again")  # fmt: skip
            shots.append((file, material, split, shot, exposure))
    return tuple(shots)


# (file, material, split, `ApparatusShot`, exposure): every sample shot of the session
SAMPLE_SHOTS: tuple[tuple[str, str, str, ApparatusShot, DngExposure], ...] = _sample_shots()
# The white target of the flats, as a scene value: 60 % of the raw range at the reference exposure (and at each
# flat's own, their shutter times keeping t / N^2 near the reference's), no pixel near white.
FLAT_TARGET = 0.75
# (file, camera elevation, exposure): the sample camera's flats, one per camera position and aperture its shots use
# (vignetting is measured at the aperture it is shot at; the manifest refuses a flat of another camera setting)
SAMPLE_FLATS = tuple(
    (f"flat_{'' if elevation == CAMERA_ELEVATIONS_DEG[0] else 'low_'}f{f_number:g}.dng", elevation,
     DngExposure(100, {5.6: 1 / 125, 8.0: 1 / 60, 11.0: 1 / 30}[f_number], f_number))
    for elevation in CAMERA_ELEVATIONS_DEG for f_number in sorted(_F_NUMBERS)
)  # fmt: skip
CHART_FLAT = ("flat_chart.dng", REFERENCE)


def camera_position(elevation_deg: float) -> tuple[float, float, float]:
    """The sample camera on its arm at `elevation_deg` (at azimuth -90 degrees: on the -y side)."""
    return direction(-90.0, elevation_deg, CAMERA_DISTANCE_M)


def metered_exposure(image: np.ndarray, iso: int, f_number: float) -> DngExposure:
    """The exposure at `iso` and `f_number` whose standard third-stop shutter time puts the 99.5th percentile of
    `image` (linear scene values, H x W x 3, as `CAMERA` takes them) nearest EXPOSURE_FILL of the raw range."""
    level = float(np.percentile(np.asarray(image, dtype=np.float64).max(axis=-1), 99.5))
    if not level > 0:
        raise ValueError("metering a black image: its 99.5th percentile is not > 0")
    # the raw range in electrons at this ISO: the full well at base ISO, less as the gain rises
    sensor = CAMERA.sensor
    electrons = EXPOSURE_FILL * sensor.full_well_e * min(1.0, sensor.base_iso / iso)
    exposure_s = electrons / (level * CAMERA.electrons_per_unit(1.0, f_number))
    return DngExposure(iso, nearest_shutter_s(exposure_s), f_number)


def nearest_shutter_s(exposure_s: float) -> float:
    """The standard third-stop shutter time (SHUTTER_TIMES_S) nearest `exposure_s`, by ratio."""
    return min(SHUTTER_TIMES_S, key=lambda t: abs(math.log2(t / exposure_s)))


def bracket_exposures(file: str, exposure: DngExposure) -> tuple[tuple[str, DngExposure], ...]:
    """A bracketed shot's other exposures (file, exposure): one and two stops darker than `exposure`."""
    return tuple((file.replace(".dng", f"_m{stops}.dng"),
                  replace(exposure, exposure_s=nearest_shutter_s(exposure.exposure_s / 2**stops)))
                 for stops in (1, 2))  # fmt: skip


# A shot's other exposures (file, exposure): silk_01 one and two stops darker, from the same truth render.
BRACKETS = {BRACKETED: bracket_exposures(BRACKETED, next(e for file, *_, e in SAMPLE_SHOTS if file == BRACKETED))}
CAPTURE_NOISE_SEED = 20261212  # the sensor noise of DNG k of `capture_files`: seed (CAPTURE_NOISE_SEED, k)


def _capture(scene: np.ndarray, exposure: DngExposure, rng: np.random.Generator) -> np.ndarray:
    return CAMERA.capture(scene, iso=exposure.iso, exposure_s=exposure.exposure_s, f_number=exposure.f_number,
                          rng=rng)  # fmt: skip


def flat_of(exposure: DngExposure, camera_elevation_deg: float = CAMERA_ELEVATIONS_DEG[0]) -> str:
    """The sample camera's flat shot at `exposure`'s aperture with the camera at `camera_elevation_deg`."""
    return next(file for file, elevation, flat in SAMPLE_FLATS
                if flat.f_number == exposure.f_number and elevation == camera_elevation_deg)  # fmt: skip


def _camera_lines(elevation_deg: float) -> list[str]:
    """A shot's `[shots.camera]` when the camera stands at another elevation than the session's."""
    if elevation_deg == CAMERA_ELEVATIONS_DEG[0]:
        return []
    return ["[shots.camera]", "position = [" + ", ".join(f"{v:.5f}" for v in camera_position(elevation_deg)) + "]"]


def sensor_lines() -> list[str]:
    """The manifest's `[sensor]`: `CAMERA`'s electrons per DN at ISO 100 and its read noise in DN there (before
    and after the gain, and quantisation's 1/12), which a bracket's merge weights by."""
    sensor = CAMERA.sensor
    gain = sensor.electrons_per_dn(100.0)
    read_noise_dn = math.sqrt(sensor.noise_variance_dn2(0.0, 100.0))
    return ["[sensor]", f"electrons_per_dn = {gain:.4f}", f"read_noise_dn = {read_noise_dn:.4f}"]


def capture_files() -> list[str]:
    """Every DNG of the session, in the order `write_captures` takes them."""
    return ["chart.dng", "dark_100_60.dng", *(file for file, *_ in SAMPLE_SHOTS), *(file for file, *_ in SAMPLE_FLATS),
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
        # The lens's pinhole sees 3.3 mm of the 5 cm sample (`SAMPLE_FOV_DEG`): a scene holds only what the camera sees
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
    for file, elevation, _ in SAMPLE_FLATS:
        lines += ["[[shots]]", f'file = "{file}"', 'role = "flat"', *_camera_lines(elevation), ""]
    lines += ["[[shots]]", f'file = "{CHART_FLAT[0]}"', 'role = "flat"', "[shots.camera]", "fov_deg = 45.0", ""]
    for file, material, split, shot, exposure in SAMPLE_SHOTS:
        lines += [
            "[[shots]]",
            f'file = "{file}"',
            'role = "sample"',
            f'material = "{material}"',
            f'split = "{split}"',
            f'flat = "{flat_of(exposure, shot.camera_elevation_deg)}"',
        ]
        if file in BRACKETS:
            lines.append("bracket = [" + ", ".join(f'"{member}"' for member, _ in BRACKETS[file]) + "]")
        lines += [
            *_camera_lines(shot.camera_elevation_deg),
            "[shots.light]",
            "position = [" + ", ".join(f"{v:.5f}" for v in shot.light_position(LIGHT_DISTANCE_M)) + "]",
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
        mine = [file for file, m, *_ in SAMPLE_SHOTS if m == material]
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
    (deterministic: each DNG its own noise seed), the sample shots (and their brackets) first distorted by `LENS`, the
    dark frame at the reference exposure, the flats of a white target of `FLAT_TARGET`."""
    folder = Path(folder)
    height, width = images["chart.dng"].shape[:2]
    _write_dng(folder, "chart.dng", images["chart.dng"], REFERENCE)
    _write_dng(folder, "dark_100_60.dng", np.zeros((height, width, 3)), REFERENCE)
    for file, *_, exposure in SAMPLE_SHOTS:
        write_sample_capture(folder, file, images[file], exposure)
    white = np.full((height, width, 3), FLAT_TARGET)
    for file, *_, exposure in (*SAMPLE_FLATS, CHART_FLAT):
        _write_dng(folder, file, white, exposure)
    return folder


def write_sample_capture(folder: str | Path, file: str, image: np.ndarray, exposure: DngExposure) -> list[str]:
    """One sample shot's DNG from its linear image, distorted by `LENS`, through `CAMERA` at `exposure` (and, for
    the bracketed shot, its other exposures, `bracket_exposures` of this one); the files written. Each DNG's
    sensor noise has its own seed, so a shot written again alone gets the noise it got among all."""
    photograph = distort_linear_image(image, LENS)
    members = bracket_exposures(file, exposure) if file in BRACKETS else ()
    for name, chosen in ((file, exposure), *members):
        _write_dng(Path(folder), name, photograph, chosen)
    return [file, *(name for name, _ in members)]


def _write_dng(folder: Path, file: str, image: np.ndarray, exposure: DngExposure) -> None:
    rng = np.random.default_rng([CAPTURE_NOISE_SEED, capture_files().index(file)])
    write_dng(folder / file, _capture(image, exposure, rng), black_levels=BLACK_LEVELS, white_level=WHITE_LEVEL,
              exposure=exposure)  # fmt: skip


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
