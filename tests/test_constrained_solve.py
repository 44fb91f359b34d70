"""The white-constrained colour matrix against an independent KKT solve, at extreme exposures and conditions."""

import numpy as np
import pytest

from calib import CalibrationError, apply_matrix, solve_white_constrained, white_residual

TRUTH = np.array([[1.6, -0.4, -0.1], [-0.2, 1.3, -0.15], [0.05, -0.5, 1.5]])


def patches(n=24, seed=0):
    rng = np.random.default_rng(seed)
    camera = rng.uniform(0.03, 0.9, size=(n, 3))
    camera[0] = [0.9, 0.85, 0.8]  # the white
    return camera


def kkt_solve(a, b, white, weights):
    """Independent reference: the KKT system of the constrained least squares, all three rows at once."""
    h = (a * weights[:, None]).T @ a
    system = np.zeros((4, 4))
    system[:3, :3] = 2 * h
    system[:3, 3] = a[white]
    system[3, :3] = a[white]
    rows = []
    for k in range(3):
        rhs = np.concatenate([2 * (a * weights[:, None]).T @ b[:, k], [b[white, k]]])
        rows.append(np.linalg.solve(system, rhs)[:3])
    return np.array(rows)


def test_recovers_an_exact_matrix_and_the_row_convention():
    a = patches()
    b = a @ TRUTH.T
    matrix = solve_white_constrained(a, b, white_index=0)
    np.testing.assert_allclose(matrix, TRUTH, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(apply_matrix(a.reshape(4, 6, 3), matrix).reshape(-1, 3), b, rtol=1e-5)


@pytest.mark.parametrize("exposure", [1e-3, 1.0, 1e3])
def test_matches_the_kkt_solution_with_noise_and_weights_and_keeps_white_exact(exposure):
    rng = np.random.default_rng(1)
    a = patches() * exposure
    b = a @ TRUTH.T / exposure * rng.uniform(0.9, 1.1, size=(24, 3))  # a render at another scale, noisy
    weights = rng.uniform(0.2, 2.0, size=24)
    matrix = solve_white_constrained(a, b, white_index=0, weights=weights)
    np.testing.assert_allclose(matrix, kkt_solve(a, b, 0, weights), rtol=1e-7)
    assert white_residual(matrix, a[0], b[0]) <= 1e-12


def test_it_is_the_constrained_minimum():
    rng = np.random.default_rng(2)
    a = patches()
    b = a @ TRUTH.T + rng.normal(0, 0.02, size=(24, 3))
    matrix = solve_white_constrained(a, b, white_index=0)

    def loss(m):
        return float(np.sum((a @ m.T - b) ** 2))

    # Any perturbation that keeps the constraint (rows moved orthogonally to a_w) costs more.
    for _ in range(50):
        step = rng.normal(size=(3, 3))
        step -= np.outer(step @ a[0], a[0]) / (a[0] @ a[0])
        assert loss(matrix + 1e-3 * step) > loss(matrix)
    unconstrained = np.linalg.lstsq(a, b, rcond=None)[0].T
    assert loss(unconstrained) <= loss(matrix)  # the constraint has a price, never a discount


def test_anchor_elsewhere_and_zero_weights_drop_patches():
    a = patches()
    a[3] = [0.5, 0.45, 0.4]  # a neutral, anchoring instead of the white
    b = a @ TRUTH.T
    b[5] += 0.5  # an outlier, given no weight
    weights = np.ones(24)
    weights[5] = 0
    matrix = solve_white_constrained(a, b, white_index=3, weights=weights)
    np.testing.assert_allclose(matrix, TRUTH, rtol=1e-10, atol=1e-12)


def test_refusals():
    a = patches()
    b = a @ TRUTH.T
    with pytest.raises(CalibrationError, match="only 5 valid patches"):
        solve_white_constrained(a[:5], b[:5], white_index=0)
    greys = np.outer(np.linspace(0.1, 0.9, 8), [1.0, 1.0, 1.0])
    with pytest.raises(CalibrationError, match="singular"):
        solve_white_constrained(greys, greys, white_index=7)
    with pytest.raises(CalibrationError, match="positive"):
        bad = a.copy()
        bad[0] = [0.0, 0.5, 0.5]
        solve_white_constrained(bad, b, white_index=0)
    with pytest.raises(CalibrationError, match="same shape"):
        solve_white_constrained(a, b[:, :2], white_index=0)
    with pytest.raises(CalibrationError, match="weights"):
        solve_white_constrained(a, b, white_index=0, weights=-np.ones(24))


# -- the extremes: a finite matrix with the white exact, or a CalibrationError that says why ---------------------------

OBJECTIVES = ("lsq", "ciede2000")


def chart_like(seed=3):
    """A chart-like camera/target pair that no 3x3 fits exactly (the target's colours bent a little)."""
    rng = np.random.default_rng(seed)
    a = patches(seed=seed)
    b = (a @ TRUTH.T) * rng.uniform(0.9, 1.1, size=(24, 3))
    b[0] = a[0] @ TRUTH.T
    return a, b


def assert_white_exact(matrix, a, b, white=0):
    assert np.all(np.isfinite(matrix))
    assert white_residual(matrix, a[white], b[white]) <= 1e-12


@pytest.mark.parametrize("objective", OBJECTIVES)
def test_a_dark_chart_gives_the_same_matrix_scaled(objective):
    a, b = chart_like()
    bright = solve_white_constrained(a, b, 0, objective=objective)
    dark = solve_white_constrained(a * 1e-4, b, 0, objective=objective)  # every patch ~1e-4 of full scale
    assert_white_exact(dark, a * 1e-4, b)
    np.testing.assert_allclose(dark * 1e-4, bright, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("objective", OBJECTIVES)
def test_exposure_differences_of_1e6_between_camera_and_target(objective):
    a, b = chart_like()
    reference = solve_white_constrained(a, b, 0, objective=objective)
    # The camera 1e-3 of the target's scale, then 1e3: a factor 1e6 between the two cases and across the matrix.
    for scale in (1e-3, 1e3):
        matrix = solve_white_constrained(a * scale, b / scale, 0, objective=objective)
        assert_white_exact(matrix, a * scale, b / scale)
        np.testing.assert_allclose(matrix * scale**2, reference, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("objective", OBJECTIVES)
def test_a_nearly_clipped_chart(objective):
    rng = np.random.default_rng(4)
    a = rng.uniform(0.3, 1.3, size=(24, 3))
    a[0] = [0.999, 0.998, 0.997]  # the white just under full scale
    b = a @ TRUTH.T * rng.uniform(0.95, 1.05, size=(24, 3))
    b[0] = a[0] @ TRUTH.T
    clipped = np.minimum(a, 1.0)  # bright patches saturate in one or more channels
    assert np.sum(clipped == 1.0) >= 10
    matrix = solve_white_constrained(clipped, b, 0, objective=objective)
    assert_white_exact(matrix, clipped, b)


def test_a_chart_whose_patches_hardly_vary_is_refused_naming_the_cause():
    rng = np.random.default_rng(5)
    white = np.array([0.9, 0.85, 0.8])
    a = np.outer(rng.uniform(0.05, 1.0, 24), white) * (1 + 1e-9 * rng.normal(size=(24, 3)))
    a[0] = white
    for objective in OBJECTIVES:
        with pytest.raises(CalibrationError, match="every patch is the white's colour at another brightness"):
            solve_white_constrained(a, a @ TRUTH.T, 0, objective=objective)


def test_a_camera_with_two_channels_almost_equal():
    rng = np.random.default_rng(6)
    a = patches()
    a[:, 2] = a[:, 1] * (1 + 1e-9 * rng.normal(size=24))  # blue is green, to a billionth
    b = a @ TRUTH.T + rng.normal(0, 0.01, size=(24, 3))
    b[0] = a[0] @ TRUTH.T
    with pytest.raises(CalibrationError, match=r"camera channels G and B move together.*singular"):
        solve_white_constrained(a, b, 0)
    # A thousandth apart the camera still separates them: a matrix, finite, with the white exact.
    a[:, 2] = a[:, 1] * (1 + 1e-3 * rng.normal(size=24))
    b[0] = a[0] @ TRUTH.T
    for objective in OBJECTIVES:
        matrix = solve_white_constrained(a, b, 0, objective=objective)
        assert_white_exact(matrix, a, b)


def test_objective_and_reference_white_are_checked():
    a, b = chart_like()
    with pytest.raises(ValueError, match="objective 'cie76'"):
        solve_white_constrained(a, b, 0, objective="cie76")
    for bad in (0.0, -1.0, np.nan):
        with pytest.raises(CalibrationError, match="reference_white"):
            solve_white_constrained(a, b, 0, objective="ciede2000", reference_white=bad)
