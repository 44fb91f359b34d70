"""The generator of shipped demo captures: the demo session's DNGs from truth renders at a chosen sample budget,
with a `settings.json` that says how they were made and what their noise and weave period measure.

Each sample photograph is the mean of two truth renders with independent Monte Carlo seeds (`seed` and
`seed + NOISE_SEED_OFFSET`); half their difference has the same standard deviation as that mean, so it is the
photograph's own render noise, measured per output pixel (the 2 x 2 photosites `--demosaic half` bins) in
units of the mean luminance: by the RMS, by the median (fireflies aside), and through the camera's lens and
OLPF (the noise the photograph carries into its DNG, before the sensor adds its own, `sensor_noise`, which
is recorded beside it: the truth's noise should be below the camera's). The weave's period is the peak of the radially averaged power spectrum of the
photograph's output pixels (`compare.texture.spectrum_peak`), beside the period its yarn spacing
predicts from the framing. `scripts/make_demo_captures.py` runs it.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from compare.texture import spectrum_peak
from configuration.vocabulary import REC709_LUMINANCE
from ingest.dng_writer import DngExposure
from swatchlab.demo.truth import TruthSettings

NOISE_SEED_OFFSET = 1_000_003  # the second render's Monte Carlo seeds: far from the first's seed + shot index
OUTPUT_BINNING = 2  # photosites per output pixel along each axis (`--demosaic half`)


def output_pixels(image: np.ndarray) -> np.ndarray:
    """H x W x C photosites -> the (H/2) x (W/2) x C output pixels of a 2 x 2 superpixel demosaic (their mean)."""
    height, width = image.shape[0] // OUTPUT_BINNING * OUTPUT_BINNING, image.shape[1] // OUTPUT_BINNING * OUTPUT_BINNING
    blocks = np.asarray(image, dtype=np.float64)[:height, :width]
    return blocks.reshape(height // 2, 2, width // 2, 2, -1).mean(axis=(1, 3))


def luminance(image: np.ndarray) -> np.ndarray:
    """Rec. 709 luminance of linear RGB (H x W x 3)."""
    return np.asarray(image, dtype=np.float64) @ np.asarray(REC709_LUMINANCE)


def relative_noise(render_a: np.ndarray, render_b: np.ndarray) -> float:
    """The render noise of the mean of two independently seeded renders (H x W x 3, photosites): the RMS over
    output pixels of half their luminance difference, over the mean luminance."""
    a, b = luminance(output_pixels(render_a)), luminance(output_pixels(render_b))
    mean = 0.5 * float(np.mean(a + b))
    if not mean > 0:
        raise ValueError("relative noise of a black image: its mean luminance is not > 0")
    return float(np.sqrt(np.mean((0.5 * (a - b)) ** 2))) / mean


def median_relative_noise(render_a: np.ndarray, render_b: np.ndarray) -> float:
    """`relative_noise` by the median: 1.4826 x the median absolute half difference (a normal's standard
    deviation; fireflies, a few pixels far out, do not move it), over the mean luminance. Far below
    `relative_noise` when a few bright outliers carry the noise."""
    a, b = luminance(output_pixels(render_a)), luminance(output_pixels(render_b))
    mean = 0.5 * float(np.mean(a + b))
    if not mean > 0:
        raise ValueError("relative noise of a black image: its mean luminance is not > 0")
    return 1.482602218505602 * float(np.median(np.abs(0.5 * (a - b)))) / mean


def weave_period_px(image: np.ndarray) -> tuple[float, float]:
    """(period in output pixels, prominence): the peak of the radially averaged power spectrum of the output
    pixels' mean-normalised luminance, above 2 / N cycles per pixel (N the shorter side; below it the
    window leaks the mean), and how far it stands out: its power over the median ring's (0 for an image with
    no texture; white noise alone gives about 1.3). `compare.texture.spectrum_peak` of the output pixels."""
    pixels = output_pixels(image)
    period, prominence = spectrum_peak(pixels, np.ones(pixels.shape[:2], dtype=bool),
                                       low_frequency=2.0 / min(pixels.shape[:2]))  # fmt: skip
    if math.isnan(period):
        raise ValueError(f"weave period of a {pixels.shape[1]} x {pixels.shape[0]} image: too small to measure")
    return period, prominence


def _optics(image: np.ndarray, exposure) -> np.ndarray:
    """The image as the demo camera's lens and OLPF pass it at the shot's f-number (before the mosaic)."""
    from swatchlab.demo.session import CAMERA

    return CAMERA.lens.apply(image, exposure.f_number, CAMERA.sensor.pixel_pitch_m)


def sensor_noise(image: np.ndarray, exposure) -> float:
    """The demo camera's own noise per output pixel at the image's mean luminance, relative: the closed-form
    variance of a photosite (`SensorModel.noise_variance_dn2`: shot, read, quantisation) over the 4 of an
    output pixel, at the shot's exposure and ISO."""
    from swatchlab.demo.session import CAMERA

    electrons = float(np.mean(luminance(image))) * CAMERA.electrons_per_unit(exposure.exposure_s, exposure.f_number)
    if not electrons > 0:
        raise ValueError("sensor noise of a black image: its mean luminance is not > 0")
    signal_dn = electrons / CAMERA.sensor.electrons_per_dn(exposure.iso)
    return math.sqrt(CAMERA.sensor.noise_variance_dn2(electrons, exposure.iso) / OUTPUT_BINNING**2) / signal_dn


