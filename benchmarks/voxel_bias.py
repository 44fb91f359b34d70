"""What in a coarse voxel moves a volume model's answer: the bias of 100 um voxels against 25 um, taken apart.

    python benchmarks/voxel_bias.py [--models microflake volume-bcsdf] [--materials cotton] [--spp 64]

The volume presets' voxel size moves the sample region's mean radiance (preview's 100 um render
Volume/microflake cotton x1.21 as bright as final's 25 um; README, "Speed against accuracy"). A coarse voxel
differs from the 64 fine ones it covers in two ways: its extinction is spread evenly over it, and its one
orientation (the principal direction of its fibers) replaces theirs. This benchmark renders grids that change
one at a time, and one candidate correction, each as a scanned grid (`ScannedFabric`: a grid is rendered as it
is given, at final's cap and path depth), against the 25 um grid of the same fibers:

- `100 um`: the coarse grid as `voxelise` makes it;
- `100 um, transmittance kept`: each coarse voxel's extinction set so that its transmittance along x, y and z
  (the mean of exp(-optical depth) over its 4 x 4 columns of fine voxels, averaged over the three axes) is the
  fine grid's; the candidate correction for the unresolved clumping of fibers;
- `25 um, coarse orientations`: the fine extinction, each voxel with the orientation of its coarse voxel;
- `25 um, coarse extinction`: the fine orientations, each voxel with the extinction of its coarse voxel.

The bench is `trade_curves.py`'s (camera at 60 deg, light at 30 deg in front, 32 x 24, the known fiber
parameters), the fibers those of final quality's render. Prints per model and material each variant's mean
over the 25 um grid's (both at `--spp`, seeds 0 and 1, paired: the mean of the two ratios, and half their
spread) and each grid's transmittance straight down through the sample (the mean over its area), and
writes voxel_bias.json to `--out`.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from configuration.sample_region import sample_region_mask
from fit.synthetic_targets import KNOWN_PARAMETERS, apparatus_configuration
from render_backend.geometry.voxel_grid import ScannedFabric, VoxelGrid, voxelise
from render_backend.quality import QUALITIES
from render_backend.render import render
from render_backend.settings import RenderSettings
from render_backend.visibility import sample_fibers

FINE_M, FACTOR = 25e-6, 4
# The radius that turns a grid's extinction into the volume fraction a scan file holds (sigma_t = 2 f / (pi r));
# any value gives back the same sigma_t.
_SCAN_RADIUS_M = 1e-5


def blocks(values: np.ndarray, k: int) -> np.ndarray:
    """A [z, y, x] grid zero-padded to multiples of k, as [Z, k, Y, k, X, k] blocks."""
    shape = -(-np.array(values.shape) // k) * k
    padded = np.zeros(shape, dtype=np.float64)
    padded[: values.shape[0], : values.shape[1], : values.shape[2]] = values
    return padded.reshape(shape[0] // k, k, shape[1] // k, k, shape[2] // k, k)


def transmittance_kept(fine: VoxelGrid, k: int) -> np.ndarray:
    """Coarse extinction (1/m) whose transmittance across each coarse voxel, along x, y and z, is the mean
    over the voxel's k x k fine columns of theirs (averaged over the three axes)."""
    cells = blocks(fine.sigma_t, k)
    mean_transmittance = 0.0
    for axis in (1, 3, 5):
        depth = cells.sum(axis=axis) * fine.voxel_size_m
        others = tuple(a - (a > axis) for a in (1, 3, 5) if a != axis)
        mean_transmittance = mean_transmittance + np.exp(-depth).mean(axis=others) / 3.0
    return (-np.log(np.maximum(mean_transmittance, 1e-30)) / (k * fine.voxel_size_m)).astype(np.float32)


def spread(coarse: np.ndarray, k: int, shape: tuple[int, ...]) -> np.ndarray:
    """Each coarse voxel's value on every fine voxel it covers, cut to `shape`."""
    fine = np.repeat(np.repeat(np.repeat(coarse, k, axis=0), k, axis=1), k, axis=2)
    return np.ascontiguousarray(fine[: shape[0], : shape[1], : shape[2]])


