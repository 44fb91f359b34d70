"""The levers on the demo's truth photographs: their own Monte Carlo noise per output pixel, and their time.

    python benchmarks/truth_noise.py [--crop 64x48] [--spp 16]

On a crop of the demo's cotton_01 and silk_01 shots (the demo's framing, 21 um of fabric per photosite; the
crop's field of view scaled down with its width), each case renders the shot twice with independent Monte
Carlo seeds (`truth_photos` at seeds s and s + 1 on one built scene). Its noise is one render's: sqrt(2) times
half the RMS difference of the two renders' output-pixel luminance (2 x 2 photosites, `--demosaic half`), over
the mean (`swatchlab.demo.captures.relative_noise`). Its time is the second render's (the first compiles the
kernels). The levers: spp, the sampler, the path depth (with the bias of a shorter path: how far the mean moves
from depth 12's, against that difference's standard error), spectral or RGB, the camera's lens and OLPF
(applied to both renders: free), and the framing (a photosite seeing 2 x 2 of the demo's).

Prints one table (Markdown) and, from it, the samples per pixel each material's photographs need for 5 % noise
per output pixel at the demo's 320 x 240 photosites, and how long one shot then takes on this machine.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace

import numpy as np

from swatchlab.demo import session
from swatchlab.demo.captures import luminance, median_relative_noise, output_pixels, relative_noise
from swatchlab.demo.truth import SAMPLERS, TruthSettings, truth_photos

TARGET_NOISE = 0.05
SHOTS = {"cotton": "cotton_01.dng", "silk": "silk_01.dng"}


def _configuration(file: str, crop: tuple[int, int], footprint_scale: float):
    """The demo shot's configuration, its field of view cut to `crop` photosites of the demo's width, each
    photosite `footprint_scale` times the demo's."""
    import tempfile

    from ingest.manifest import load_session

    with tempfile.TemporaryDirectory(prefix="swatchlab-truth-noise-") as folder:
        session.write_manifest(folder)
        shot = next(s for s in load_session(folder).shots if s.file == file)
    configuration = shot.configuration
    half_width = math.tan(math.radians(configuration.camera.fov_deg) / 2) * crop[0] * footprint_scale
    fov_deg = math.degrees(2 * math.atan(half_width / session.RAW_SIZE[1]))
    return replace(configuration, camera=replace(configuration.camera, fov_deg=fov_deg)), shot


def _renders(material: str, crop, truth: TruthSettings, footprint_scale: float = 1.0):
    """Two independently seeded truth renders of the crop, and the second's seconds."""
    configuration, _ = _configuration(SHOTS[material], crop, footprint_scale)
    seconds: list[dict] = []
    images = truth_photos([configuration, configuration], material, session.MATERIALS[material], crop,
                          scale=1.0, settings=truth, render_seconds=seconds)  # fmt: skip
    return images, seconds[1]


def _measured(images, seconds: dict, spp: int) -> dict:
    first, second = images
    noise = math.sqrt(2) * relative_noise(first, second)
    median = math.sqrt(2) * median_relative_noise(first, second)
    pixels = first.shape[0] * first.shape[1] // 4
    mean = 0.5 * float(np.mean(luminance(output_pixels(first)) + luminance(output_pixels(second))))
    return {"noise": noise, "median_noise": median, "seconds": seconds["wall_s"], "cpu_seconds": seconds["cpu_s"], "mean": mean, "mean_error": noise * mean / math.sqrt(2 * pixels),
            "spp": spp}  # fmt: skip


