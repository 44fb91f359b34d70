"""The ΔE00 objective of the white-constrained matrix: white exact, better than least squares where users look, deterministic.

The charts are computed from real spectra: the BabelColor Average ColorChecker
under a CIE illuminant, seen by a camera's measured sensitivities
(colour-science), against the CIE 1931 observer's linear Rec.709 (what the
spectral render writes), evenly lit.
"""

import numpy as np
import pytest
from chart_fixtures import tone_curved

from calib import CalibrationError, solve_white_constrained, white_residual
from calib.calibrate import (
    CONSTRAINT_COST_WARNING,
    PLAUSIBLE_MEAN_DELTA_E,
    _white_reference_y,
    constraint_cost,
    rec709_to_lab,
)
from calib.chart_detection import WHITE_INDEX
from calib.objectives import delta_e_2000, mean_delta_e_2000, reference_white_of, unconstrained_optimum
from calib.reference_chart import WAVELENGTHS_NM, reference_reflectances
from configuration.vocabulary import REC709_LUMINANCE
from swatchlab.demo.chart import DEFAULT_CAMERA


def spectral_chart(camera: str, illuminant: str):
    """(camera RGB, target Rec.709, Lab white luminance) of the chart: 24 x 3, 24 x 3, float."""
    import colour

    def sampled(wavelengths, values):
        return np.interp(WAVELENGTHS_NM, wavelengths, values, left=0.0, right=0.0)

    sensitivities = colour.MSDS_CAMERA_SENSITIVITIES[camera]
    camera_s = np.column_stack([sampled(sensitivities.wavelengths, sensitivities.values[:, k]) for k in range(3)])
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    xyz_bar = np.column_stack([sampled(cmfs.wavelengths, cmfs.values[:, k]) for k in range(3)])
    light = colour.SDS_ILLUMINANTS[illuminant]
    radiance = reference_reflectances("BabelColor Average") * sampled(light.wavelengths, light.values)
    camera_rgb = radiance @ camera_s
    camera_rgb *= 0.8 / camera_rgb.max()
    xyz = radiance @ xyz_bar / (sampled(light.wavelengths, light.values) @ xyz_bar[:, 1])
    target = colour.XYZ_to_RGB(xyz, colour.RGB_COLOURSPACES["sRGB"], apply_cctf_encoding=False)
    white_y = float(target[WHITE_INDEX] @ np.array(REC709_LUMINANCE)) / _white_reference_y("BabelColor Average")
    return camera_rgb, target, white_y


@pytest.fixture(scope="module")
def sigma_under_a():
    return spectral_chart("Sigma SDMerill (NPL)", "A")


@pytest.fixture(scope="module")
def demo_camera():
    return spectral_chart(DEFAULT_CAMERA, "D65")


def both(chart, **options):
    camera, target, white_y = chart
    return {
        objective: solve_white_constrained(camera, target, WHITE_INDEX, objective=objective, reference_white=white_y,
                                           **options)
        for objective in ("lsq", "ciede2000")
    }  # fmt: skip


def test_the_delta_e_objective_keeps_the_white_exact(sigma_under_a):
    camera, target, white_y = sigma_under_a
    matrix = both(sigma_under_a)["ciede2000"]
    assert white_residual(matrix, camera[WHITE_INDEX], target[WHITE_INDEX]) < 1e-12
    # Also with weights, an excluded patch and another anchor (neutral 8).
    weights = np.linspace(0.5, 2.0, 24)
    weights[3] = 0
    matrix = solve_white_constrained(camera, target, 19, weights, objective="ciede2000", reference_white=white_y)
    assert white_residual(matrix, camera[19], target[19]) < 1e-12


def test_it_beats_least_squares_where_least_squares_is_measurably_worse(sigma_under_a):
    # Measured: least squares 2.03 mean ΔE00, the ΔE objective 1.42 (a camera far from the observer, under A).
    camera, target, white_y = sigma_under_a
    means = {name: mean_delta_e_2000(m, camera, target, white_y) for name, m in both(sigma_under_a).items()}
    assert means["ciede2000"] <= means["lsq"] - 0.5, means


def test_it_is_no_worse_than_least_squares_on_the_demo_camera(demo_camera):
    camera, target, white_y = demo_camera
    means = {name: mean_delta_e_2000(m, camera, target, white_y) for name, m in both(demo_camera).items()}
    assert means["ciede2000"] <= means["lsq"], means


def test_it_is_deterministic(demo_camera):
    first, second = both(demo_camera)["ciede2000"], both(demo_camera)["ciede2000"]
    assert np.array_equal(first, second)


