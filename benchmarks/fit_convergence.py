"""The speed/accuracy trade of fitting: parameter error and loss against iterations and wall time, per fit quality.

    python benchmarks/fit_convergence.py [--iterations 60] [--out benchmarks/out]

Targets: the eight apparatus configurations of `fit.synthetic_targets`
rendered at 1024 spp from known parameters; every fit starts from the cotton
preset. Each fit quality is (samples per pixel per step, fit resolution); the
same targets are box-averaged to the smaller resolution. Writes
fit_convergence.png (error and loss against iteration and against seconds) and
prints a table: seconds, seconds per step, final worst and mean parameter error
in rescaled units, and the step at which every parameter is first within 0.1.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from fit.fitting import FitSettings, fit
from fit.parameters import parameter_error
from fit.synthetic_targets import KNOWN_PARAMETERS, synthetic_targets
from render_backend.geometry.fabric_presets import PRESETS

# name -> (spp per step, fit width); the targets render at 32 x 24
QUALITIES = {"4 spp, 16 x 12": (4, 16), "4 spp, 32 x 24": (4, 32), "16 spp, 32 x 24": (16, 32)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=60)
    parser.add_argument("--learning-rate", type=float, default=0.05)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/out"))
    args = parser.parse_args()
    start = dict(PRESETS["cotton"].parameters)
    targets = synthetic_targets(KNOWN_PARAMETERS, "cotton", resolution=(32, 24), spp=1024)
    runs = {}
    for name, (spp, width) in QUALITIES.items():
        settings = FitSettings(iterations=args.iterations, learning_rate=args.learning_rate, spp=spp)
        fit(
            [t.box_averaged(t.image.shape[1] // width) for t in targets[:1]],
            "cotton",
            start,
            FitSettings(iterations=1, spp=spp),
        )  # warm-up
        result = fit([t.box_averaged(t.image.shape[1] // width) for t in targets], "cotton", start, settings)
        errors = np.array([parameter_error(step.parameters, KNOWN_PARAMETERS) for step in result.steps])
        seconds = np.array([step.seconds for step in result.steps])
        runs[name] = (result, errors, seconds)
        within = next((k for k, e in enumerate(errors.max(axis=1)) if e < 0.1), None)
        final = parameter_error(result.parameters, KNOWN_PARAMETERS)
        print(f"{name:16s}  {result.seconds:6.1f} s  {result.seconds / args.iterations:5.2f} s/step  worst error "
              f"{final.max():.3f}  mean {final.mean():.3f}  all within 0.1 at step {within}")  # fmt: skip
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 3, figsize=(15, 4.2), constrained_layout=True)
    for name, (result, errors, seconds) in runs.items():
        axes[0].plot(errors.max(axis=1), label=name)
        axes[1].plot(seconds, errors.max(axis=1), label=name)
        axes[2].plot(result.losses, label=name)
    axes[0].set(xlabel="iteration", ylabel="worst parameter error (rescaled units)", yscale="log")
    axes[1].set(xlabel="seconds (2 cores)", ylabel="worst parameter error (rescaled units)", yscale="log")
    axes[2].set(xlabel="iteration", ylabel="loss (noise-free estimate)")
    for axis in axes:
        axis.legend(fontsize=8)
    figure.suptitle("fit convergence: 8 configurations, 9 parameters, from the cotton preset")
    args.out.mkdir(parents=True, exist_ok=True)
    figure.savefig(args.out / "fit_convergence.png", dpi=110)
    print(f"plot: {args.out / 'fit_convergence.png'}")


if __name__ == "__main__":
    main()
