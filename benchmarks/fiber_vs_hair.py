"""The fiber BCSDF against Mitsuba's built-in `hair` BSDF on the same curves, and its noise against time.

    python benchmarks/fiber_vs_hair.py [--repeats 5] [--spp 64] [--out benchmarks/out]

1. Time per sample after a warm-up render (kernels compile on the first one),
   both BSDFs on the same fibers, camera, light, integrator and spp, measured
   alternately; medians and their ratio (goal <= 1.0: two lobes must not cost
   more than hair's three). At equal work (direct light, depth 2) and for one
   BSDF call alone; full paths are shown too, where albedo sets path length.
2. The fiber model's relative RMS error against a 16x-spp reference, over spp,
   against render time: a PNG plot and a table.
"""

from __future__ import annotations

import argparse
import math
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from configuration import Camera, Configuration, Light, SamplePlacement, Spectrum
from render_backend.geometry.fabric_presets import PRESETS
from render_backend.mitsuba_setup import load_mitsuba
from render_backend.models.fiber import fiber_shapes
from render_backend.quality import quality_preset
from render_backend.scene import build_scene
from render_backend.visibility import sample_fibers

RESOLUTION = (96, 72)


def bench_configuration() -> Configuration:
    elevation = math.radians(55)
    return Configuration(
        camera=Camera((0.0, -0.06 * math.cos(elevation), 0.06 * math.sin(elevation)), (0, 0, 0), (0, 0, 1), 10.0),
        light=Light((0.04, -0.03, 0.08), Spectrum("d65"), 0.02),
        sample=SamplePlacement((0.05, 0.05)),
    )


def timed_render(mi, scene, spp: int, seed: int) -> tuple[np.ndarray, float]:
    import drjit as dr

    started = time.perf_counter()
    image = mi.render(scene, seed=seed, spp=spp)
    dr.sync_thread()
    return np.array(image), time.perf_counter() - started


def register_python_floor(mi) -> str:
    """A constant Python BSDF: what any Python plugin costs in the megakernel before its own arithmetic."""
    import drjit as dr

    class ConstantPythonBSDF(mi.BSDF):
        def __init__(self, props):
            super().__init__(props)
            glossy = mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.GlossyTransmission | mi.BSDFFlags.FrontSide
            self.m_components = [glossy, mi.BSDFFlags.Null | mi.BSDFFlags.BackSide]
            self.m_flags = glossy | mi.BSDFFlags.Null | mi.BSDFFlags.BackSide

        def sample(self, ctx, si, sample1, sample2, active=True):
            bs = dr.zeros(mi.BSDFSample3f)
            bs.wo = mi.warp.square_to_uniform_sphere(sample2)
            bs.pdf = mi.warp.square_to_uniform_sphere_pdf(bs.wo)
            bs.eta = 1.0
            bs.sampled_type = mi.UInt32(+mi.BSDFFlags.GlossyReflection)
            bs.sampled_component = mi.UInt32(0)
            return bs, mi.Color3f(0.5)

        def eval(self, ctx, si, wo, active=True):
            return mi.Color3f(0.5 / (4 * dr.pi))

        def pdf(self, ctx, si, wo, active=True):
            return mi.warp.square_to_uniform_sphere_pdf(wo)

        def eval_pdf(self, ctx, si, wo, active=True):
            return self.eval(ctx, si, wo, active), self.pdf(ctx, si, wo, active)

        def traverse(self, callback):
            pass

    mi.register_bsdf("python_floor", lambda props: ConstantPythonBSDF(props))
    return "python_floor"


