"""Voxelisation (conserved cross-section, orientation, grid files) and the Volume/microflake model."""

import math

import numpy as np
import pytest

from render_backend.geometry.fabric_geometry import Fibers
from render_backend.geometry.fabric_presets import PRESETS
from render_backend.geometry.voxel_grid import VoxelGrid, load_grids, read_vol, voxelise, write_vol
from render_backend.models.microflake import single_scattering_albedo

H = 50e-6


def straight(start, end, radius=5e-6, points=8) -> np.ndarray:
    return np.linspace(start, end, points), np.full(points, radius)


def fibers_of(*lines) -> Fibers:
    return Fibers.from_polylines([p for p, _ in lines], [r for _, r in lines])


def test_cross_section_and_volume_are_conserved_whatever_the_voxel_size():
    points, radii = straight((0.0, 0.0, 0.0), (1e-3, 0.3e-3, 0.1e-3))
    length = float(np.linalg.norm(points[-1] - points[0]))
    for size in (20e-6, 50e-6, 200e-6):
        grid = voxelise(fibers_of((points, radii)), size)
        assert grid.sigma_t.sum() * size**3 == pytest.approx(2 * 5e-6 * length, rel=1e-9)
        assert grid.volume_fraction.sum() * size**3 == pytest.approx(math.pi * 25e-12 * length, rel=1e-6)
        occupied = grid.sigma_t > 0
        direction = (points[-1] - points[0]) / length
        np.testing.assert_allclose(np.abs(grid.orientation[occupied] @ direction), 1.0, atol=1e-5)
        assert (grid.orientation[~occupied] == 0).all()


def test_fibers_exactly_along_a_grid_axis_and_on_voxel_faces():
    # Along x at y = z = 0: exactly on the faces between voxel rows (the box starts at the fiber minus r).
    points, radii = straight((0.0, 0.0, 0.0), (0.5e-3, 0.0, 0.0), radius=4e-6)
    grid = voxelise(fibers_of((points, radii)), H, bounds=(np.array([0.0, -H, -H]), np.array([0.5e-3, H, H])))
    assert grid.shape == (2, 2, 10)
    assert grid.sigma_t.sum() * H**3 == pytest.approx(2 * 4e-6 * 0.5e-3, rel=1e-9)
    occupied = grid.sigma_t > 0
    assert occupied.sum() == 10  # one row of voxels, each counted once
    np.testing.assert_allclose(np.abs(grid.orientation[occupied][:, 0]), 1.0, atol=1e-6)


def test_the_orientation_is_the_dominant_direction_sign_free():
    along_x, r = straight((0.0, 10e-6, 10e-6), (40e-6, 10e-6, 10e-6), points=4)
    backwards_x, _ = straight((40e-6, 20e-6, 20e-6), (0.0, 20e-6, 20e-6), points=4)
    along_y, _ = straight((10e-6, 0.0, 30e-6), (10e-6, 40e-6, 30e-6), points=4)
    lo, hi = np.zeros(3), np.full(3, H)
    grid = voxelise(fibers_of((along_x, r), (backwards_x, r), (along_y, r)), H, bounds=(lo, hi))
    assert grid.shape == (1, 1, 1)
    t = grid.orientation[0, 0, 0]
    assert abs(t[0]) == pytest.approx(1.0, abs=1e-6)  # two along x (either sign) outweigh one along y


def test_empty_and_single_voxel_grids():
    empty = voxelise(Fibers.from_polylines([], []), H)
    assert empty.occupied == 0 and np.isfinite(empty.sigma_t).all()
    points, radii = straight((10e-6, 10e-6, 10e-6), (20e-6, 20e-6, 10e-6), points=4)
    single = voxelise(fibers_of((points, radii)), H, bounds=(np.zeros(3), np.full(3, H)))
    assert single.shape == (1, 1, 1) and single.occupied == 1


def fiber_sggx_phase(mi, direction, sigma):
    from render_backend.plugins import sggx_phase
    from render_backend.plugins.registration import register_plugin

    grid = mi.VolumeGrid(np.array(direction, dtype=np.float32).reshape(1, 1, 1, 3))
    return {"type": register_plugin(mi, sggx_phase.PLUGIN), "sigma": sigma,
            "orientation": {"type": "gridvolume", "grid": grid, "filter_type": "nearest"}}  # fmt: skip


