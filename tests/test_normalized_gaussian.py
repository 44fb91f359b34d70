"""Khungurn et al. 2015, supplementary Section 2: G(mu, sigma) by Lemma 2.1 against 50-digit quadrature, Q >= cos^2, energy <= 1."""

import math

import mpmath
import numpy as np
import pytest
from scipy.integrate import quad

from render_backend.plugins.normalized_gaussian import (
    Q_COEFFICIENTS,
    gaussian_normalization,
    gaussian_normalization_drjit,
    normalized_gaussian,
    normalized_gaussian_drjit,
    polynomial_q,
)

# The domain's corners and interior: mu in [-90, 90] deg, sigma in [0.5, 60] deg.
MU_DEG = (-90.0, -89.9, -67.5, -45.0, -10.0, 0.0, 30.0, 89.0, 90.0)
SIGMA_DEG = (0.5, 1.0, 3.0, 10.0, 25.0, 45.0, 60.0)
# Inputs exactly representable in float32, so the float64 and float32 versions meet one reference.
GRID = [(float(np.float32(math.radians(m))), float(np.float32(math.radians(s)))) for m in MU_DEG for s in SIGMA_DEG]
# Q's coefficients p_0 .. p_8 as the seed writes them (supplementary Section 2), exact decimals: the reference
# is the paper's Q, not the float64-rounded Q_COEFFICIENTS the code evaluates (near mu = +-90 deg, where Q is
# small, that rounding alone is 8.7e-14 of G).
SEED_Q_DECIMALS = ("1.0001", "0", "-0.999745", "0", "0.3322", "0", "-0.04301", "0", "0.002439")


def quadrature_g_q(mu: float, sigma: float) -> float:
    """The integral of g * Q over [-pi/2, pi/2] by mpmath at 50 digits (Q from the seed's exact decimals), split
    where g bends."""
    with mpmath.workdps(50):
        mu_, sigma_ = mpmath.mpf(mu), mpmath.mpf(sigma)
        low, high = -mpmath.pi / 2, mpmath.pi / 2
        coefficients = [mpmath.mpf(c) for c in SEED_Q_DECIMALS]

        def integrand(t):
            q = mpmath.fsum(c * t**i for i, c in enumerate(coefficients))
            return q * mpmath.exp(-((t - mu_) ** 2) / (2 * sigma_**2)) / (sigma_ * mpmath.sqrt(2 * mpmath.pi))

        breaks = {low, high} | {min(max(mu_ + k * sigma_, low), high) for k in (-8, -3, -1, 0, 1, 3, 8)}
        return float(mpmath.quad(integrand, sorted(breaks)))


@pytest.fixture(scope="module")
def reference() -> np.ndarray:
    return np.array([quadrature_g_q(mu, sigma) for mu, sigma in GRID])


@pytest.mark.slow
def test_float64_matches_50_digit_quadrature(reference):
    mu, sigma = np.array(GRID).T
    relative = np.abs(gaussian_normalization(mu, sigma) / reference - 1)
    assert relative.max() <= 1.5e-13, GRID[int(relative.argmax())]  # measured 8.7e-14, at mu -90 deg, sigma 0.5 deg


def test_drjit_float32_matches_50_digit_quadrature(reference):
    from render_backend.mitsuba_setup import ensure_llvm

    ensure_llvm()
    from drjit.llvm import Float

    mu, sigma = np.array(GRID, dtype=np.float32).T
    values = np.array(gaussian_normalization_drjit(Float(mu), Float(sigma)), dtype=float)
    relative = np.abs(values / reference - 1)
    assert relative.max() <= 1e-5, GRID[int(relative.argmax())]
    theta = np.float32(0.3)
    np.testing.assert_allclose(
        np.array(normalized_gaussian_drjit(Float(np.full_like(mu, theta)), Float(mu), Float(sigma))),
        normalized_gaussian(float(theta), mu.astype(float), sigma.astype(float)),
        rtol=2e-5,
        atol=1e-30,  # far tails underflow in float32
    )


def test_q_coefficients_are_the_seeds_decimals_rounded_once():
    assert tuple(float(c) for c in SEED_Q_DECIMALS) == Q_COEFFICIENTS


def test_q_bounds_cos_squared_from_above():
    theta = np.linspace(-math.pi / 2, math.pi / 2, 2_000_001)
    gap = polynomial_q(theta) - np.cos(theta) ** 2
    assert gap.min() >= 0.0
    assert gap.max() < 1e-3  # and it is a tight bound


@pytest.mark.parametrize("mu_deg", MU_DEG)
@pytest.mark.parametrize("sigma_deg", SIGMA_DEG)
def test_normalized_gaussian_conserves_energy(mu_deg, sigma_deg):
    mu, sigma = math.radians(mu_deg), math.radians(sigma_deg)
    points = [min(max(mu + k * sigma, -math.pi / 2), math.pi / 2) for k in (-4, -1, 0, 1, 4)]

    def integral(weight):
        value, _ = quad(
            lambda t: normalized_gaussian(t, mu, sigma) * weight(t),
            -math.pi / 2,
            math.pi / 2,
            points=points,
            limit=200,
            epsabs=1e-14,
            epsrel=1e-12,
        )
        return value

    assert integral(lambda t: math.cos(t) ** 2) <= 1.0 + 1e-12
    assert integral(polynomial_q) == pytest.approx(1.0, abs=1e-9)  # G normalises exactly against Q


def test_arrays_broadcast_and_stay_finite_at_the_corners():
    mu = np.radians([[-90.0], [0.0], [90.0]])
    sigma = np.radians([0.5, 60.0])
    values = gaussian_normalization(mu, sigma)
    assert values.shape == (3, 2) and np.all(np.isfinite(values)) and np.all(values > 0)
    theta = np.radians(np.linspace(-90, 90, 7))[:, None, None]
    assert np.all(np.isfinite(normalized_gaussian(theta, mu, sigma)))
