"""The quality presets trade noise for time, not the answer: every preset's sample-region mean radiance is within
3% of final quality's at equal samples per pixel (README, "Speed against accuracy: the measured dials").

Each preset and final render at the same spp and the same two Monte Carlo seeds (common random numbers): where
the presets differ only in path depth, their paths agree up to the shorter depth, so the ratio's noise (half the
spread of the two seeds' ratios) is far below the 3% it is asked to resolve; the test checks that too. On the old
presets (preview: a quarter of the fibers, four times as wide, x1.46; paths cut at depth 6, x0.90) the front-lit
cotton case failed at 1.325 +- 0.011 times final's. Each case runs at the known parameters and at the domain's
bright corner (every u = 1), where light lives longest: a fixed path depth that passes at the known parameters
fails there (depth 12: x0.66 of unbounded, fiber model, back-lit), so the presets' paths are unbounded. The
volume models' presets once differed in voxel size and optical-depth cap (100 um voxels rendered the microflake
medium x1.21 as bright as 25 um's); they now share one grid, and the same test holds them to the bound. Their
paths are also held, at the corner, against paths 256 bounces long.
"""

from dataclasses import replace

import numpy as np
import pytest

from configuration import fiber_domain_corner
from configuration.sample_region import sample_region_mask
from fit.synthetic_targets import KNOWN_PARAMETERS, apparatus_configuration
from render_backend.quality import QUALITIES
from render_backend.render import render
from render_backend.scene_cache import SceneCache
from render_backend.settings import RenderSettings

RESOLUTION = (32, 24)
SPP = 32
SEEDS = (0, 1)
BOUND = 0.03
# Front-lit (the benchmark's configuration) and lit from under the unbacked sample (seen through it: the
# transmitted light takes the most bounces, so path depth shows there first).
CONFIGURATIONS = {"front-lit": (60.0, 0.0, 30.0), "back-lit": (60.0, 90.0, -40.0)}
PARAMETERS = {
    "known": dict(KNOWN_PARAMETERS),
    "u = 1 corner": fiber_domain_corner(),
}


def dials(quality):
    """A preset's dials but its samples per pixel."""
    return replace(quality, name="", spp=0)


def region_means(configuration, model: str, material: str, quality, scenes: SceneCache, parameters: dict,
                 resolution=RESOLUTION, spp=SPP) -> list[float]:  # fmt: skip
    """The sample region's mean radiance of one render per seed, all at `spp`."""
    region = sample_region_mask(configuration, resolution)
    means = []
    for seed in SEEDS:
        result = render(configuration, model, dict(parameters), RenderSettings(quality, spp=spp, seed=seed),
                        resolution=resolution, fabric=material, scenes=scenes)  # fmt: skip
        means.append(float(result.image[region].astype(np.float64).mean()))
    return means


# Every fiber case; for the volume models, whose presets share every dial but spp, one material and lighting: a
# preset that moved their grid again would fail any case (the old presets' preview: x1.307 in the first).
CASES = [(model, material, lighting, parameters)
         for model in ("fiber", "volume-bcsdf", "microflake")
         for material in (("cotton", "silk") if model == "fiber" else ("cotton",))
         for lighting in (CONFIGURATIONS if model == "fiber" else ("front-lit",))
         for parameters in PARAMETERS]  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize(("model", "material", "lighting", "parameters"), CASES)
def test_every_preset_keeps_each_models_mean_radiance_within_3_percent_of_final(model, material, lighting, parameters):
    configuration = apparatus_configuration(*CONFIGURATIONS[lighting])
    scenes = SceneCache()
    final = region_means(configuration, model, material, QUALITIES["final"], scenes, PARAMETERS[parameters])
    assert min(final) > 0
    # Presets whose dials (all but spp) agree render the same image at equal spp: measured once.
    measured = {dials(QUALITIES["final"]): final}
    for name, quality in QUALITIES.items():
        if dials(quality) not in measured:
            measured[dials(quality)] = region_means(configuration, model, material, quality, scenes,
                                                    PARAMETERS[parameters])  # fmt: skip
        ratios = [m / f for m, f in zip(measured[dials(quality)], final, strict=True)]
        ratio, noise = float(np.mean(ratios)), abs(ratios[0] - ratios[1]) / 2
        print(f"{model} {material} {lighting} {parameters} {name}: mean / final's {ratio:.4f} +- {noise:.4f}")
        assert abs(ratio - 1) < BOUND, f"{name}: mean radiance {ratio:.3f} x final's (noise {noise:.4f})"
        assert noise < BOUND / 3, f"{name}: the ratio's noise {noise:.4f} does not resolve a {BOUND:.0%} bound"


@pytest.mark.slow
@pytest.mark.parametrize("lighting", CONFIGURATIONS)
@pytest.mark.parametrize("model", ["volume-bcsdf", "microflake"])
def test_no_presets_path_depth_moves_a_volume_models_mean_at_the_bright_corner(model, lighting):
    """Each preset's path depth, at the presets' grid, against paths 256 bounces long (16 x 12, 16 spp: the
    depth's bias does not need the pixels). Depth 12 rendered Volume/microflake's corner x0.76 back-lit (64 x 48,
    `trade_curves.py --dials depth`), and x0.79-0.80 in this test."""
    configuration = apparatus_configuration(*CONFIGURATIONS[lighting])
    preview, corner, scenes = QUALITIES["preview"], PARAMETERS["u = 1 corner"], SceneCache()
    small = {"resolution": (16, 12), "spp": 16}
    deep = region_means(configuration, model, "cotton", replace(preview, max_depth=256), scenes, corner, **small)
    assert min(deep) > 0
    for depth in sorted({quality.max_depth for quality in QUALITIES.values()}):
        means = region_means(configuration, model, "cotton", replace(preview, max_depth=depth), scenes, corner, **small)
        ratios = [m / d for m, d in zip(means, deep, strict=True)]
        ratio, noise = float(np.mean(ratios)), abs(ratios[0] - ratios[1]) / 2
        print(f"{model} {lighting} depth {depth}: mean / depth 256's {ratio:.4f} +- {noise:.4f}")
        assert abs(ratio - 1) < BOUND, f"depth {depth}: mean radiance {ratio:.3f} x depth 256's (noise {noise:.4f})"
        assert noise < BOUND / 3, f"depth {depth}: the ratio's noise {noise:.4f} does not resolve a {BOUND:.0%} bound"