def test_the_fiber_sggx_projected_area_is_the_fibers_cross_section():
    from render_backend.mitsuba_setup import load_mitsuba

    mi = load_mitsuba()
    t = np.array([0.6, 0.0, 0.8])
    for sigma in (0.05, 0.5):
        for direction, expected in ((t, None), ((0.0, 0.0, 0.0), 1.0)):
            phase = mi.load_dict(fiber_sggx_phase(mi, direction, sigma))
            for w in (np.array([0.0, 1.0, 0.0]), t, np.array([0.8, 0.0, -0.6]), np.array([0.48, 0.6, 0.64])):
                mei = mi.MediumInteraction3f()
                mei.p, mei.wi = mi.Point3f(0.5, 0.5, 0.5), mi.Vector3f(*(float(v) for v in w))
                area = float(phase.projected_area(mei)[0])
                cos = float(w @ t)
                want = math.hypot(math.sqrt(max(0.0, 1 - cos * cos)), sigma * cos) if expected is None else expected
                assert area == pytest.approx(want, abs=1e-5), (sigma, direction, w)


@pytest.mark.xfail(strict=True, reason="Mitsuba 3.9.1's sggx sampling does not match its pdf off-axis (#1728)")
def test_mitsubas_builtin_sggx_still_fails_chi_square_off_axis():
    """When this starts passing, Mitsuba's own `sggx` can replace `fiber_sggx` (see sggx_phase.py)."""
    from mitsuba.chi2 import ChiSquareTest, PhaseFunctionAdapter, SphericalDomain

    from render_backend.mitsuba_setup import load_mitsuba

    mi = load_mitsuba()
    s = np.array([0.91, 1.0, 0.09, 0.0, 0.0, 0.0], dtype=np.float32)  # a fiber along y, sigma 0.3
    phase = {"type": "sggx", "S": {"type": "gridvolume", "grid": mi.VolumeGrid(s.reshape(1, 1, 1, 6))}}
    sample, pdf = PhaseFunctionAdapter("sggx", phase, wi=[0.48, 0.6, 0.64])
    test = ChiSquareTest(domain=SphericalDomain(), sample_func=sample, pdf_func=pdf, sample_dim=3, res=101, ires=32)
    assert test.run()


def test_single_scattering_albedo_is_the_fiber_models_total():
    albedo = single_scattering_albedo({"c_r": (0.1, 0.2, 0.3), "c_tt": 0.5})
    np.testing.assert_allclose(albedo, [0.1 + 0.9 * 0.5, 0.2 + 0.8 * 0.5, 0.3 + 0.7 * 0.5])
    assert max(single_scattering_albedo({"c_r": 0.999, "c_tt": 0.999})) <= 1.0


def test_grid_files_round_trip_and_bad_files_are_refused(tmp_path):
    rng = np.random.default_rng(2)
    density = rng.random((3, 4, 5)).astype(np.float32) * 0.5
    orientation = rng.standard_normal((3, 4, 5, 3)).astype(np.float32)
    origin = np.array([0.001, -0.002, 0.0])
    write_vol(tmp_path / "d.vol", density, origin, H)
    write_vol(tmp_path / "o.vol", orientation, origin, H)
    data, lo, hi = read_vol(tmp_path / "d.vol")
    np.testing.assert_array_equal(data[..., 0], density)
    np.testing.assert_allclose(hi - lo, [5 * H, 4 * H, 3 * H], rtol=1e-6)
    grid = load_grids(tmp_path / "d.vol", tmp_path / "o.vol", fiber_radius_m=7e-6)
    np.testing.assert_allclose(grid.sigma_t, 2 * density / (math.pi * 7e-6), rtol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(grid.orientation, axis=-1), 1.0, atol=1e-5)
    assert grid.voxel_size_m == pytest.approx(H, rel=1e-5)
    np.savez(tmp_path / "scan.npz", density=density, orientation=orientation, origin=origin, voxel_size_m=H)
    from_npz = load_grids(tmp_path / "scan.npz", tmp_path / "scan.npz", fiber_radius_m=7e-6)
    np.testing.assert_allclose(from_npz.sigma_t, grid.sigma_t, rtol=1e-6)
    (tmp_path / "bad.vol").write_bytes(b"NOTAVOLUME" * 10)
    with pytest.raises(ValueError, match=r"not a Mitsuba \.vol"):
        read_vol(tmp_path / "bad.vol")
    (tmp_path / "short.vol").write_bytes((tmp_path / "d.vol").read_bytes()[:-4])
    with pytest.raises(ValueError, match="bytes of data"):
        read_vol(tmp_path / "short.vol")
    with pytest.raises(ValueError, match="expected 1 and 3 channels"):
        load_grids(tmp_path / "o.vol", tmp_path / "d.vol", fiber_radius_m=7e-6)
    with pytest.raises(ValueError, match=">= 0"):
        VoxelGrid.from_density(-density, orientation, origin=origin, voxel_size_m=H, fiber_radius_m=7e-6)