def bsdf_call_cost(mi, parameters: dict, repeats: int, n: int = 1_000_000) -> dict[str, float]:
    """Median ns for one sample() plus one eval_pdf() on random incident directions, after a warm-up."""
    import drjit as dr

    from render_backend.plugins import fiber_bcsdf

    rng = np.random.default_rng(0)
    plain = {k: list(v) if isinstance(v, tuple) else v for k, v in parameters.items()}
    costs = {}
    for name, spec in (("fiber_bcsdf", {"type": fiber_bcsdf.PLUGIN.name, **plain}), ("hair", {"type": "hair"})):
        bsdf, context, runs = mi.load_dict(spec), mi.BSDFContext(), []
        for _ in range(repeats + 1):
            wi = rng.normal(size=(3, n))
            wi[2] = np.abs(wi[2])
            wi /= np.linalg.norm(wi, axis=0)
            si = dr.zeros(mi.SurfaceInteraction3f, n)
            si.wi = mi.Vector3f(wi.astype(np.float32))
            u = rng.random((3, n)).astype(np.float32)
            dr.eval(si)
            started = time.perf_counter()
            sample, weight = bsdf.sample(context, si, mi.Float(u[0]), mi.Point2f(u[1], u[2]))
            value, pdf = bsdf.eval_pdf(context, si, sample.wo)
            dr.eval(weight, value, pdf)
            dr.sync_thread()
            runs.append((time.perf_counter() - started) / n * 1e9)
        costs[name] = statistics.median(runs[1:])
    return costs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--spp", type=int, default=64)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/out"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    mi = load_mitsuba()
    configuration = bench_configuration()
    quality = quality_preset("standard")
    fibers = sample_fibers(configuration, "cotton", RESOLUTION, quality)
    parameters = PRESETS["cotton"].parameters
    print(
        f"{fibers.count} fibers, {len(fibers.points)} control points, {RESOLUTION[0]}x{RESOLUTION[1]} px, "
        f"{args.spp} spp, variant {mi.variant()}"
    )
    samples = RESOLUTION[0] * RESOLUTION[1] * args.spp
    scenes: dict[tuple[str, int], object] = {}
    with tempfile.TemporaryDirectory() as folder:
        ours = fiber_shapes(mi, fibers, parameters, Path(folder))
        others = {
            "hair": {"type": "hair"},
            "python floor": {"type": register_python_floor(mi)},
            "diffuse (C++)": {"type": "diffuse"},
        }
        variants = {"fiber_bcsdf": ours, **{k: {"fabric": {**ours["fabric"], "bsdf": v}} for k, v in others.items()}}
        # Depth 2 is direct light only: every sample makes the same BSDF calls whatever the albedo.
        # At depth 12 the models' albedos decide how long paths live, not what a BSDF call costs.
        for depth in (2, quality.max_depth):
            depth_quality = replace(quality, max_depth=depth)
            for name, shapes in variants.items():
                if depth == 2 or name in ("fiber_bcsdf", "hair"):
                    scenes[name, depth] = build_scene(mi, configuration, shapes, RESOLUTION, depth_quality, args.spp)
    for scene in scenes.values():
        timed_render(mi, scene, args.spp, seed=0)  # warm-up: compiles the kernels
    times: dict[tuple[str, int], list[float]] = {key: [] for key in scenes}
    for repeat in range(args.repeats):
        for key, scene in scenes.items():
            times[key].append(timed_render(mi, scene, args.spp, seed=1 + repeat)[1])
    per_sample = {key: statistics.median(v) / samples * 1e9 for key, v in times.items()}
    calls = bsdf_call_cost(mi, parameters, args.repeats)
    print("\n| measure | fiber_bcsdf | hair | ratio |")
    print("| --- | ---: | ---: | ---: |")
    for depth in (2, quality.max_depth):
        label = "direct light (depth 2)" if depth == 2 else f"full paths (depth {depth})"
        fiber, reference = per_sample["fiber_bcsdf", depth], per_sample["hair", depth]
        print(f"| {label}, ns / sample | {fiber:.1f} | {reference:.1f} | {fiber / reference:.2f} |")
    print(
        f"| one sample() + eval_pdf(), ns | {calls['fiber_bcsdf']:.1f} | {calls['hair']:.1f} | "
        f"{calls['fiber_bcsdf'] / calls['hair']:.2f} |"
    )
    print(
        f"\nfiber_bcsdf / hair at equal work (depth 2) = "
        f"{per_sample['fiber_bcsdf', 2] / per_sample['hair', 2]:.2f} (goal <= 1.0)"
    )
    floor, diffuse = per_sample["python floor", 2], per_sample["diffuse (C++)", 2]
    print(
        f"a constant Python BSDF costs {floor:.0f} ns / sample against C++ diffuse's {diffuse:.0f}: "
        f"{floor - diffuse:.0f} ns is any Python plugin's dispatch. Above those floors the fiber model's "
        f"two lobes cost {per_sample['fiber_bcsdf', 2] - floor:.0f} ns, hair's three "
        f"{per_sample['hair', 2] - diffuse:.0f} ns."
    )
    scenes = {"fiber_bcsdf": scenes["fiber_bcsdf", quality.max_depth]}

    # Noise against time: the fiber model over spp against a 16x reference.
    ladder = [args.spp // 16, args.spp // 8, args.spp // 4, args.spp // 2, args.spp]
    ladder = [max(spp, 1) for spp in ladder]
    reference, _ = timed_render(mi, scenes["fiber_bcsdf"], 16 * args.spp, seed=999)
    scale = float(np.sqrt(np.mean(reference**2)))
    rows = []
    for spp in ladder:
        errors, seconds = [], []
        for repeat in range(3):
            image, elapsed = timed_render(mi, scenes["fiber_bcsdf"], spp, seed=100 + repeat)
            errors.append(float(np.sqrt(np.mean((image - reference) ** 2))) / scale)
            seconds.append(elapsed)
        rows.append((spp, statistics.median(seconds), statistics.median(errors)))
    print(f"\nrelative RMS error against a {16 * args.spp}-spp reference (medians of 3):")
    print("| spp | seconds | relative RMS error |")
    print("| ---: | ---: | ---: |")
    for spp, seconds, error in rows:
        print(f"| {spp} | {seconds:.3f} | {error:.4f} |")
    slope = np.polyfit(np.log([r[0] for r in rows]), np.log([r[2] for r in rows]), 1)[0]
    print(f"error ~ spp^{slope:.2f} (Monte Carlo: -0.5)")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(5, 3.5), dpi=120)
    axis.loglog([r[1] for r in rows], [r[2] for r in rows], "o-")
    for spp, seconds, error in rows:
        axis.annotate(f"{spp} spp", (seconds, error), textcoords="offset points", xytext=(4, 4), fontsize=8)
    axis.set_xlabel("render time (s)")
    axis.set_ylabel("relative RMS error")
    axis.set_title("Fiber/BCSDF: error against time (cotton)")
    axis.grid(True, which="both", alpha=0.3)
    figure.tight_layout()
    path = args.out / "fiber_noise_vs_time.png"
    figure.savefig(path)
    print(f"\nplot: {path}")


if __name__ == "__main__":
    main()