def variants(fibers) -> dict[str, VoxelGrid]:
    fine = voxelise(fibers, FINE_M)
    counts = -(-np.array(fine.shape) // FACTOR)  # z, y, x
    size = FINE_M * FACTOR
    coarse = voxelise(fibers, size, bounds=(fine.origin, fine.origin + counts[::-1] * size))
    assert coarse.shape == tuple(counts), (coarse.shape, counts)
    coarse_orientation = spread(coarse.orientation, FACTOR, fine.shape)
    coarse_sigma = spread(coarse.sigma_t, FACTOR, fine.shape)
    return {
        "25 um (the reference)": fine,
        "100 um": coarse,
        "100 um, transmittance kept": replace(coarse, sigma_t=transmittance_kept(fine, FACTOR)),
        "25 um, coarse orientations": replace(
            fine, orientation=np.where((fine.sigma_t > 0)[..., None], coarse_orientation, 0).astype(np.float32)
        ),
        "25 um, coarse extinction": replace(
            fine,
            sigma_t=coarse_sigma,
            orientation=np.where((fine.sigma_t > 0)[..., None], fine.orientation, coarse_orientation),
        ),
    }


def vertical_transmittance(grid: VoxelGrid) -> float:
    return float(np.exp(-grid.sigma_t.astype(np.float64).sum(axis=0) * grid.voxel_size_m).mean())


def as_scan(grid: VoxelGrid, folder: Path, name: str) -> ScannedFabric:
    path = folder / f"{name}.npz"
    fraction = grid.sigma_t.astype(np.float64) * np.pi * _SCAN_RADIUS_M / 2.0
    np.savez(path, density=fraction, orientation=grid.orientation, origin=grid.origin,
             voxel_size_m=grid.voxel_size_m)  # fmt: skip
    return ScannedFabric(path, path, _SCAN_RADIUS_M)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--models", nargs="+", choices=("microflake", "volume-bcsdf"), default=["microflake"])
    parser.add_argument("--materials", nargs="+", default=["cotton"])
    parser.add_argument("--spp", type=int, default=64)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "out")
    args = parser.parse_args()
    configuration = apparatus_configuration(60.0, 0.0, 30.0)
    resolution = (32, 24)
    region = sample_region_mask(configuration, resolution)
    final = QUALITIES["final"]
    rows = []
    started = time.perf_counter()
    for material in args.materials:
        fibers = sample_fibers(configuration, material, resolution, final, seed=0)
        grids = variants(fibers)
        with tempfile.TemporaryDirectory(prefix="voxel-bias-") as folder:
            scans = {name: as_scan(grid, Path(folder), f"grid{i}") for i, (name, grid) in enumerate(grids.items())}
            for model in args.models:
                means = {}
                for name, scan in scans.items():
                    renders = [render(configuration, model, dict(KNOWN_PARAMETERS),
                                      RenderSettings(final, spp=args.spp, seed=seed), resolution=resolution,
                                      fabric=scan) for seed in (0, 1)]  # fmt: skip
                    means[name] = [float(r.image[region].astype(np.float64).mean()) for r in renders]
                    reference = means["25 um (the reference)"]
                    ratios = [m / r for m, r in zip(means[name], reference, strict=True)]
                    row = {"material": material, "model": model, "grid": name, "ratio": float(np.mean(ratios)),
                           "noise": abs(ratios[0] - ratios[1]) / 2,
                           "vertical_transmittance": vertical_transmittance(grids[name])}  # fmt: skip
                    rows.append(row)
                    print(f"[{time.perf_counter() - started:6.0f} s] {material} {model:12s} {name:28s} "
                          f"mean / 25 um's {row['ratio']:.4f} +- {row['noise']:.4f}  vertical transmittance "
                          f"{row['vertical_transmittance']:.3f}", flush=True)  # fmt: skip
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "voxel_bias.json").write_text(json.dumps(rows, indent=1))
    print("\n| material | model | grid | mean / 25 um's | vertical transmittance |\n| --- | --- | --- | ---: | ---: |")
    for r in rows:
        print(f"| {r['material']} | {r['model']} | {r['grid']} | {r['ratio']:.3f} ± {r['noise']:.3f} | "
              f"{r['vertical_transmittance']:.3f} |")  # fmt: skip


if __name__ == "__main__":
    main()