@pytest.mark.parametrize(
    ("direction", "sigma"), [((1.0, 0.0, 0.0), 0.3), ((0.36, 0.48, 0.8), 0.05), ((0.0, 0.0, 0.0), 0.3), ((0, 0, 1), 1)]
)
def test_the_fiber_sggx_phase_function_passes_chi_square(direction, sigma):
    from mitsuba.chi2 import ChiSquareTest, PhaseFunctionAdapter, SphericalDomain

    from render_backend.mitsuba_setup import load_mitsuba

    mi = load_mitsuba()
    for wi in ([0.0, 0.0, 1.0], [0.48, 0.6, 0.64]):
        sample, pdf = PhaseFunctionAdapter("fiber_sggx", fiber_sggx_phase(mi, direction, sigma), wi=wi)
        test = ChiSquareTest(domain=SphericalDomain(), sample_func=sample, pdf_func=pdf, sample_dim=3,
                             res=101, ires=32)  # fmt: skip
        assert test.run(), test.messages


def test_extinction_follows_the_fibers_cross_section():
    """A slab of fibers seen along their length lets light through; across them it does not."""
    from render_backend.mitsuba_setup import load_mitsuba
    from render_backend.models.microflake import microflake_medium
    from render_backend.scene_units import to_scene

    mi = load_mitsuba()
    optical_depth, sigma = 10.0, 0.1
    transmitted = {}
    for name, direction in (("along", (0.0, 0.0, 1.0)), ("across", (1.0, 0.0, 0.0))):
        density = np.full((4, 8, 8), 0.1)
        orientation = np.broadcast_to(np.array(direction), (4, 8, 8, 3))
        grid = VoxelGrid.from_density(density, orientation, origin=(-4e-3, -4e-3, -2e-3), voxel_size_m=1e-3,
                                      fiber_radius_m=1e-6)  # fmt: skip
        grid = VoxelGrid(grid.origin, grid.voxel_size_m, np.full_like(grid.sigma_t, optical_depth / 4e-3),
                         grid.volume_fraction, grid.orientation)  # fmt: skip
        black = {"c_r": 0.001, "c_tt": 0.001, "beta_r_deg": math.degrees(math.asin(sigma))}
        scene = mi.load_dict({
            "type": "scene",
            "integrator": {"type": "volpath", "max_depth": 8},
            "sensor": {"type": "perspective", "fov": 0.5,  # near-parallel rays: along the fibers
                       "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, to_scene(0.05)], target=[0, 0, 0],
                                                                  up=[0, 1, 0]),
                       "film": {"type": "hdrfilm", "width": 8, "height": 8, "rfilter": {"type": "box"}},
                       "sampler": {"type": "independent", "sample_count": 1024}},
            "sky": {"type": "constant", "radiance": {"type": "rgb", "value": 1.0}},
            "slab": microflake_medium(mi, grid, black),
        })  # fmt: skip
        transmitted[name] = float(np.array(mi.render(scene)).mean())
    print(transmitted)
    assert transmitted["along"] == pytest.approx(math.exp(-optical_depth * sigma), rel=0.03)
    assert transmitted["across"] < 1e-3


def microflake_render(configuration, parameters, spp=32, resolution=(24, 18)):
    from render_backend.render import render
    from render_backend.settings import RenderSettings

    return render(configuration, "microflake", parameters, RenderSettings("preview", spp=spp), resolution=resolution,
                  fabric="cotton")  # fmt: skip


def test_a_white_furnace_medium_returns_at_most_the_light_it_gets():
    """Albedo 1 (C_R = C_TT = 0.999): every pixel at most what an ideal white diffuser would send back."""
    from fit.synthetic_targets import apparatus_configuration

    configuration = apparatus_configuration(90, 0, 90)  # camera and light straight above
    white = {**PRESETS["cotton"].parameters, "c_r": (0.999,) * 3, "c_tt": (0.999,) * 3}
    image = microflake_render(configuration, white, spp=64).image
    light = configuration.light
    irradiance = light.intensity_w_sr / float(np.sum(np.square(light.position)))
    assert np.isfinite(image).all() and image.mean() > 0
    assert image.mean() <= irradiance / math.pi * 1.05  # a Lambertian white's radiance; 5% for noise


