"""Speed against accuracy, measured: error against wall time for every dial a user can turn.

    python benchmarks/trade_curves.py [--width 32] [--dials presets density] [--out benchmarks/out]

One configuration (camera at 60 deg, light at 30 deg), the known fiber
parameters, and for each dial the relative RMS error over the sample region
against that model's reference (the same scene at the dial's most accurate
setting and many more samples; the reference's own noise, from its two
independent halves, is taken out of the squared error), and the render's
seconds after a warm-up render of the same scene (kernels compile once):

1. samples per pixel, each model, cotton (reference: 16x the largest spp);
2. fiber density, the fiber model, cotton (reference: density 1 at 4x spp);
3. voxel size, both volume models, cotton (reference: 25 um at 4x spp);
4. demosaic half against full: a rendered photograph mosaicked (RGGB) into a
   real DNG, decoded both ways through rawpy; error against the truth at half
   resolution (full then 2x2-averaged), and decode seconds (median of 5);
5. presets: for each model x material (cotton, silk) x quality preset, the
   sample region's mean radiance as a ratio to final quality's at equal spp
   (`--bias-spp`), its noise, and the preset's render time at its own spp
   over final's at its own (`preset_bias`);
6. path depth: for each model, lit from the front and from under the
   sample, at the known parameters, at a fitted cotton's (the 40-step truth
   recovery's: c_tt 0.85-0.94) and at the domain's bright corner (every u = 1),
   each depth's mean over unbounded paths' (the presets' -1: Russian roulette
   ends them) at the same spp and seeds, its noise, and its render seconds at
   the presets' grid (`depth_bias`).

Two errors: the relative RMS error per pixel (render noise and bias
together: what a gallery shows), and the relative error of the sample region's
mean (the bias alone: what a fit of albedos sees).

Writes trade_curves.png, trade_curves.md (the tables) and trade_curves.json
under --out and prints the tables. Timings are of this machine; quote them
with its core count.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from configuration import fiber_domain_corner
from configuration.sample_region import sample_region_mask
from fit.synthetic_targets import KNOWN_PARAMETERS, apparatus_configuration
from render_backend.quality import QUALITIES
from render_backend.render import render
from render_backend.scene_cache import SceneCache
from render_backend.settings import RenderSettings

MODELS = ("fiber", "volume-bcsdf", "microflake")
MATERIALS = ("cotton", "silk")
DIALS = ("spp", "density", "voxel", "demosaic", "presets", "depth")
# Parameter sets where a fixed path depth shows: the bright ones keep light alive for many bounces.
DEPTH_PARAMETERS = {
    "known": dict(KNOWN_PARAMETERS),
    "fitted cotton": {"c_r": (0.141, 0.140, 0.198), "beta_r_deg": 6.29, "c_tt": (0.846, 0.906, 0.943),
                      "beta_tt_deg": 23.5, "gamma_tt_deg": 34.5},
    "u = 1 corner": fiber_domain_corner(),
}
DEPTH_LIGHTING = {"front-lit": (60.0, 0.0, 30.0), "back-lit": (60.0, 90.0, -40.0)}


class Bench:
    def __init__(self, width: int) -> None:
        self.configuration = apparatus_configuration(60.0, 0.0, 30.0)
        self.resolution = (width, width * 3 // 4)
        self.region = sample_region_mask(self.configuration, self.resolution)
        self.rows: list[dict] = []

    def render(self, model: str, quality, spp: int, seed: int = 0, fabric: str = "cotton", configuration=None,
               parameters=None, scenes=None):  # fmt: skip
        return render(configuration or self.configuration, model, dict(parameters or KNOWN_PARAMETERS),
                      RenderSettings(quality, spp=spp, seed=seed), resolution=self.resolution, fabric=fabric,
                      scenes=scenes)  # fmt: skip

    def timed(self, model: str, quality, spp: int, fabric: str = "cotton"):
        """(result, seconds) after a warm-up render of the same scene at 2 spp."""
        self.render(model, quality, 2, seed=1, fabric=fabric)
        result = self.render(model, quality, spp, fabric=fabric)
        return result, result.seconds

    def error(self, image: np.ndarray, reference) -> tuple[float, float]:
        """(relative RMS error per pixel and channel: noise and bias; relative error of the region's mean,
        signed (+: brighter than the reference): the bias a fit of albedos would see)."""
        first, second = (half[self.region].astype(np.float64) for half in reference.halves)
        expected = 0.5 * (first + second)
        squared = np.mean((image[self.region] - expected) ** 2) - np.mean((first - second) ** 2) / 4
        mean = expected.mean()
        return float(np.sqrt(max(squared, 0.0)) / mean), float((image[self.region].mean() - mean) / mean)

    def region_mean(self, result) -> float:
        return float(result.image[self.region].astype(np.float64).mean())

    def add_preset(self, model: str, material: str, preset: str, spp: int, ratio: float, noise: float,
                   seconds: float, time_ratio: float) -> None:  # fmt: skip
        row = {"dial": "presets", "model": model, "material": material, "setting": preset, "spp": spp,
               "ratio": ratio, "noise": noise, "seconds": seconds, "time_ratio": time_ratio}  # fmt: skip
        self.rows.append(row)
        print(f"presets    {model:13s} {material:7s} {preset:>9s} {spp:5d} spp  mean / final {ratio:.4f} "
              f"+- {noise:.4f}  {seconds:7.2f} s, x{time_ratio:.3f} of final's time", flush=True)  # fmt: skip

    def add(self, dial: str, model: str, setting: str, spp: int, errors: tuple[float, float], seconds: float) -> None:
        error, bias = errors
        row = {"dial": dial, "model": model, "setting": setting, "spp": spp, "error": error, "bias": bias,
               "seconds": seconds}  # fmt: skip
        self.rows.append(row)
        print(f"{dial:10s} {model:13s} {setting:>10s} {spp:6d} spp  error {error:.4f}  mean {bias:+.4f}  "
              f"{seconds:7.2f} s", flush=True)  # fmt: skip


def spp_curves(bench: Bench, spps: list[int]) -> None:
    preview = QUALITIES["preview"]
    for model in MODELS:
        reference = bench.render(model, preview, 16 * spps[-1], seed=99)
        for spp in spps:
            result, seconds = bench.timed(model, preview, spp)
            bench.add("spp", model, str(spp), spp, bench.error(result.image, reference), seconds)


def density_curve(bench: Bench, spp: int) -> None:
    preview = QUALITIES["preview"]
    reference = bench.render("fiber", replace(preview, fiber_density=1.0), 4 * spp, seed=99)
    for density in (0.125, 0.25, 0.5, 1.0):
        result, seconds = bench.timed("fiber", replace(preview, fiber_density=density), spp)
        bench.add("density", "fiber", f"{density:g}", spp, bench.error(result.image, reference), seconds)


def voxel_curves(bench: Bench, spp: int) -> None:
    preview = QUALITIES["preview"]
    for model in MODELS[1:]:
        reference = bench.render(model, replace(preview, voxel_size_m=25e-6), 4 * spp, seed=99)
        for microns in (200, 100, 50, 25):
            quality = replace(preview, voxel_size_m=microns * 1e-6)
            result, seconds = bench.timed(model, quality, spp)
            bench.add("voxel", model, f"{microns} um", spp, bench.error(result.image, reference), seconds)


def demosaic_dial(bench: Bench) -> None:
    from ingest.dng_writer import write_dng
    from ingest.raw_decode import RawFile
    from ingest.synthetic_capture import mosaic_from_linear

    width, height = 2 * bench.resolution[0], 2 * bench.resolution[1]
    truth = render(bench.configuration, "fiber", dict(KNOWN_PARAMETERS), RenderSettings("preview", spp=256),
                   resolution=(width, height), fabric="cotton").image.astype(np.float64)  # fmt: skip
    scale = 0.8 / max(float(np.percentile(truth, 99.5)), 1e-9)
    truth = np.clip(truth * scale, 0, 1)
    black, white = (512, 512, 512, 512), 16383
    mosaic = mosaic_from_linear(truth, black_levels=black, white_level=white, gain=white - 512)
    small_truth = truth.reshape(height // 2, 2, width // 2, 2, 3).mean(axis=(1, 3))
    region = bench.region
    with tempfile.TemporaryDirectory() as folder:
        path = write_dng(Path(folder) / "photo.dng", mosaic, black_levels=black, white_level=white)
        for mode in ("half", "full"):
            seconds = []
            for _ in range(5):
                started = time.perf_counter()
                with RawFile.open(path) as raw:
                    image = raw.decode(mode).rgb.astype(np.float64)
                seconds.append(time.perf_counter() - started)
            if mode == "full":
                image = image.reshape(height // 2, 2, width // 2, 2, 3).mean(axis=(1, 3))
            # the camera's white balance and colour matrix are the decoder's and the calibration's business:
            # compare after the per-channel gain that matches the region's means (so no "error of the mean")
            gain = small_truth[region].mean(axis=0) / image[region].mean(axis=0)
            error = np.sqrt(np.mean((image[region] * gain - small_truth[region]) ** 2)) / small_truth[region].mean()
            bench.add("demosaic", "photo", mode, 0, (float(error), float("nan")), statistics.median(seconds))


def preset_bias(bench: Bench, spp: int, models=MODELS, materials=MATERIALS, seeds: tuple[int, int] = (0, 1),
                time_divisor: int = 1) -> None:  # fmt: skip
    """Per model x material x preset: the sample region's mean radiance over final quality's, both at `spp`
    (equal noise) and the same Monte Carlo seed (common random numbers: where two presets differ only in path
    depth, their paths agree up to the shorter depth, so the ratio's noise is far below either mean's). Two
    seeds: the ratio is their mean, its noise half their spread (the standard error of a mean of two). The
    time ratio is the preset's render at its own spp over final's at its own, each after a warm-up (with
    `time_divisor`, every preset's own spp divided by it, at least 2: cheaper, and the same ratios where the
    time grows as the spp, which it does for the volume models; not for the fiber model, whose scene building
    costs as much as a preview's samples). Presets whose dials (all but spp) are equal render the same image
    at equal spp: measured once."""
    final = QUALITIES["final"]

    def dials(quality):
        return replace(quality, name="", spp=0)

    for model in models:
        for material in materials:
            final_means = [bench.region_mean(bench.render(model, final, spp, seed, material)) for seed in seeds]
            measured = {dials(final): [1.0, 1.0]}
            timings = {}
            for name, quality in QUALITIES.items():
                if dials(quality) not in measured:
                    means = [bench.region_mean(bench.render(model, quality, spp, seed, material)) for seed in seeds]
                    measured[dials(quality)] = [m / f for m, f in zip(means, final_means, strict=True)]
                timed_spp = max(2, quality.spp // time_divisor)
                timings[name] = bench.timed(model, quality, timed_spp, material)[1]
            for name, quality in QUALITIES.items():
                ratios = measured[dials(quality)]
                bench.add_preset(model, material, name, max(2, quality.spp // time_divisor), float(np.mean(ratios)),
                                 abs(ratios[0] - ratios[1]) / 2, timings[name], timings[name] / timings["final"])  # fmt: skip


def depth_bias(bench: Bench, spp: int, models=MODELS, depths=(6, 12, 24, 64), seeds: tuple[int, int] = (0, 1)) -> None:
    """Per model x parameter set x lighting: each fixed path depth's sample-region mean over unbounded paths'
    (preview's dials otherwise), both at `spp` and the same two seeds (common random numbers: the paths agree
    up to the shorter depth), the ratio's noise (half the seeds' spread) and each depth's seconds at `spp`
    (the median of the seeds', each on its scene built by a warm-up render: the samples' time)."""
    preview = QUALITIES["preview"]
    scenes = SceneCache()
    for model in models:
        for lighting, angles in DEPTH_LIGHTING.items():
            configuration = apparatus_configuration(*angles)
            region = sample_region_mask(configuration, bench.resolution)
            for label, parameters in DEPTH_PARAMETERS.items():
                means, seconds = {}, {}
                for depth in (*depths, -1):
                    quality = replace(preview, name=f"depth {depth}", max_depth=depth)
                    bench.render(model, quality, 2, 99, configuration=configuration, parameters=parameters,
                                 scenes=scenes)  # fmt: skip
                    results = [bench.render(model, quality, spp, seed, configuration=configuration,
                                            parameters=parameters, scenes=scenes) for seed in seeds]  # fmt: skip
                    means[depth] = [float(r.image[region].astype(np.float64).mean()) for r in results]
                    seconds[depth] = statistics.median(r.seconds for r in results)
                for depth in (*depths, -1):
                    ratios = [m / u for m, u in zip(means[depth], means[-1], strict=True)]
                    row = {"dial": "depth", "model": model, "lighting": lighting, "parameters": label,
                           "setting": "unbounded" if depth == -1 else str(depth), "spp": spp,
                           "ratio": float(np.mean(ratios)), "noise": abs(ratios[0] - ratios[1]) / 2,
                           "seconds": seconds[depth], "time_ratio": seconds[depth] / seconds[-1]}  # fmt: skip
                    bench.rows.append(row)
                    print(f"depth      {model:13s} {lighting:9s} {label:14s} {row['setting']:>9s}  mean / unbounded "
                          f"{row['ratio']:.4f} +- {row['noise']:.4f}  {row['seconds']:6.2f} s, "
                          f"x{row['time_ratio']:.2f} of unbounded's", flush=True)  # fmt: skip


def depth_table(rows: list[dict]) -> str:
    lines = ["| model | lighting | parameters | path depth | mean / unbounded's | its noise (2 seeds) | seconds | "
             "time / unbounded's |", "| --- | --- | --- | --- | ---: | ---: | ---: | ---: |"]  # fmt: skip
    lines += [f"| {r['model']} | {r['lighting']} | {r['parameters']} | {r['setting']} | {r['ratio']:.4f} | "
              f"{r['noise']:.4f} | {r['seconds']:.3g} | {r['time_ratio']:.2f} |" for r in rows if r["dial"] == "depth"]  # fmt: skip
    return "\n".join(lines)


def table(rows: list[dict]) -> str:
    lines = ["| dial | model | setting | spp | relative RMS error | error of the mean | seconds |",
             "| --- | --- | --- | ---: | ---: | ---: | ---: |"]  # fmt: skip
    lines += [f"| {r['dial']} | {r['model']} | {r['setting']} | {r['spp'] or ''} | {r['error']:.4f} | "
              f"{'' if math.isnan(r['bias']) else format(r['bias'], '+.4f')} | {r['seconds']:.3g} |"
              for r in rows if r["dial"] not in ("presets", "depth")]  # fmt: skip
    return "\n".join(lines)


def preset_table(rows: list[dict], bias_spp: int) -> str:
    lines = [f"| model | material | preset | mean / final's (both {bias_spp} spp) | its noise (2 seeds) | timed at spp | "
             "seconds | time / final's |", "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: |"]  # fmt: skip
    lines += [f"| {r['model']} | {r['material']} | {r['setting']} | {r['ratio']:.4f} | {r['noise']:.4f} | {r['spp']} | "
              f"{r['seconds']:.3g} | {r['time_ratio']:.3f} |" for r in rows if r["dial"] == "presets"]  # fmt: skip
    return "\n".join(lines)


def plot(rows: list[dict], path: Path, cores: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("spp", "samples per pixel"), ("density", "fiber density (fiber model)"),
              ("voxel", "voxel size (volume models)")]  # fmt: skip
    figure, axes = plt.subplots(1, 5, figsize=(22, 4.2))
    for axis, (dial, title) in zip(axes, panels, strict=False):
        for model in dict.fromkeys(r["model"] for r in rows if r["dial"] == dial):
            points = [r for r in rows if r["dial"] == dial and r["model"] == model]
            axis.plot([p["seconds"] for p in points], [p["error"] for p in points], "o-", label=model)
            for p in points:
                axis.annotate(p["setting"], (p["seconds"], p["error"]), fontsize=7, xytext=(3, 3),
                              textcoords="offset points")  # fmt: skip
        axis.set(xscale="log", yscale="log", xlabel=f"seconds ({cores} cores)", ylabel="relative RMS error",
                 title=title)  # fmt: skip
        axis.legend(fontsize=8)
        axis.grid(True, which="both", alpha=0.3)
    presets = [r for r in rows if r["dial"] == "presets"]
    for model, material in dict.fromkeys((r["model"], r["material"]) for r in presets):
        points = [r for r in presets if (r["model"], r["material"]) == (model, material)]
        axes[3].plot(
            [p["time_ratio"] for p in points], [p["ratio"] for p in points], "o-", label=f"{model}, {material}"
        )
        for p in points:
            axes[3].annotate(p["setting"], (p["time_ratio"], p["ratio"]), fontsize=7, xytext=(3, 3),
                             textcoords="offset points")  # fmt: skip
    axes[3].axhspan(0.97, 1.03, color="green", alpha=0.1, label="within 3% of final")
    axes[3].set(xscale="log", xlabel="render time / final's", ylabel="mean radiance / final's (equal spp)",
                title="quality presets")  # fmt: skip
    axes[3].legend(fontsize=7)
    axes[3].grid(True, which="both", alpha=0.3)
    demosaic = [r for r in rows if r["dial"] == "demosaic"]
    axes[4].bar([r["setting"] for r in demosaic], [r["error"] for r in demosaic])
    for index, r in enumerate(demosaic):
        axes[4].annotate(f"{1000 * r['seconds']:.1f} ms", (index, r["error"]), ha="center", xytext=(0, 3),
                         textcoords="offset points")  # fmt: skip
    axes[4].set(ylabel="relative RMS error (half resolution)", title="demosaic (decode time above)")
    figure.tight_layout()
    figure.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--width", type=int, default=32, help="image width (height is 3/4 of it)")
    parser.add_argument("--spp", type=int, nargs="+", default=[4, 16, 64, 256], help="the spp curve's points")
    parser.add_argument("--dial-spp", type=int, default=64, help="spp of the density and voxel curves")
    parser.add_argument("--bias-spp", type=int, default=64, help="spp of every preset's and final's bias renders")
    parser.add_argument(
        "--time-divisor",
        type=int,
        default=1,
        help="time each preset at its own spp divided by this (cheaper where the time grows as the spp)",
    )
    parser.add_argument("--models", nargs="+", choices=MODELS, default=list(MODELS), help="the presets' models")
    parser.add_argument("--materials", nargs="+", choices=MATERIALS, default=list(MATERIALS),
                        help="the presets' materials")  # fmt: skip
    parser.add_argument("--dials", nargs="+", choices=DIALS, default=list(DIALS),
                        help="measure only these; the others' rows are kept from the last run's trade_curves.json")  # fmt: skip
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "out")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    bench = Bench(args.width)
    started = time.perf_counter()
    measures = {"spp": lambda: spp_curves(bench, args.spp), "density": lambda: density_curve(bench, args.dial_spp),
                "voxel": lambda: voxel_curves(bench, args.dial_spp), "demosaic": lambda: demosaic_dial(bench),
                "presets": lambda: preset_bias(bench, args.bias_spp, args.models, args.materials,
                                                    time_divisor=args.time_divisor),
                "depth": lambda: depth_bias(bench, args.bias_spp, args.models)}  # fmt: skip
    for dial in args.dials:
        measures[dial]()
    saved = args.out / "trade_curves.json"
    if set(args.dials) != set(DIALS) and saved.is_file():
        kept = [row for row in json.loads(saved.read_text()) if row["dial"] in DIALS and row["dial"] not in args.dials]
        bench.rows = sorted(kept + bench.rows, key=lambda row: DIALS.index(row["dial"]))
    saved.write_text(json.dumps(bench.rows, indent=1))
    cores = os.cpu_count() or 1
    text = table(bench.rows) + "\n\n" + preset_table(bench.rows, args.bias_spp) + "\n\n" + depth_table(bench.rows)
    header = (f"Trade curves, {bench.resolution[0]}x{bench.resolution[1]}, {cores} cores "
              f"(this run: {', '.join(args.dials)}, {time.perf_counter() - started:.0f} s)\n\n")  # fmt: skip
    (args.out / "trade_curves.md").write_text(header + text + "\n")
    plot(bench.rows, args.out / "trade_curves.png", cores)
    print("\n" + header + text)
    print(f"\nwrote {args.out / 'trade_curves.png'} and {args.out / 'trade_curves.md'}")


if __name__ == "__main__":
    main()