def yarn_period_px(configuration, fabric: str, width_px: int) -> float:
    """The fabric's yarn spacing in output pixels at the image's centre (`Configuration.yarn_period_px` of an
    image of `width_px` photosites binned by OUTPUT_BINNING; foreshortening along the view ignored)."""
    from render_backend.geometry.fabric_presets import preset

    return configuration.yarn_period_px(width_px / OUTPUT_BINNING, preset(fabric).weave.yarn_spacing_m)


def metered(file: str, image: np.ndarray, exposure: DngExposure) -> DngExposure:
    """The exposure a lab picks for sample shot `file` from `image`, its linear render: `session.metered_exposure`
    of the image as the lens and OLPF pass it to the photosites (whose values the raw range must hold; the blur
    also keeps a noisy render's single pixels from setting the level), at the ISO and aperture of `exposure`;
    the bracketed shot two stops over its meter."""
    from swatchlab.demo import session

    chosen = session.metered_exposure(_optics(image, exposure), exposure.iso, exposure.f_number)
    if file == session.BRACKETED:
        chosen = replace(chosen, exposure_s=session.nearest_shutter_s(4 * chosen.exposure_s))
    return chosen


def meter_exposures(folder: str | Path, truth: TruthSettings, *, raw_size: tuple[int, int] | None = None) -> dict:
    """Each sample shot's metered exposure (`metered`, at its ISO and aperture in `SAMPLE_SHOTS`) from one truth
    render of the session written into `folder`, by file. What `SAMPLE_EXPOSURES` holds, measured."""
    from swatchlab.demo import session

    folder = Path(folder)
    session.write_manifest(folder)
    images = session.truth_images(folder, truth, raw_size=raw_size or session.RAW_SIZE)
    return {file: metered(file, images[file], exposure) for file, *_, exposure in session.SAMPLE_SHOTS}


