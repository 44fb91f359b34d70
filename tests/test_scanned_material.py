"""CT scans as materials: density and orientation grids named in session.toml render with the volume models,
cropped to what the camera sees and turned with the sample; the fiber model and the fit say why they cannot."""

import json

import numpy as np
import pytest
from conftest import SessionFolder, base_manifest, run_cli, sample_shot, to_toml

from configuration import Configuration, SamplePlacement
from fit.synthetic_targets import apparatus_configuration
from ingest.manifest import ManifestError, load_session
from render_backend.geometry.fabric_geometry import Region
from render_backend.geometry.voxel_grid import ScannedFabric, write_vol
from render_backend.settings import RenderSettings

RADIUS = 6e-6
VOXEL = 2e-4


def aligned_scan(folder, direction, *, half_width_m=4e-3, fraction=0.2, name="scan"):
    """A square slab (centred on the sample, top at z = 0) of fibers along `direction`, as two .vol files."""
    cells = round(2 * half_width_m / VOXEL)
    density = np.full((2, cells, cells), fraction, dtype=np.float32)
    orientation = np.broadcast_to(np.asarray(direction, dtype=np.float32), (*density.shape, 3))
    origin = (-half_width_m, -half_width_m, -2 * VOXEL)
    write_vol(folder / f"{name}-density.vol", density, origin, VOXEL)
    write_vol(folder / f"{name}-orientation.vol", orientation, origin, VOXEL)
    return ScannedFabric(folder / f"{name}-density.vol", folder / f"{name}-orientation.vol", RADIUS)


def test_cropping_keeps_the_voxels_over_the_region_and_their_place(tmp_path):
    grid = aligned_scan(tmp_path, (1.0, 0.0, 0.0)).load()
    assert grid.shape == (2, 40, 40)
    part = grid.cropped(Region(-1e-3, 1.1e-3, 0.0, 3e-3))
    assert part.shape == (2, 15, 11)  # x from voxel 15 to 25 (1.1 mm reaches into the 26th), y 20 to 35
    np.testing.assert_allclose(part.origin, [-1e-3, 0.0, -4e-4], atol=1e-12)
    assert part.occupied == part.sigma_t.size
    outside = grid.cropped(Region(1.0, 2.0, 1.0, 2.0))  # nothing overlaps: one voxel at the nearest corner
    assert outside.shape == (2, 1, 1)


def test_a_scanned_sample_turned_by_90_degrees_is_the_scan_turned(tmp_path):
    """Fibers along x on a sample turned 90 deg render as fibers along y on an unturned one: the box and
    the fiber directions both turn (turning only one would show under this light across the fibers)."""
    from render_backend.render import render

    along_x = aligned_scan(tmp_path, (1.0, 0.0, 0.0), name="x")
    along_y = aligned_scan(tmp_path, (0.0, 1.0, 0.0), name="y")
    base = apparatus_configuration(60.0, 0.0, 30.0)
    turned = Configuration(base.camera, base.light, SamplePlacement(base.sample.size_m, rotation_deg=90.0))
    parameters = {"c_r": 0.3, "beta_r_deg": 6.0, "c_tt": 0.6, "beta_tt_deg": 20.0, "gamma_tt_deg": 20.0}
    means = {}
    for name, configuration, scan in (("x turned", turned, along_x), ("y", base, along_y), ("x", base, along_x)):
        image = render(configuration, "volume-bcsdf", parameters, RenderSettings("preview", spp=64), resolution=(32, 24),
                       fabric=scan).image  # fmt: skip
        assert np.isfinite(image).all()
        means[name] = float(image.mean())
    print(means)
    assert means["x turned"] == pytest.approx(means["y"], rel=0.05)
    assert abs(means["x"] - means["y"]) > 0.2 * means["y"]  # the light does tell the two directions apart


def test_culling_a_scan_changes_nothing_the_camera_sees(tmp_path):
    from render_backend.render import render

    scan = aligned_scan(tmp_path, (0.6, 0.8, 0.0), half_width_m=2e-2)  # wider than the 12 mm the camera sees
    configuration = apparatus_configuration(90.0, 30.0, 45.0)
    parameters = {"c_r": 0.3, "beta_r_deg": 6.0, "c_tt": 0.6, "beta_tt_deg": 20.0, "gamma_tt_deg": 20.0}
    images = [render(configuration, "microflake", parameters, RenderSettings("preview", spp=64), resolution=(24, 18),
                     fabric=scan, cull=cull).image for cull in (True, False)]  # fmt: skip
    assert images[0].mean() > 0
    assert images[0].mean() == pytest.approx(images[1].mean(), rel=0.05)


