"""What each appearance model costs, and the volume models' voxel size as a measured dial.

    python benchmarks/model_cost.py [--noise 0.1] [--out benchmarks/out]

One configuration (cotton, camera 60 deg up, light in front at 60 deg, 64 x 48):

1. Voxel size: the microflake render at 200, 100, 50 and 25 um (spp 64, the
   optical-depth cap off): seconds, grid memory, occupied voxels, the mean
   radiance against the fiber model's, and the relative RMS difference from
   the 25 um render (how far each size is from the finest).
2. Each model's time to reach the same relative noise (`--noise`, the
   render's own two-half estimate), doubling spp from 4, and the memory of what
   its scene holds (control points for curves, grids for media).

Writes model_cost.png and prints both tables (Markdown).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from fit.synthetic_targets import apparatus_configuration
from render_backend.geometry.fabric_presets import PRESETS
from render_backend.geometry.voxel_grid import voxelise
from render_backend.models.registry import MODELS
from render_backend.quality import quality_preset
from render_backend.render import render
from render_backend.settings import RenderSettings
from render_backend.visibility import sample_fibers

RESOLUTION = (64, 48)
VOXEL_SIZES_UM = (200, 100, 50, 25)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--noise", type=float, default=0.1)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/out"))
    args = parser.parse_args()
    configuration = apparatus_configuration(60, 90, 60)
    parameters = PRESETS["cotton"].parameters
    preview = quality_preset("preview")
    warm_up = RenderSettings(preview, spp=4)
    render(configuration, "microflake", parameters, warm_up, resolution=(8, 6), fabric="cotton")  # warm-up
    fiber = render(configuration, "fiber", parameters, RenderSettings(preview, spp=256), resolution=RESOLUTION,
                   fabric="cotton")  # fmt: skip
    fibers = sample_fibers(configuration, "cotton", RESOLUTION, preview)

    rows, images = [], {}
    for size in VOXEL_SIZES_UM:
        quality = replace(preview, voxel_size_m=size * 1e-6, max_voxel_optical_depth=None)
        grid = voxelise(fibers, quality.voxel_size_m)
        started = time.perf_counter()
        result = render(configuration, "microflake", parameters, RenderSettings(quality, spp=64), resolution=RESOLUTION,
                        fabric="cotton")  # fmt: skip
        seconds = time.perf_counter() - started
        images[size] = result.image
        memory = grid.sigma_t.nbytes + grid.orientation.nbytes  # what the medium holds
        rows.append([size, seconds, memory / 1e6, grid.occupied, result.image.mean() / fiber.image.mean() - 1])
    finest = images[VOXEL_SIZES_UM[-1]]
    for row, size in zip(rows, VOXEL_SIZES_UM, strict=True):
        row.append(float(np.sqrt(np.mean((images[size] - finest) ** 2)) / finest.mean()))
    print("| voxel size (um) | seconds | grid MB | occupied voxels | mean vs fiber model | rel. RMS vs 25 um |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: |")
    for size, seconds, mb, occupied, mean, rms in rows:
        print(f"| {size} | {seconds:.1f} | {mb:.1f} | {occupied} | {mean:+.1%} | {rms:.3f} |")

    cost = []
    for name in MODELS:
        spp, started = 4, time.perf_counter()
        while True:
            result = render(configuration, name, parameters, RenderSettings(preview, spp=spp), resolution=RESOLUTION,
                            fabric="cotton")  # fmt: skip
            if result.noise <= args.noise or spp >= 4096:
                break
            spp *= 2
        if name == "fiber":
            memory = len(fibers.points) * 16
        else:
            grid = voxelise(fibers, preview.voxel_size_m)
            memory = grid.sigma_t.nbytes + grid.orientation.nbytes
        cost.append((name, spp, result.noise, result.seconds, time.perf_counter() - started, memory / 1e6))
    print(f"\n| model | spp for noise <= {args.noise} | noise | seconds (that render) | seconds (search) | scene MB |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for name, spp, noise, seconds, search, mb in cost:
        print(f"| {name} | {spp} | {noise:.3f} | {seconds:.1f} | {search:.1f} | {mb:.1f} |")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 3, figsize=(14, 4), constrained_layout=True)
    sizes = [r[0] for r in rows]
    axes[0].plot(sizes, [r[5] for r in rows], "o-")
    axes[0].set(xscale="log", xlabel="voxel size (um)", ylabel="relative RMS vs 25 um", title="microflake: voxel size")
    axes[1].plot(sizes, [r[1] for r in rows], "o-", label="seconds")
    axes[1].plot(sizes, [r[2] for r in rows], "s-", label="grid MB")
    axes[1].set(xscale="log", yscale="log", xlabel="voxel size (um)", title="cost")
    axes[1].legend()
    axes[2].bar([c[0] for c in cost], [c[3] for c in cost])
    axes[2].set(ylabel=f"seconds to noise {args.noise}", title="models at equal noise")
    args.out.mkdir(parents=True, exist_ok=True)
    figure.savefig(args.out / "model_cost.png", dpi=110)
    print(f"plot: {args.out / 'model_cost.png'}")


if __name__ == "__main__":
    main()
