"""Configuration-matched renders: determinism, noise estimates, culling to what the camera sees, light colour."""

import math

import numpy as np
import pytest

from configuration import Camera, ChartPlacement, Configuration, Light, SamplePlacement, Spectrum
from render_backend.geometry.fabric_presets import PRESETS
from render_backend.quality import quality_preset
from render_backend.render import render
from render_backend.scene import light_rgb
from render_backend.scene_cache import SceneCache
from render_backend.settings import RenderSettings
from render_backend.visibility import sample_fibers, visible_region

SAMPLE = SamplePlacement(size_m=(0.05, 0.05))


def configuration(distance: float, fov_deg: float, rotation_deg: float = 0.0,
                  size_m: tuple[float, float] = SAMPLE.size_m) -> Configuration:  # fmt: skip
    elevation = math.radians(60)
    position = (0.0, -distance * math.cos(elevation), distance * math.sin(elevation))
    return Configuration(
        camera=Camera(position=position, target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0), fov_deg=fov_deg),
        light=Light(position=(0.05, -0.02, 0.1), spectrum=Spectrum("d65"), intensity_w_sr=0.02),
        sample=SamplePlacement(size_m=size_m, rotation_deg=rotation_deg),
    )


# A camera that sees about 1 cm^2 of the 5 cm sample, and one that sees all of it.
NARROW = configuration(0.06, 10.0)
WIDE = configuration(0.12, 45.0)
RESOLUTION = (32, 24)


def test_visible_region_is_what_the_camera_sees():
    narrow = visible_region(NARROW, RESOLUTION)
    wide = visible_region(WIDE, RESOLUTION)
    assert 0.5e-4 < narrow.area_m2 < 2e-4  # about a square centimetre
    assert wide.area_m2 == pytest.approx(0.05 * 0.05)  # the whole sample (clipped to it)
    turned = visible_region(configuration(0.06, 10.0, rotation_deg=90.0), RESOLUTION)
    assert turned.area_m2 == pytest.approx(narrow.area_m2, rel=1e-6)
    assert (turned.x1 - turned.x0) == pytest.approx(narrow.y1 - narrow.y0, rel=1e-6)


@pytest.mark.slow
def test_a_narrow_view_builds_far_fewer_fibers_and_renders_the_same(tmp_path):
    """On a 2.5 cm sample (the whole one, unculled, is the test's cost: a quarter of the 5 cm sample's fibers),
    a view of about 0.1 cm^2 of it (2.1 million points whole, a tenth of that culled), and one of all of it."""
    quality = quality_preset("preview")
    small = (0.025, 0.025)
    narrow, wide = configuration(0.02, 10.0, size_m=small), configuration(0.06, 45.0, size_m=small)
    few = sample_fibers(narrow, "cotton", RESOLUTION, quality)
    many = sample_fibers(wide, "cotton", RESOLUTION, quality)
    print(f"kept: narrow view {few.count} fibers / {len(few.points)} points, whole {many.count} / {len(many.points)}")
    assert few.count < many.count and 8 * len(few.points) < len(many.points)
    params = PRESETS["cotton"].parameters
    settings = RenderSettings(quality, seed=5, spp=64)
    culled = render(narrow, "fiber", params, settings, resolution=RESOLUTION, fabric="cotton")
    whole = render(narrow, "fiber", params, settings, resolution=RESOLUTION, fabric="cotton", cull=False)
    assert culled.fibers_kept == few.count and culled.control_points == len(few.points)
    assert whole.control_points > 8 * culled.control_points
    mean_culled, mean_whole = culled.image.mean(), whole.image.mean()
    assert mean_culled > 0
    # Same visible fibers, same camera samples: equal up to the little light the margin drops.
    assert abs(mean_culled / mean_whole - 1) < 0.02
    np.testing.assert_allclose(culled.image.mean(axis=(0, 1)), whole.image.mean(axis=(0, 1)), rtol=0.03)


def test_render_result_is_deterministic_and_carries_its_noise():
    params = PRESETS["silk"].parameters
    first = render(NARROW, "fiber", params, RenderSettings("preview", seed=1, spp=8), resolution=RESOLUTION, fabric="silk")
    again = render(NARROW, "fiber", params, RenderSettings("preview", seed=1, spp=8), resolution=RESOLUTION, fabric="silk")
    other = render(NARROW, "fiber", params, RenderSettings("preview", seed=2, spp=8), resolution=RESOLUTION, fabric="silk")
    assert first.image.shape == (24, 32, 3) and first.image.dtype == np.float32
    assert np.all(np.isfinite(first.image)) and first.image.mean() > 0
    np.testing.assert_array_equal(first.image, again.image)
    assert not np.array_equal(first.image, other.image)
    assert first.spp == 8 and first.seconds > 0 and first.variant.startswith(("llvm_ad", "cuda_ad"))
    # The noise estimate from two half renders: more samples, less noise (about 1/sqrt(spp)).
    more = render(NARROW, "fiber", params, RenderSettings("preview", seed=1, spp=128), resolution=RESOLUTION, fabric="silk")
    assert 0 < more.noise < first.noise
    assert more.noise == pytest.approx(first.noise / 4, rel=0.5)