def test_the_fiber_model_refuses_a_scan_and_says_which_models_can(tmp_path):
    from render_backend.render import render

    scan = aligned_scan(tmp_path, (1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="needs fiber curves; a scanned grid renders with volume-bcsdf, microflake"):
        render(apparatus_configuration(60.0, 0.0, 30.0), "fiber", {}, RenderSettings("preview"), resolution=(8, 6),
               fabric=scan)  # fmt: skip


def test_unreadable_scan_files_name_the_file(tmp_path):
    (tmp_path / "bad.vol").write_bytes(b"VOL\x03")
    with pytest.raises(ValueError, match=r"bad\.vol"):
        ScannedFabric(tmp_path / "bad.vol", tmp_path / "bad.vol", RADIUS).load()


def scan_manifest(folder, material: dict) -> list[str]:
    manifest = base_manifest(materials={"scan": material}, shots=[sample_shot("a.dng", material="scan")])
    (folder / "session.toml").write_text(to_toml(manifest))
    (folder / "a.dng").write_bytes(b"")
    with pytest.raises(ManifestError) as caught:
        load_session(folder)
    return caught.value.problems


@pytest.mark.parametrize(
    "material, expected",
    [
        ({"density_grid": "scan-density.vol", "orientation_grid": "scan-orientation.vol"},
         "materials.scan.fiber_radius_m: missing (required)"),
        ({"density_grid": "nowhere.vol", "orientation_grid": "scan-orientation.vol", "fiber_radius_m": RADIUS},
         "materials.scan.density_grid: file 'nowhere.vol' not found"),
        ({"density_grid": "scan-density.vol", "fiber_radius_m": RADIUS},
         "materials.scan.orientation_grid: missing (required with a .vol density_grid"),
        ({"density_grid": "scan-density.raw", "orientation_grid": "scan-orientation.vol", "fiber_radius_m": RADIUS},
         "materials.scan.density_grid: 'scan-density.raw': expected a Mitsuba .vol grid or a .npz"),
        ({"density_grid": "scan-density.vol", "orientation_grid": "scan-orientation.vol", "fiber_radius_m": 0.0},
         "materials.scan.fiber_radius_m: expected a number in (0.0, 0.001]"),
        ({"preset": "silk", "fiber_radius_m": RADIUS}, "materials.scan.fiber_radius_m: only applies with a density_grid"),
        ({"geometry": "scan-density.vol", "density_grid": "scan-density.vol", "orientation_grid": "scan-orientation.vol",
          "fiber_radius_m": RADIUS}, "materials.scan: give a geometry file or a density_grid, not both"),
    ],
)  # fmt: skip
def test_scanned_material_faults_are_named_by_field(tmp_path, material, expected):
    aligned_scan(tmp_path, (1.0, 0.0, 0.0))
    problems = scan_manifest(tmp_path, material)
    assert any(expected in problem for problem in problems), problems


def test_a_scanned_session_renders_with_the_volume_models_end_to_end(tmp_path):
    """session.toml names a .npz scan; `render --model all` renders it with both volume models, skips the
    fiber model with its reason, and `fit` refuses the material by name."""
    root = tmp_path / "session"
    root.mkdir()
    grid = aligned_scan(root, (1.0, 0.0, 0.0), half_width_m=1e-2).load()
    np.savez(root / "scan.npz", density=grid.volume_fraction, orientation=grid.orientation, origin=grid.origin,
             voxel_size_m=grid.voxel_size_m)  # fmt: skip
    folder = SessionFolder(root=root, manifest=base_manifest(
        materials={"scan": {"density_grid": "scan.npz", "fiber_radius_m": RADIUS, "preset": "cotton"}}))  # fmt: skip
    configuration = apparatus_configuration(60.0, 0.0, 30.0)
    camera = configuration.camera
    folder.add_dng("a.dng", shot=sample_shot("a.dng", material="scan", camera={
        "position": list(camera.position), "target": [0.0, 0.0, 0.0], "up": [0.0, 0.0, 1.0],
        "fov_deg": camera.fov_deg}, light={"position": list(configuration.light.position)}))  # fmt: skip
    folder.add_dng("chart.dng", shot={"file": "chart.dng", "role": "chart"})
    folder.write()
    workspace = tmp_path / "workspace"
    result = run_cli("ingest", str(root), "--demosaic", "half", "--workspace", str(workspace))
    assert result.returncode == 0, result.stderr

    result = run_cli("render", "test-session", "--model", "all", "--quality", "preview", "--spp", "8", "--json",
                     "--workspace", str(workspace))  # fmt: skip
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert sorted(r["model"] for r in report["renders"]) == ["microflake", "volume-bcsdf"]
    assert report["skipped"] == [{"file": "a.dng", "why": "material 'scan' is a scanned grid; the fiber model needs "
                                  "fiber curves"}]  # fmt: skip
    assert "skipped a.dng" in result.stderr
    from catalog import Workspace

    with Workspace(workspace, read_only=True) as ws:
        for render in report["renders"]:
            image = ws.objects.get(render["render"])["RGB"]
            assert image.shape == (32, 48, 3)  # the photograph's size (96 x 64 raw, half demosaic)
            assert np.isfinite(image).all() and image.mean() > 0

    result = run_cli("render", "test-session", "--model", "fiber", "--workspace", str(workspace))
    assert result.returncode != 0
    assert "nothing this model can render (try --model volume-bcsdf or microflake)" in result.stderr

    result = run_cli("fit", "test-session", "--material", "scan", "--workspace", str(workspace))
    assert result.returncode != 0
    assert "material 'scan' is a scanned grid" in result.stderr
