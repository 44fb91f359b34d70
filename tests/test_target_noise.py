"""Target-noise rendering: rounds until the sample region's estimated noise meets the target; the noise
actually reached, measured against a high-spp reference, is the target within 20%, for two models."""

import numpy as np
import pytest

from configuration.sample_region import sample_region_mask
from fit.synthetic_targets import KNOWN_PARAMETERS, apparatus_configuration
from render_backend.render import render
from render_backend.scene_cache import SceneCache
from render_backend.settings import RenderSettings

RESOLUTION = (16, 12)
TARGET = 0.2


@pytest.mark.slow
@pytest.mark.parametrize("model", ["fiber", "microflake"])
def test_the_noise_reached_is_the_target_measured_against_a_reference(model):
    configuration = apparatus_configuration(60.0, 0.0, 30.0)
    region = sample_region_mask(configuration, RESOLUTION)

    def run(**kwargs):
        return render(configuration, model, dict(KNOWN_PARAMETERS), RenderSettings("preview", **kwargs),
                      resolution=RESOLUTION, fabric="cotton")  # fmt: skip

    result = run(spp=16, target_noise=TARGET, seed=3)
    assert result.noise <= TARGET
    assert 16 < result.spp < 4096  # it took more rounds than the first, and stopped before the cap
    reference = run(spp=2048, seed=99)
    first, second = (half[region].astype(np.float64) for half in reference.halves)
    expected = 0.5 * (first + second)
    reference_variance = np.mean((first - second) ** 2) / 4  # the reference's own noise, taken out
    error = np.mean((result.image[region] - expected) ** 2) - reference_variance
    measured = np.sqrt(error) / expected.mean()
    print(model, result.spp, result.noise, measured)
    assert measured == pytest.approx(TARGET, rel=0.2)


def test_the_spp_cap_stops_a_target_it_cannot_reach():
    configuration = apparatus_configuration(60.0, 0.0, 30.0)
    settings = RenderSettings("preview", spp=8, target_noise=1e-4, max_spp=64)
    result = render(configuration, "fiber", dict(KNOWN_PARAMETERS), settings, resolution=RESOLUTION, fabric="cotton")
    assert result.spp == 64
    assert result.noise > 1e-4


def test_a_time_cap_stops_the_rounds():
    configuration = apparatus_configuration(60.0, 0.0, 30.0)
    settings = RenderSettings("preview", spp=8, target_noise=1e-4, max_seconds=1e-6)
    result = render(configuration, "fiber", dict(KNOWN_PARAMETERS), settings, resolution=RESOLUTION, fabric="cotton")
    assert result.spp == 8  # one round, then the clock said stop


@pytest.mark.slow
def test_a_time_cap_sizes_the_last_round_to_fit():
    """A target it cannot reach and an spp cap far away: the rounds use the time and end near the cap. Rounds of
    16 times the total so far (the noise's prediction, unchecked) ended at 2048 spp here, one round of seconds
    past it (measured 23 Dec, 2 s asked: 2.6 s and 32 s taken, where sized rounds took 2.01 and 2.04 s). A render before it builds the scene (kept
in a scene cache) and compiles the kernels, so the capped render's time is its samples'."""
    configuration = apparatus_configuration(60.0, 0.0, 30.0)
    scenes = SceneCache()

    def run(**kwargs):
        return render(configuration, "fiber", dict(KNOWN_PARAMETERS), RenderSettings("preview", spp=8, **kwargs),
                      resolution=RESOLUTION, fabric="cotton", scenes=scenes)  # fmt: skip

    run()
    result = run(target_noise=1e-4, max_spp=2**22, max_seconds=4.0)
    assert result.spp > 8 and result.seconds < 4.0 * 1.25, (result.spp, result.seconds)
