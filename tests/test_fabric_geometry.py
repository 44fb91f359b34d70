"""Procedural fabric geometry: six presets, determinism across regions, the density dial, traced-fiber files."""

import numpy as np
import pytest

from configuration import MATERIAL_PRESETS
from render_backend.geometry.fabric_geometry import Fibers, Region, generate_fabric, load_fibers
from render_backend.geometry.fabric_presets import PRESETS, preset

REGION = Region(-0.0015, 0.0015, -0.001, 0.001)


@pytest.mark.parametrize("name", MATERIAL_PRESETS)
def test_every_preset_builds_fibers_inside_the_region(name):
    spec = preset(name).weave
    fibers = generate_fabric(spec, REGION, density=0.5)
    assert fibers.count > 20
    x, y, z = fibers.points.T
    assert x.min() >= REGION.x0 and x.max() <= REGION.x1 and y.min() >= REGION.y0 and y.max() <= REGION.y1
    assert z.min() >= -spec.thickness_m and z.max() <= spec.thickness_m + 4 * spec.yarn_radius_m
    assert np.all(fibers.radii > 0)
    assert np.all(np.diff(fibers.offsets) >= 4)  # a cubic B-spline needs four control points


@pytest.mark.parametrize("name", MATERIAL_PRESETS)
def test_a_region_holds_the_same_fibers_whatever_else_was_generated(name):
    spec = preset(name).weave
    small = generate_fabric(spec, REGION, seed=3)
    large = generate_fabric(spec, REGION.grown(0.002), seed=3).clipped(REGION)
    assert small.count == large.count
    np.testing.assert_array_equal(small.points, large.points)
    other_seed = generate_fabric(spec, REGION, seed=4)
    assert other_seed.points.shape != small.points.shape or not np.array_equal(other_seed.points, small.points)


def test_weaves_differ_in_their_interlacing():
    heights = {}
    for name in ("cotton", "twill", "silk"):
        spec = preset(name).weave
        fibers = generate_fabric(spec, Region(-0.003, 0.003, -0.003, 0.003), density=0.25)
        heights[name] = fibers.points[:, 2].mean()
    # A satin's long warp floats and a twill's 2/1 sit warp-up more often than a plain weave's 1/1.
    assert len({round(h, 9) for h in heights.values()}) == 3


def test_density_keeps_a_share_of_fibers_and_widens_them():
    spec = preset("cotton").weave
    full = generate_fabric(spec, REGION, density=1.0)
    quarter = generate_fabric(spec, REGION, density=0.25)
    assert 0.15 < quarter.count / full.count < 0.35
    assert quarter.radii.max() == pytest.approx(4 * full.radii.max())
    # Projected coverage (count x diameter) is what the dial keeps.
    coverage = [fibers.count * fibers.radii.max() for fibers in (full, quarter)]
    assert coverage[1] == pytest.approx(coverage[0], rel=0.15)
    with pytest.raises(ValueError, match="density"):
        generate_fabric(spec, REGION, density=0.0)


def test_presets_are_the_manifests_materials_with_fiber_parameters_in_the_domain():
    from configuration import FIBER_PARAMETER_DOMAIN

    assert tuple(PRESETS) == MATERIAL_PRESETS
    for entry in PRESETS.values():
        for name, (low, high, _) in FIBER_PARAMETER_DOMAIN.items():
            assert np.all((low <= np.asarray(entry.parameters[name])) & (np.asarray(entry.parameters[name]) <= high))


def test_traced_fibers_round_trip_and_bad_files_are_named(tmp_path):
    rng = np.random.default_rng(0)
    fibers = Fibers.from_polylines(
        [rng.random((6, 3)) * 1e-3, rng.random((4, 3)) * 1e-3], [np.full(6, 5e-6), np.full(4, 7e-6)]
    )
    path = fibers.write(tmp_path / "traced.txt")
    loaded = load_fibers(path)
    np.testing.assert_allclose(loaded.points, fibers.points, rtol=1e-6)
    np.testing.assert_allclose(loaded.radii, fibers.radii, rtol=1e-6)
    np.testing.assert_array_equal(loaded.offsets, fibers.offsets)
    padded = load_fibers(fibers.write(tmp_path / "padded.txt", mitsuba_padding=True))
    assert padded.count == fibers.count + 1 and padded.points[-1, 0] > 1e3
    (tmp_path / "short.txt").write_text("# two points only\n0 0 0 1e-5\n0.001 0 0 1e-5\n")
    assert load_fibers(tmp_path / "short.txt").offsets.tolist() == [0, 4]  # resampled to four
    (tmp_path / "bad.txt").write_text("0 0 0 1e-5\n0 0 zero 1e-5\n")
    with pytest.raises(ValueError, match=r"bad.txt:2: expected 'x y z radius'"):
        load_fibers(tmp_path / "bad.txt")
    (tmp_path / "empty.txt").write_text("# nothing\n")
    with pytest.raises(ValueError, match="no fibers"):
        load_fibers(tmp_path / "empty.txt")