def test_microflake_renders_of_extreme_grids_are_finite():
    from fit.synthetic_targets import apparatus_configuration
    from render_backend.quality import quality_preset
    from render_backend.visibility import sample_fibers

    configuration = apparatus_configuration(60, 90, 60)
    cotton = PRESETS["cotton"].parameters
    for beta_r in (1.0, 10.0):
        result = microflake_render(configuration, {**cotton, "beta_r_deg": beta_r}, spp=8)
        assert np.isfinite(result.image).all() and result.image.mean() > 0 and result.model == "microflake"
    fibers = sample_fibers(configuration, "cotton", (24, 18), quality_preset("preview"))
    assert fibers.count > 0


# -- Volume/BCSDF -----------------------------------------------------------------------------


def bcsdf_phase(mi, direction, parameters):
    from render_backend.plugins.bcsdf_phase import PLUGIN
    from render_backend.plugins.registration import register_plugin

    grid = mi.VolumeGrid(np.array(direction, dtype=np.float32).reshape(1, 1, 1, 3))
    fiber = {k: list(v) if isinstance(v, tuple) else v for k, v in parameters.items()}
    orientation = {"type": "gridvolume", "grid": grid, "filter_type": "nearest"}
    return {"type": register_plugin(mi, PLUGIN), **fiber, "orientation": orientation}


@pytest.mark.parametrize(
    ("preset", "direction"),
    [("cotton", (1.0, 0.0, 0.0)), ("cotton", (0.0, 0.6, 0.8)), ("silk", (1.0, 0.0, 0.0)), ("cotton", (0.0, 0.0, 0.0))],
)
def test_the_bcsdf_phase_function_passes_chi_square(preset, direction):
    """Like the BSDF's own test. Its pdf carries the 1 / cos(theta_o) of the (theta, phi) parameterisation:
    integrable, but where a lobe reaches the fiber's axis (a steep w_i with a narrow lobe: silk at 53 deg
    to its fibers) the test's quadrature overshoots there (pdf sums of 1.15 at a finer grid), so those
    cases are left out rather than passed by a looser threshold."""
    from mitsuba.chi2 import ChiSquareTest, PhaseFunctionAdapter, SphericalDomain

    from render_backend.mitsuba_setup import load_mitsuba

    mi = load_mitsuba()
    for wi in ([0.0, 0.0, 1.0], [0.48, 0.6, 0.64]):
        sample, pdf = PhaseFunctionAdapter("fiber_bcsdf_phase", bcsdf_phase(mi, direction, PRESETS[preset].parameters),
                                           wi=wi)  # fmt: skip
        test = ChiSquareTest(domain=SphericalDomain(), sample_func=sample, pdf_func=pdf, sample_dim=3,
                             res=101, ires=32)  # fmt: skip
        assert test.run(), test.messages


def test_the_bcsdf_phase_function_keeps_at_most_the_light_it_scatters():
    """White furnace: the mean sample weight is the directional albedo A(w_i) <= 1, and at the domain's
    brightest corner it is the fiber model's own bound C_R + (1 - C_R) C_TT."""
    import drjit as dr

    from render_backend.mitsuba_setup import load_mitsuba

    mi = load_mitsuba()
    white = {**PRESETS["cotton"].parameters, "c_r": (0.999,) * 3, "c_tt": (0.999,) * 3}
    for parameters in (PRESETS["cotton"].parameters, white):
        phase = mi.load_dict(bcsdf_phase(mi, (0.36, 0.48, 0.8), parameters))
        n = 100_000
        for wi in ((0.0, 0.0, 1.0), (0.36, 0.48, 0.8), (0.8, -0.6, 0.0)):
            mei = dr.zeros(mi.MediumInteraction3f, n)
            mei.wi, mei.p = mi.Vector3f(*wi), mi.Point3f(0.5, 0.5, 0.5)
            sampler = mi.load_dict({"type": "independent"})
            sampler.seed(0, n)
            _, weight, _ = phase.sample(mi.PhaseFunctionContext(), mei, sampler.next_1d(), sampler.next_2d())
            albedo = np.array(weight).reshape(3, -1).mean(axis=1)
            assert np.isfinite(albedo).all() and albedo.max() <= 1.0 + 3e-3, (parameters["c_r"], wi, albedo)