def spp_for_noise(noise: float, spp: int, target: float) -> int:
    """The samples per pixel at which a render of `noise` at `spp` reaches `target` (Monte Carlo noise falls as
    1 / sqrt(spp)), in whole passes of MAX_SPP_PER_PASS (a power of two, as `ldsampler` takes); never fewer
    than `spp`.

    >>> spp_for_noise(0.145, 256, 0.048), spp_for_noise(0.04, 256, 0.05)
    (2560, 256)
    """
    from swatchlab.demo.truth import MAX_SPP_PER_PASS

    if not (noise > 0 and target > 0 and spp >= 1):
        raise ValueError(f"spp for noise {noise} at {spp} spp to reach {target}: expected positive values")
    needed = max(spp, math.ceil(spp * (noise / target) ** 2))
    return -(-needed // MAX_SPP_PER_PASS) * MAX_SPP_PER_PASS


def _photo_record(file: str, material: str, split: str, layout, exposure, spp: int, first: np.ndarray,
                  second: np.ndarray, configuration, raw_size: tuple[int, int], seconds: list[dict]) -> dict:  # fmt: skip
    """settings.json's entry for one photograph: how it was made and what its renders measure."""
    image = 0.5 * (first + second)
    period, prominence = weave_period_px(image)
    through_optics = [_optics(render, exposure) for render in (first, second)]
    return {
        "material": material,
        "split": split,
        "layout": {**asdict(layout), "back_lit": layout.back_lit},
        "exposure": {"iso": exposure.iso, "exposure_s": exposure.exposure_s, "f_number": exposure.f_number},
        "spp": spp,
        "render_noise": relative_noise(first, second),
        "render_noise_median": median_relative_noise(first, second),
        "render_noise_through_optics": relative_noise(*through_optics),
        "sensor_noise": sensor_noise(image, exposure),
        "weave_period_px": period,
        "weave_prominence": prominence,
        "yarn_period_px": yarn_period_px(configuration, material, raw_size[1]),
        "render_seconds": seconds,
    }


def _write_settings(folder: Path, settings: dict) -> None:
    target = folder / "settings.json"
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(settings, indent=2) + "\n")
    tmp.replace(target)


def write_demo_captures(folder: str | Path, truth: TruthSettings | dict[str, TruthSettings], *,
                        raw_size: tuple[int, int] | None = None, progress=print) -> dict:  # fmt: skip
    """Render the demo session into `folder` (the manifest, the chart, the dark frame, the flats, every sample
    shot as the mean of two independently seeded truth renders, through the demo's lens and camera, and its
    bracket's other exposures) and write `settings.json` beside the DNGs: the truth settings, the camera model
    and the sample camera's lens intrinsics, and per photograph its render noise, weave period,
    expected yarn period and render times (wall and CPU seconds). `truth`: one for every material, or one
    per material (silk needs more samples than cotton). Returns what settings.json holds."""
    from ingest.manifest import load_session
    from swatchlab.demo import session

    raw_size = raw_size or session.RAW_SIZE
    folder = Path(folder)
    session.write_manifest(folder)
    shots = {shot.file: shot for shot in load_session(folder).shots}
    started = time.perf_counter()
    renders, seconds = [], [{}, {}]
    per_material = {material: truth[material] if isinstance(truth, dict) else truth for material in session.MATERIALS}
    for k, shift in enumerate((0, NOISE_SEED_OFFSET)):
        seeded = {material: replace(chosen, seed=chosen.seed + shift) for material, chosen in per_material.items()}
        renders.append(session.truth_images(folder, seeded, raw_size=raw_size, render_seconds=seconds[k]))
        progress(f"truth renders {k + 1} of 2 (seeds + {shift}): {time.perf_counter() - started:.1f} s")
    first, second = renders
    images = {file: 0.5 * (first[file] + second[file]) for file in first}
    session.write_captures(folder, images)
    photos = {
        file: _photo_record(file, material, split, layout, exposure, per_material[material].spp, first[file],
                            second[file], shots[file].configuration, raw_size, [seconds[0][file], seconds[1][file]])
        for file, material, split, layout, exposure in session.SAMPLE_SHOTS
    }  # fmt: skip
    settings = {
        "truth": {material: chosen.to_dict(material) for material, chosen in per_material.items()},
        "renders_averaged": 2,
        "noise_seed_offset": NOISE_SEED_OFFSET,
        "raw_size": list(raw_size),
        "output_binning": OUTPUT_BINNING,
        "camera": session.CAMERA.to_dict(),
        "lens_intrinsics": asdict(session.LENS),
        "focal_length_m": session.FOCAL_LENGTH_M,
        "photos": photos,
        "seconds": time.perf_counter() - started,
    }
    _write_settings(folder, settings)
    return settings


