"""Khungurn et al. 2015, supplementary Section 3's rescaling curves: its table of c_i, round trips, the beta_TT clamp, the bounds."""

import numpy as np
import pytest

from fit import rescaling

# The paper's table, column by column (c_1 .. c_9), as printed to six digits.
SEED_TABLE = {
    "c_r": [0.001000, 0.026722, 0.053566, 0.094913, 0.158599, 0.256696, 0.407794, 0.640530, 0.999000],
    "beta_r_deg": [1.000000, 1.800000, 2.680000, 3.648000, 4.712800, 5.884080, 7.172488, 8.589737, 10.000000],
    "c_tt": [0.001000, 0.359470, 0.592206, 0.743304, 0.841401, 0.905087, 0.946434, 0.973278, 0.999000],
    "beta_tt_deg": [1.000000, 1.940000, 3.365000, 5.502500, 8.708750, 13.518125, 20.732187, 31.553281, 45.000000],
    "gamma_tt_deg": [1.000000, 1.940000, 3.365000, 5.502500, 8.708750, 13.518125, 20.732187, 31.553281, 45.000000],
}


@pytest.mark.parametrize("name", list(SEED_TABLE))
def test_knots_reproduce_the_seed_table(name):
    knots = rescaling.curve(name)
    assert np.all(np.diff(knots) > 0)
    np.testing.assert_allclose(knots, SEED_TABLE[name], atol=5e-7, rtol=0)
    np.testing.assert_allclose(rescaling.to_unit(name, knots), np.arange(9) / 8, atol=1e-15)


@pytest.mark.parametrize("name", list(SEED_TABLE))
def test_round_trips_and_monotone(name):
    knots = rescaling.curve(name)
    values = np.concatenate([np.linspace(knots[0], knots[-1], 10_001), knots])
    units = rescaling.to_unit(name, values)
    np.testing.assert_allclose(rescaling.from_unit(name, units), values, rtol=1e-12, atol=1e-12)
    u = np.linspace(0, 1, 10_001)
    np.testing.assert_allclose(rescaling.to_unit(name, rescaling.from_unit(name, u)), u, atol=1e-12)
    assert np.all(np.diff(rescaling.from_unit(name, u)) > 0)


@pytest.mark.parametrize("name", list(SEED_TABLE))
def test_derivative_matches_finite_differences(name):
    u = np.linspace(0.01, 0.99, 97) + 1e-4  # off the knots, where the slope is one-sided
    step = 1e-7
    numeric = (rescaling.from_unit(name, u + step) - rescaling.from_unit(name, u - step)) / (2 * step)
    np.testing.assert_allclose(rescaling.from_unit_derivative(name, u), numeric, rtol=1e-6)


def test_bounds_and_beyond():
    assert rescaling.from_unit("c_tt", 0.0) == 0.001 and rescaling.from_unit("c_tt", 1.0) == 0.999
    # An optimiser's overshoot lands on the bound, with no gradient pulling further out.
    assert rescaling.from_unit("beta_r_deg", -0.5) == 1.0 and rescaling.from_unit("beta_r_deg", 1.7) == 10.0
    assert rescaling.from_unit_derivative("beta_r_deg", np.array([-0.1, 1.1])).tolist() == [0.0, 0.0]
    for bad in (0.0, 1.0, np.nan, [0.5, 2.0]):
        with pytest.raises(ValueError, match=r"c_r .* outside its domain"):
            rescaling.to_unit("c_r", bad)
    with pytest.raises(ValueError, match="unknown parameter 'beta'"):
        rescaling.curve("beta")


def test_beta_tt_is_clamped_to_10_degrees_while_its_curve_keeps_1_to_45():
    assert rescaling.curve("beta_tt_deg")[0] == 1.0
    low, high = rescaling.fit_bounds_unit("beta_tt_deg")
    assert rescaling.from_unit("beta_tt_deg", low) == pytest.approx(10.0, abs=1e-12) and high == 1.0
    clamped = rescaling.clamp_for_fit("beta_tt_deg", np.array([0.0, 0.2, low, 0.9, 1.3]))
    np.testing.assert_allclose(
        rescaling.from_unit("beta_tt_deg", clamped),
        [10, 10, 10, rescaling.from_unit("beta_tt_deg", 0.9), 45],
        atol=1e-12,
    )
    # The other widths keep their whole curve.
    assert rescaling.fit_bounds_unit("gamma_tt_deg") == (0.0, 1.0)