def aligned_slab(path, *, optical_depth=2.0, radius=4e-6, thickness=2e-4, half=6e-3, seed=0):
    """Straight fibers along x at random (y, z) in a slab: `optical_depth` at normal incidence."""
    rng = np.random.default_rng(seed)
    count = int(optical_depth / (2 * radius * thickness) * (2 * half) * thickness)
    xs = np.linspace(-half, half, 25)
    lines = [np.column_stack([xs, np.full(25, rng.uniform(-half, half)), np.full(25, rng.uniform(0, thickness))])
             for _ in range(count)]  # fmt: skip
    Fibers.from_polylines(lines, [np.full(25, radius)] * count).write(path)
    return path


@pytest.mark.slow
def test_volume_bcsdf_agrees_with_the_fiber_model_on_a_slab_of_dense_aligned_fibers(tmp_path):
    """Mean radiance of the sample region within 10% front-lit, back-lit and at grazing light, at a voxel
    size holding many fibers (finer voxels break the volume's Poisson assumption: one fiber across a
    voxel is a binary occluder, not an exponential one; see README)."""
    from dataclasses import replace

    from fit.synthetic_targets import apparatus_configuration
    from render_backend.quality import quality_preset
    from render_backend.render import render
    from render_backend.settings import RenderSettings

    slab = aligned_slab(tmp_path / "slab.txt")
    quality = replace(quality_preset("standard"), voxel_size_m=200e-6, max_voxel_optical_depth=None, max_depth=24)
    parameters = PRESETS["cotton"].parameters
    for name, angles in (("front-lit", (60, -90, 45)), ("back-lit", (60, 90, -40)), ("grazing", (60, 0, 10))):
        configuration = apparatus_configuration(*angles)
        means = {model: render(configuration, model, parameters, RenderSettings(quality, spp=128), resolution=(32, 24),
                               fabric=slab).image.mean() for model in ("fiber", "volume-bcsdf")}  # fmt: skip
        ratio = means["volume-bcsdf"] / means["fiber"]
        print(f"{name}: fiber {means['fiber']:.5f}, volume-bcsdf {means['volume-bcsdf']:.5f}, ratio {ratio:.3f}")
        assert abs(ratio - 1) < 0.10, (name, ratio)


@pytest.mark.parametrize("model", ["volume-bcsdf", "microflake"])
def test_volume_models_render_extreme_grids_finitely(model):
    """Empty voxels, a single occupied voxel, fibers exactly along a grid axis, zero orientations."""
    from fit.synthetic_targets import apparatus_configuration
    from render_backend.mitsuba_setup import load_mitsuba
    from render_backend.models.microflake import microflake_medium
    from render_backend.models.volume_bcsdf import volume_bcsdf_medium
    from render_backend.quality import quality_preset
    from render_backend.scene import build_scene

    mi = load_mitsuba()
    medium = volume_bcsdf_medium if model == "volume-bcsdf" else microflake_medium
    parameters = PRESETS["cotton"].parameters
    configuration = apparatus_configuration(60, 90, 60)
    shape = (3, 40, 40)
    origin = (-2e-3, -2e-3, 0.0)
    empty_mostly = np.zeros(shape)
    empty_mostly[1, 20, 20] = 0.3  # a single occupied voxel
    along_x = np.broadcast_to(np.array([1.0, 0.0, 0.0]), (*shape, 3))
    grids = {
        "single voxel": VoxelGrid.from_density(empty_mostly, along_x, origin=origin, voxel_size_m=1e-4,
                                               fiber_radius_m=5e-6),
        "zero orientation": VoxelGrid.from_density(np.full(shape, 0.2), np.zeros((*shape, 3)), origin=origin,
                                                   voxel_size_m=1e-4, fiber_radius_m=5e-6),
        "grid-axis fibers": voxelise(fibers_of(straight((-2e-3, 0.0, 1e-4), (2e-3, 0.0, 1e-4), radius=5e-6)), 1e-4,
                                     bounds=(np.array([-2e-3, -2e-3, 0.0]), np.array([2e-3, 2e-3, 3e-4]))),
    }  # fmt: skip
    for name, grid in grids.items():
        scene = build_scene(mi, configuration, {"slab": medium(mi, grid, parameters)}, (16, 12),
                            quality_preset("preview"), 16, integrator="volpath")  # fmt: skip
        image = np.array(mi.render(scene))
        assert np.isfinite(image).all() and image.min() >= -1e-6 * max(image.max(), 1e-30), (name, image.min())
    with pytest.raises(ValueError, match="empty"):
        medium(mi, VoxelGrid.from_density(np.zeros(shape), along_x, origin=origin, voxel_size_m=1e-4,
                                          fiber_radius_m=5e-6), parameters)  # fmt: skip
