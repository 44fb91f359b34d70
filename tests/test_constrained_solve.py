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
