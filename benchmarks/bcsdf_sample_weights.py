"""How well the fiber BCSDF's sampling matches its value: the spread of its sample weights.

    python benchmarks/bcsdf_sample_weights.py [--samples 1048576]

A path's throughput is the product of its bounces' sample weights (value / pdf). Where the pdf follows the
value, each weight is close to the albedo and long paths stay tame; where it does not, weights above 1 compound
over the bounces that unbounded paths keep, and a few paths carry fireflies (the demo's cotton_03 at its fit,
160 x 120, 16 spp: the median per-pixel noise 0.30 of the mean at depth 12 and unbounded alike, the largest
pixel difference 8.4 against 282 times the mean). For incident directions uniform over the front hemisphere,
prints per parameter set the mean weight per channel (the albedo, up to the sampling's noise), the second
moment of the green channel's weight over its mean squared (what compounds: a path's throughput has E[w^2] per
bounce; 1 for sampling that follows the value exactly), and the quantiles of each sample's largest channel
weight and the share above 1.
"""

from __future__ import annotations

import argparse

import numpy as np

from configuration import fiber_domain_corner
from fit.synthetic_targets import KNOWN_PARAMETERS
from render_backend.mitsuba_setup import load_mitsuba

# fmt: off
PARAMETER_SETS = {
    "known": dict(KNOWN_PARAMETERS),
    "demo's cotton fit (17 Dec)": {"c_r": (0.077, 0.124, 0.257), "beta_r_deg": 5.97, "c_tt": (0.827, 0.905, 0.945),
                                   "beta_tt_deg": 35.95, "gamma_tt_deg": 44.18},
    "u = 1 corner": fiber_domain_corner(),
}
# fmt: on


def sample_weights(mi, parameters: dict, count: int, seed: int = 0) -> np.ndarray:
    """(count, 3) sample weights of the fiber BCSDF for incident directions uniform over z >= 0."""
    import drjit as dr

    from render_backend.plugins import fiber_bcsdf
    from render_backend.plugins.registration import register_plugin

    plugin = {"type": register_plugin(mi, fiber_bcsdf.PLUGIN)}
    for name, value in parameters.items():
        plugin[name] = {"type": "rgb", "value": list(value)} if isinstance(value, (tuple, list)) else float(value)
    bsdf = mi.load_dict(plugin)
    rng = np.random.default_rng(seed)
    directions = rng.normal(size=(count, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    directions[:, 2] = np.abs(directions[:, 2])
    si = dr.zeros(mi.SurfaceInteraction3f, count)
    si.wi = mi.Vector3f(*directions.T)
    si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
    _, weight = bsdf.sample(mi.BSDFContext(), si, mi.Float(rng.random(count)),
                            mi.Point2f(rng.random(count), rng.random(count)))  # fmt: skip
    weight = np.array(weight)
    return weight.T if weight.shape[0] == 3 else weight


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=1 << 20)
    args = parser.parse_args()
    mi = load_mitsuba()
    print("| parameters | mean weight (r, g, b) | E[w^2] / E[w]^2 (g) | p50 | p99 | p99.99 | max | share > 1 |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for label, parameters in PARAMETER_SETS.items():
        weights = sample_weights(mi, parameters, args.samples)
        largest = weights.max(axis=1)
        mean = ", ".join(f"{v:.3f}" for v in weights.mean(axis=0))
        quantiles = " | ".join(f"{np.quantile(largest, q):.2f}" for q in (0.5, 0.99, 0.9999))
        moment = np.mean(weights[:, 1] ** 2) / np.mean(weights[:, 1]) ** 2
        print(f"| {label} | {mean} | {moment:.3f} | {quantiles} | {largest.max():.2f} | {np.mean(largest > 1):.3f} |",
              flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