def _through_optics(material: str, images):
    exposure = next(e for f, *_, e in session.SAMPLE_SHOTS if f == SHOTS[material])
    return [session.CAMERA.lens.apply(image, exposure.f_number, session.CAMERA.sensor.pixel_pitch_m)
            for image in images]  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--crop", default="64x48", help="photosites rendered, WxH (default 64x48)")
    parser.add_argument("--spp", type=int, default=16, help="the base case's samples per pixel (default 16)")
    args = parser.parse_args()
    crop = tuple(int(v) for v in args.crop.lower().split("x"))
    base = TruthSettings(spp=args.spp)
    cases = [("base: independent, depth 12, spectral", {}, {}),
             (f"spp {args.spp // 4}", {"spp": args.spp // 4}, {}),
             *((f"sampler {name}", {"sampler": name}, {}) for name in SAMPLERS[1:]),
             ("depth 4", {"max_depth": 4}, {}), ("depth 6", {"max_depth": 6}, {}), ("depth 24", {"max_depth": 24}, {}),
             ("no Russian roulette (rr_depth 12)", {"rr_depth": 12}, {}),
             ("RGB (not the camera's colours)", {"spectral": False}, {}),
             ("lens + OLPF (the camera's)", {}, {"optics": True}),
             ("photosite 2x2 the demo's", {}, {"footprint_scale": 2.0})]  # fmt: skip
    rows = {}
    for material in SHOTS:
        base_images = None
        for label, changes, options in cases:
            truth = replace(base, **changes)
            if options.get("optics"):  # the base renders through the camera's optics: no render
                images, seconds = _through_optics(material, base_images[0]), base_images[1]
            else:
                images, seconds = _renders(material, crop, truth, options.get("footprint_scale", 1.0))
                base_images = base_images or (images, seconds)
            rows[material, label] = result = _measured(images, seconds, truth.spp)
            print(f"  {material:6s} {label:40s} noise {result['noise']:.3f}  {result['seconds']:.2f} s"
                  f" ({result['cpu_seconds']:.2f} CPU s)", flush=True)  # fmt: skip
    print(f"\nTruth photographs' render noise per output pixel (one render), crop {crop[0]}x{crop[1]} photosites of "
          f"the demo's framing; time of one render of the crop (this machine, Dr.Jit LLVM)\n")  # fmt: skip
    print("| material | case | spp | noise (RMS) | noise (median) | RMS x sqrt(spp) | vs base | s / render |"
          " CPU s / render | mean vs depth 12 |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for (material, label), result in rows.items():
        base_row = rows[material, cases[0][0]]
        bias = ""
        if label.startswith("depth"):
            change = result["mean"] / base_row["mean"] - 1
            error = math.hypot(result["mean_error"] / result["mean"], base_row["mean_error"] / base_row["mean"])
            bias = f"{100 * change:+.1f} % +- {100 * error:.1f}"
        print(f"| {material} | {label} | {result['spp']} | {result['noise']:.3f} | {result['median_noise']:.3f} | "
              f"{result['noise'] * math.sqrt(result['spp']):.2f} | {result['noise'] / base_row['noise']:.2f} | "
              f"{result['seconds']:.2f} | {result['cpu_seconds']:.2f} | {bias} |")  # fmt: skip
    print(f"\nFor {100 * TARGET_NOISE:.0f} % per output pixel at the demo's {session.RAW_SIZE[1]}x{session.RAW_SIZE[0]} "
          "photosites (noise falling as 1 / sqrt(spp), time growing with spp x pixels):")  # fmt: skip
    scale_pixels = session.RAW_SIZE[0] * session.RAW_SIZE[1] / (crop[0] * crop[1])
    for material in SHOTS:
        for label in (cases[0][0], *(f"sampler {name}" for name in SAMPLERS[1:])):
            result = rows[material, label]
            spp = result["spp"] * (result["noise"] / TARGET_NOISE) ** 2
            seconds = result["seconds"] * scale_pixels * spp / result["spp"]
            cpu = result["cpu_seconds"] * scale_pixels * spp / result["spp"]
            through_optics = (
                rows[material, "lens + OLPF (the camera's)"]["noise"] / rows[material, cases[0][0]]["noise"]
            )
            optics_spp = spp * through_optics**2
            print(f"  {material:6s} {label:40s} {spp:8.0f} spp, {seconds / 60:7.1f} min a shot "
                  f"({cpu / 60:.1f} CPU min); through the camera's optics {optics_spp:.0f} spp, "
                  f"{cpu / 60 * through_optics**2:.1f} CPU min")  # fmt: skip


if __name__ == "__main__":
    main()