def test_traced_fibers_render_and_a_chart_is_refused(tmp_path):
    from render_backend.geometry.fabric_geometry import Region, generate_fabric

    fibers = generate_fabric(PRESETS["twill"].weave, Region(-0.006, 0.006, -0.006, 0.006), density=0.25)
    path = fibers.write(tmp_path / "traced.txt")
    result = render(NARROW, "fiber", PRESETS["twill"].parameters, RenderSettings("preview", spp=4), resolution=RESOLUTION,
                    fabric=path)  # fmt: skip
    assert 0 < result.fibers_kept <= fibers.count and result.image.mean() > 0
    chart = Configuration(
        camera=NARROW.camera,
        light=NARROW.light,
        chart=ChartPlacement((0, 0, 0), 0.0, (0.28, 0.22), "BabelColor Average"),
    )
    with pytest.raises(ValueError, match="no sample placement"):
        render(chart, "fiber", {}, RenderSettings("preview"), resolution=RESOLUTION, fabric="silk")
    with pytest.raises(ValueError, match="model 'volume'"):
        render(NARROW, "volume", {}, RenderSettings("preview"), resolution=RESOLUTION, fabric="silk")


def test_light_spectra_become_render_rgb():
    assert light_rgb(Spectrum("d65")) == (1.0, 1.0, 1.0)
    warm = light_rgb(Spectrum("blackbody", kelvin=2700.0))
    cool = light_rgb(Spectrum("blackbody", kelvin=12000.0))
    assert warm[0] > warm[2] and cool[2] > cool[0]
    for rgb in (warm, cool):
        assert 0.2126 * rgb[0] + 0.7152 * rgb[1] + 0.0722 * rgb[2] == pytest.approx(1.0)
    flat = light_rgb(Spectrum("tabulated", wavelengths_nm=(380.0, 780.0), values=(1.0, 1.0)))
    assert flat[0] > 0 and flat[2] > 0


def test_shots_that_differ_in_their_light_share_one_scene_and_render_the_same():
    from dataclasses import replace

    params = PRESETS["cotton"].parameters
    moved = replace(NARROW, light=replace(NARROW.light, position=(-0.04, 0.03, 0.08), intensity_w_sr=0.05))
    settings = RenderSettings("preview", seed=3, spp=8)
    scenes = SceneCache()
    shared = [render(c, "fiber", params, settings, resolution=RESOLUTION, fabric="cotton", scenes=scenes)
              for c in (NARROW, moved)]  # fmt: skip
    assert len(scenes) == 1
    alone = render(moved, "fiber", params, settings, resolution=RESOLUTION, fabric="cotton")
    np.testing.assert_array_equal(shared[1].image, alone.image)  # a hit changes no pixel
    assert not np.allclose(shared[0].image, shared[1].image)


@pytest.mark.slow
def test_a_warm_scene_cache_changes_no_pixel_and_keeps_only_its_size():
    """Renders through a cache (hits with the light moved there and back, and a second camera, seeing another
    part of the sample, that evicts the first from a cache of one) give the bytes of renders with no cache at
    all."""
    from dataclasses import replace

    params = PRESETS["cotton"].parameters
    moved = replace(NARROW, light=replace(NARROW.light, position=(-0.04, 0.03, 0.08), intensity_w_sr=0.05))
    settings = RenderSettings("preview", seed=4, spp=8)

    def images(scenes):
        results = [render(c, "fiber", params, settings, resolution=RESOLUTION, fabric="cotton", scenes=scenes)
                   for c in (NARROW, moved, NARROW)]  # fmt: skip
        return [r.image for r in results] + [h for r in results for h in r.halves]

    cold = images(None)
    warm = SceneCache()
    for got, expected in zip(images(warm), cold, strict=True):
        np.testing.assert_array_equal(got, expected)
    assert len(warm) == 1
    for got, expected in zip(images(warm), cold, strict=True):  # every render a hit now
        np.testing.assert_array_equal(got, expected)
    one = SceneCache(size=1)
    # A larger patch of the sample: another scene, and far cheaper to build than the whole sample's (WIDE)
    farther = configuration(0.08, 10.0)
    far = render(farther, "fiber", params, settings, resolution=RESOLUTION, fabric="cotton", scenes=one)
    (far_key,) = one.keys()
    narrow = render(NARROW, "fiber", params, settings, resolution=RESOLUTION, fabric="cotton", scenes=one)
    assert len(one) == 1 and far_key not in one  # the other view's scene went out
    np.testing.assert_array_equal(narrow.image, cold[0])
    np.testing.assert_array_equal(
        far.image, render(farther, "fiber", params, settings, resolution=RESOLUTION, fabric="cotton").image
    )


@pytest.mark.slow
def test_sample_region_mask_is_where_the_sample_renders():
    from configuration.sample_region import sample_region_mask

    params = PRESETS["cotton"].parameters
    # A 2.5 cm sample seen whole with background around it, as WIDE sees the 5 cm one (a quarter of its fibers)
    small = (0.025, 0.025)
    for config in (configuration(0.06, 45.0, size_m=small), configuration(0.06, 45.0, rotation_deg=30.0, size_m=small)):
        mask = sample_region_mask(config, RESOLUTION)
        covered = render(config, "fiber", params, RenderSettings("preview", spp=16), resolution=RESOLUTION, fabric="cotton")
        lit = covered.image.sum(axis=2) > 0
        print(f"mask {mask.sum()} px, lit {lit.sum()} px, agree {(mask == lit).mean():.3f}")
        assert 0.1 < mask.mean() < 0.9  # the whole sample, and background around it
        assert (mask == lit).mean() > 0.95  # disagreement only along the edge (fiber thickness, flyaways)
    assert sample_region_mask(NARROW, RESOLUTION).all()  # a narrow view sees nothing but the sample
    above = Configuration(
        camera=Camera(position=(0.0, 0.0, 0.1), target=(0.0, 0.0, 0.2), up=(0.0, 1.0, 0.0), fov_deg=30.0),
        light=NARROW.light,
        sample=SAMPLE,
    )
    assert not sample_region_mask(above, RESOLUTION).any()  # looking away: no pixel meets the sample
