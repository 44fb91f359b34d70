"""The rendered chart reference: the patch quads land where the patches render, with the spectra's colours."""

import colour
import numpy as np
import pytest

from calib import WHITE_INDEX, ChartDetection, detect_chart, sample_patches, verify_chart
from calib.reference_chart import WAVELENGTHS_NM, reference_reflectances, render_reference
from configuration import Camera, ChartPlacement, Configuration, Light, SamplePlacement, Spectrum

RESOLUTION = (320, 240)


def chart_configuration(spectrum=None, rotation_deg=10.0, reference="BabelColor Average"):
    spectrum = spectrum or Spectrum("d65")
    return Configuration(
        camera=Camera((0.03, -0.3, 0.45), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 45.0),
        light=Light((0.1, -0.2, 0.5), spectrum, 0.3),
        chart=ChartPlacement((0.005, 0.0, 0.0), rotation_deg, (0.2794, 0.2159), reference),
    )


@pytest.fixture(scope="module")
def d65_render():
    return render_reference(chart_configuration(), RESOLUTION, spp=32)


def test_projected_quads_are_mitsubas_projection(d65_render):
    import drjit as dr

    from render_backend.chart_scene import patch_corners_world, project_points
    from render_backend.mitsuba_setup import load_mitsuba

    mi = load_mitsuba(spectral=True)
    configuration = chart_configuration()
    camera = configuration.camera
    sensor = mi.load_dict({
        "type": "perspective", "fov": camera.fov_deg, "fov_axis": "x",
        "to_world": mi.ScalarTransform4f().look_at(origin=camera.position, target=camera.target, up=camera.up),
        "film": {"type": "hdrfilm", "width": RESOLUTION[0], "height": RESOLUTION[1]},
    })  # fmt: skip
    points = patch_corners_world(configuration).reshape(-1, 3)
    interaction = dr.zeros(mi.Interaction3f, len(points))
    interaction.p = mi.Point3f(points.T.astype(np.float32))
    direction, _ = sensor.sample_direction(interaction, mi.Point2f(0.5, 0.5))
    np.testing.assert_allclose(project_points(configuration, RESOLUTION, points), np.array(direction.uv).T, atol=1e-3)
    np.testing.assert_allclose(d65_render.quads.reshape(-1, 2), np.array(direction.uv).T, atol=1e-3)


def test_the_detector_finds_the_rendered_patches_where_they_were_projected(d65_render):
    detection = detect_chart(d65_render.image)
    offsets = np.linalg.norm(detection.quads.mean(axis=1) - d65_render.quads.mean(axis=1), axis=1)
    patch_px = np.linalg.norm(d65_render.quads[:, 1] - d65_render.quads[:, 0], axis=1).mean()
    assert offsets.max() < 0.12 * patch_px, (offsets.max(), patch_px)  # MCC fits a chart model: close, not exact
    verify_chart(sample_patches(d65_render.image, None, ChartDetection(d65_render.quads, "projected")))
    assert d65_render.variant.endswith("_spectral")


def test_patch_colours_are_the_spectra_under_d65(d65_render):
    rendered = sample_patches(d65_render.image, None, ChartDetection(d65_render.quads, "projected")).mean
    reflectances = reference_reflectances("BabelColor Average")
    shape = colour.SpectralShape(WAVELENGTHS_NM[0], WAVELENGTHS_NM[-1], 5)
    expected = np.array([
        colour.sd_to_XYZ(colour.SpectralDistribution(dict(zip(WAVELENGTHS_NM, r, strict=True))).align(shape),
                         illuminant=colour.SDS_ILLUMINANTS["D65"].copy().align(shape))
        for r in reflectances
    ])  # fmt: skip
    rendered_xyz = colour.RGB_to_XYZ(rendered, colour.RGB_COLOURSPACES["sRGB"], apply_cctf_decoding=False)
    np.testing.assert_allclose(colour.XYZ_to_xy(rendered_xyz), colour.XYZ_to_xy(expected), atol=0.006)


def test_light_spectra_reach_the_chart(d65_render):
    warm = render_reference(chart_configuration(Spectrum("blackbody", kelvin=3000.0)), RESOLUTION, spp=8)
    white = sample_patches(warm.image, None, ChartDetection(warm.quads, "projected")).mean[WHITE_INDEX]
    assert white[0] > 1.5 * white[2]
    # Every spectrum is scaled to D65's luminance: intensity_w_sr means the same whatever the colour.
    d65_white = sample_patches(d65_render.image, None, ChartDetection(d65_render.quads, "projected")).mean[WHITE_INDEX]
    weights = np.array([0.2126, 0.7152, 0.0722])
    assert white @ weights == pytest.approx(d65_white @ weights, rel=0.05)
    green_lamp = Spectrum("tabulated", wavelengths_nm=(380.0, 500.0, 550.0, 600.0, 780.0), values=(0, 0, 1, 0, 0))
    lit = render_reference(chart_configuration(green_lamp), RESOLUTION, spp=8)
    white = sample_patches(lit.image, None, ChartDetection(lit.quads, "projected")).mean[WHITE_INDEX]
    assert white[1] > white[0] and white[1] > white[2]


def test_every_reference_set_renders_and_a_sample_shot_is_refused():
    for reference in ("ColorChecker N Ohta", "ISO 17321-1"):
        assert np.isfinite(render_reference(chart_configuration(reference=reference), (64, 48), spp=4).image).all()
    with pytest.raises(ValueError, match="chart reference 'Pantone'"):
        reference_reflectances("Pantone")
    sample = Configuration(camera=chart_configuration().camera, light=chart_configuration().light,
                           sample=SamplePlacement((0.05, 0.05)))  # fmt: skip
    with pytest.raises(ValueError, match="no chart placement"):
        render_reference(sample, (64, 48))