def test_it_is_a_minimum_of_the_mean_delta_e_the_report_shows(demo_camera):
    camera, target, white_y = demo_camera
    matrix = both(demo_camera)["ciede2000"]
    # The objective is the report's ΔE: calibrate_chart's Lab (rec709_to_lab) and colour's CIEDE2000.
    import colour

    reported = colour.delta_E(rec709_to_lab(camera @ matrix.T, white_y), rec709_to_lab(target, white_y),
                              method="CIE 2000")  # fmt: skip
    np.testing.assert_allclose(delta_e_2000(camera @ matrix.T, target, white_y), reported, rtol=1e-12)
    best = float(np.mean(reported))
    # No white-keeping perturbation (rows moved orthogonally to a_w) lowers it.
    rng = np.random.default_rng(0)
    a_w = camera[WHITE_INDEX]
    for _ in range(30):
        step = rng.normal(size=(3, 3))
        step -= np.outer(step @ a_w, a_w) / (a_w @ a_w)
        step *= 1e-3 / np.linalg.norm(step)
        assert mean_delta_e_2000(matrix + step, camera, target, white_y) >= best - 1e-9


def test_a_zero_weight_is_a_patch_left_out(demo_camera):
    camera, target, white_y = demo_camera
    weights = np.ones(24)
    weights[[2, 14]] = 0
    keep = weights > 0
    with_zeros = solve_white_constrained(camera, target, WHITE_INDEX, weights, objective="ciede2000",
                                         reference_white=white_y)  # fmt: skip
    dropped = solve_white_constrained(camera[keep], target[keep], WHITE_INDEX - 2, objective="ciede2000",
                                      reference_white=white_y)  # fmt: skip
    np.testing.assert_allclose(with_zeros, dropped, rtol=1e-6, atol=1e-8)


def test_the_default_reference_white_is_the_reports_when_the_anchor_is_the_white(demo_camera):
    camera, target, white_y = demo_camera
    assert reference_white_of(target[WHITE_INDEX]) == pytest.approx(white_y, rel=1e-12)
    default = solve_white_constrained(camera, target, WHITE_INDEX, objective="ciede2000")
    np.testing.assert_allclose(default, both(demo_camera)["ciede2000"], rtol=1e-9)


def test_refusals_are_the_least_squares_ones(demo_camera):
    camera, target, _ = demo_camera
    with pytest.raises(CalibrationError, match="only 5 valid patches"):
        solve_white_constrained(camera[:5], target[:5], 0, objective="ciede2000")
    greys = np.outer(np.linspace(0.1, 0.9, 8), [1.0, 1.0, 1.0])
    with pytest.raises(CalibrationError, match="singular"):
        solve_white_constrained(greys, greys, 7, objective="ciede2000")


def constraint_of(camera, target, white_y):
    matrix = solve_white_constrained(camera, target, WHITE_INDEX, objective="ciede2000", reference_white=white_y)
    return matrix, constraint_cost(camera, target, matrix, WHITE_INDEX, white_y)


def test_the_constraint_costs_little_on_a_linear_chart(demo_camera):
    # Measured: white exact 0.84, unconstrained 0.81 (its white off by ΔE00 0.44): the constraint costs 0.03.
    camera, target, white_y = demo_camera
    matrix, constraint = constraint_of(camera, target, white_y)
    white_exact = mean_delta_e_2000(matrix, camera, target, white_y)
    assert constraint.cost == pytest.approx(white_exact - constraint.delta_e["mean"], abs=1e-12)
    assert 0 <= constraint.cost < 0.2 and constraint.warning is None
    assert constraint.white_delta_e > 0.1  # the unconstrained matrix buys its mean with the white
    assert set(constraint.to_dict()) == {"objective", "matrix", "delta_e", "white_delta_e"}


def test_a_tone_curved_chart_costs_over_one_and_is_warned_about(demo_camera):
    # Measured: white exact 15.9, unconstrained 6.6: the constraint costs 9.3.
    camera, target, white_y = demo_camera
    _, constraint = constraint_of(tone_curved(camera), target, white_y)
    assert constraint.cost > CONSTRAINT_COST_WARNING
    assert "JPEG" in constraint.warning and "raw" in constraint.warning and f"{constraint.cost:.2f}" in (
        constraint.warning)  # fmt: skip
    assert constraint.delta_e["mean"] <= PLAUSIBLE_MEAN_DELTA_E  # a real chart: not refused as a false detection


def test_the_unconstrained_optimum_is_a_minimum_never_worse_than_its_start(sigma_under_a):
    camera, target, white_y = sigma_under_a
    white_exact = both(sigma_under_a)["ciede2000"]
    free = unconstrained_optimum(camera, target, white_y, starts=(white_exact,))
    best = mean_delta_e_2000(free, camera, target, white_y)
    assert best <= mean_delta_e_2000(white_exact, camera, target, white_y)
    assert np.array_equal(free, unconstrained_optimum(camera, target, white_y, starts=(white_exact,)))
    rng = np.random.default_rng(1)
    for _ in range(30):
        step = rng.normal(size=(3, 3))
        assert mean_delta_e_2000(free + 1e-3 * step / np.linalg.norm(step), camera, target, white_y) >= best - 1e-9
    # Whatever the exposure: the photograph's scale is divided out, the matrix scales back.
    scaled = unconstrained_optimum(camera * 1e-3, target, white_y, starts=(white_exact * 1e3,))
    np.testing.assert_allclose(scaled, free * 1e3, rtol=1e-4)