def redo_demo_captures(folder: str | Path, files: list[str], *, target_noise: float, progress=print) -> dict:
    """Render sample shots `files` of the session that `write_demo_captures` wrote into `folder` again, each at
    the spp its recorded noise through the optics says reaches `target_noise` (`spp_for_noise`), as the mean of
    two renders with independent seeds again, at its material's truth settings and the seeds it drew first; meter
    its exposure on the new render (`metered`); write its DNG (and its bracket's) and its record in settings.json
    before the next shot starts, so a run stopped part-way keeps every shot it finished. Returns settings.json's
    contents. The exposures metered are the shots' own in the DNG and settings.json: copy them into
    `SAMPLE_EXPOSURES` (the script prints the lines)."""
    from ingest.manifest import load_session
    from swatchlab.demo import session
    from swatchlab.demo.chart import simulate_chart_photo
    from swatchlab.demo.truth import truth_photos

    folder = Path(folder)
    path = folder / "settings.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no settings.json; write the whole session first (write_demo_captures)")
    settings = json.loads(path.read_text())
    known = {file: (material, split, layout, exposure) for file, material, split, layout, exposure in session.SAMPLE_SHOTS}
    unknown = [file for file in files if file not in known or file not in settings["photos"]]
    if unknown:
        raise ValueError(f"redo {', '.join(unknown)}: not a sample shot of {path} (its shots: "
                         f"{', '.join(settings['photos'])})")  # fmt: skip
    raw_size = tuple(settings["raw_size"])
    height, width = raw_size
    shots = {shot.file: shot for shot in load_session(folder).shots}
    chart_shot = next(shot for shot in shots.values() if shot.role == "chart")
    scale = simulate_chart_photo(chart_shot.configuration, (width, height), spp=32).scale
    started = time.perf_counter()
    for number, file in enumerate(files, start=1):
        material, split, layout, exposure = known[file]
        recorded = settings["photos"][file]
        fields = {k: v for k, v in settings["truth"][material].items() if k != "offset_m"}
        truth = TruthSettings(**{**fields, "offset_yarns": tuple(fields["offset_yarns"])})
        old_spp = recorded.get("spp", truth.spp)
        spp = spp_for_noise(recorded["render_noise_through_optics"], old_spp, target_noise)
        index = [f for f, m, *_ in session.SAMPLE_SHOTS if m == material].index(file)
        seconds: list[dict] = []
        # both renders in one call, so one scene: the second's seeds are the whole session's second render's
        renders = truth_photos([shots[file].configuration] * 2, material, session.MATERIALS[material], (width, height),
                               scale=scale, settings=truth, spp_per_shot=[spp, spp],
                               seed_indices=[index, index + NOISE_SEED_OFFSET], render_seconds=seconds)  # fmt: skip
        image = 0.5 * (renders[0] + renders[1])
        chosen = metered(file, image, exposure)
        session.write_sample_capture(folder, file, image, chosen)
        settings["photos"][file] = _photo_record(file, material, split, layout, chosen, spp, *renders,
                                                 shots[file].configuration, raw_size, seconds)  # fmt: skip
        settings["seconds"] = settings.get("seconds", 0.0) + sum(t["wall_s"] for t in seconds)
        _write_settings(folder, settings)
        progress(f"{file} ({number} of {len(files)}): {old_spp} -> {spp} spp, noise through the optics "
                 f"{recorded['render_noise_through_optics']:.3f} -> "
                 f"{settings['photos'][file]['render_noise_through_optics']:.3f}, "
                 f"{time.perf_counter() - started:.0f} s so far")  # fmt: skip
    return settings
