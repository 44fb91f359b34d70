"""The normalised Gaussian in theta of Khungurn et al. 2015 (supplementary Section 2), G(mu, sigma) by Lemma 2.1.

    g_bar(theta; mu, sigma) = g(theta; mu, sigma) / G(mu, sigma),
    G(mu, sigma) = integral over [-pi/2, pi/2] of g(theta; mu, sigma) Q(theta) dtheta,

where Q is the paper's degree-8 polynomial bound Q(theta) >= cos^2(theta), so that
the integral of g_bar * cos^2 over [-pi/2, pi/2] is at most 1 (energy conservation).
The float64 numpy functions (radians) are the reference; the `*_drjit` ones below are the
same formulas in Dr.Jit, which the plugins run.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
from scipy.special import erf, erfc

# Q(theta) = 0.002439 t^8 - 0.04301 t^6 + 0.3322 t^4 - 0.999745 t^2 + 1.0001, as p_0 .. p_8.
Q_COEFFICIENTS = (1.0001, 0.0, -0.999745, 0.0, 0.3322, 0.0, -0.04301, 0.0, 0.002439)
THETA_LOW, THETA_HIGH = -math.pi / 2, math.pi / 2


def gaussian(theta, mu, sigma):
    """The Gaussian density g(theta; mu, sigma)."""
    theta, mu, sigma = np.asarray(theta, float), np.asarray(mu, float), np.asarray(sigma, float)
    return np.exp(-0.5 * ((theta - mu) / sigma) ** 2) / (sigma * math.sqrt(2.0 * math.pi))


def polynomial_q(theta):
    """The paper's polynomial Q(theta), an upper bound of cos^2 on [-pi/2, pi/2]."""
    return np.polynomial.polynomial.polyval(np.asarray(theta, float), Q_COEFFICIENTS)


def taylor_shift(p, centre: float) -> tuple[float, ...]:
    """Coefficients of P(centre + y) in powers of y, computed exactly (rationals) then rounded once."""
    exact_p = [Fraction(c) for c in p]
    exact_c = Fraction(centre)
    k = len(p) - 1
    return tuple(
        float(sum(exact_p[i] * math.comb(i, j) * exact_c ** (i - j) for i in range(j, k + 1))) for j in range(k + 1)
    )


# Q expanded about the centres that every mu in [-pi/2, pi/2] lies within pi/4 of. Near +-pi/2, Q is
# small (as cos^2 is) and its monomials about 0 cancel: about +-pi/2 its value is carried directly.
Q_CENTRES = (THETA_LOW, 0.0, THETA_HIGH)
Q_ABOUT_CENTRES = tuple(taylor_shift(Q_COEFFICIENTS, centre) for centre in Q_CENTRES)


def _shift_to_mu(mu: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """Q's coefficients about mu (elementwise), from the nearest exact expansion."""
    nearest = np.argmin(np.abs(mu[..., None] - np.asarray(Q_CENTRES)), axis=-1)
    d = mu - np.asarray(Q_CENTRES)[nearest]
    r = np.asarray(Q_ABOUT_CENTRES)[nearest]  # (..., k + 1)
    k = r.shape[-1] - 1
    # Synthetic division: q_j = sum_{i >= j} C(i, j) r_i d^(i - j); d is at most pi/4.
    q = [r[..., j].copy() for j in range(k + 1)]
    for start in range(k):
        for j in range(k - 1, start - 1, -1):
            q[j] = q[j] + d * q[j + 1]
    return q, d


def lemma_coefficients(q, sigma) -> tuple[np.ndarray, list[np.ndarray]]:
    """A and b_0 .. b_{k-1} of the paper's Lemma 2.1 for a polynomial q_0 .. q_k (k >= 2) in y = x - mu,
    i.e. the lemma's recurrence with its mean at 0, where every term keeps its sign's meaning."""
    k = len(q) - 1
    if k < 2:
        raise ValueError(f"Lemma 2.1 needs a polynomial of degree >= 2, got degree {k}")
    variance = np.asarray(sigma, float) ** 2
    b: list = [None] * k
    b[k - 1] = q[k] + 0.0 * variance
    b[k - 2] = q[k - 1] + 0.0 * variance
    for j in range(k - 3, -1, -1):
        b[j] = q[j + 1] + (j + 2) * variance * b[j + 2]
    return q[0] + variance * b[1], b


def erf_difference(z_low, z_high):
    """erf(z_high) - erf(z_low) without cancellation: through erfc when both lie in one tail."""
    z_low, z_high = np.broadcast_arrays(np.asarray(z_low, float), np.asarray(z_high, float))
    plain = erf(z_high) - erf(z_low)
    upper = erfc(z_low) - erfc(z_high)  # both >= 0
    lower = erfc(-z_high) - erfc(-z_low)  # both <= 0
    return np.where(z_low >= 0, upper, np.where(z_high <= 0, lower, plain))


def gaussian_q_integral(mu, sigma, low=THETA_LOW, high=THETA_HIGH):
    """The integral of Q(x) g(x; mu, sigma) over [low, high], by Lemma 2.1's antiderivative

    A/2 erf((x - mu) / (sqrt(2) sigma)) - sigma^2 B(x) g(x; mu, sigma),

    with Q re-expanded about mu first (the lemma holds for any polynomial; in
    powers of x - mu its recurrence has no mu terms to cancel).
    """
    mu, sigma = np.broadcast_arrays(np.asarray(mu, float), np.asarray(sigma, float))
    q, _ = _shift_to_mu(mu)
    a, b = lemma_coefficients(q, sigma)
    y_low, y_high = low - mu, high - mu
    scale = math.sqrt(2.0) * sigma
    erf_part = 0.5 * a * erf_difference(y_low / scale, y_high / scale)

    def b_times_g(y):
        polynomial = b[-1]
        for coefficient in reversed(b[:-1]):
            polynomial = polynomial * y + coefficient
        return polynomial * gaussian(y, 0.0, sigma)

    return erf_part - sigma**2 * (b_times_g(y_high) - b_times_g(y_low))


def gaussian_normalization(mu, sigma):
    """G(mu, sigma): the paper's normalisation of the Gaussian in theta (radians, arrays broadcast)."""
    return gaussian_q_integral(mu, sigma)


def normalized_gaussian(theta, mu, sigma):
    """g_bar(theta; mu, sigma) = g / G: its cos^2-weighted integral over [-pi/2, pi/2] is <= 1."""
    return gaussian(theta, mu, sigma) / gaussian_normalization(mu, sigma)


def gaussian_normalization_drjit(mu, sigma):
    """G(mu, sigma) on Dr.Jit arrays (any backend, float32): the same re-centred Lemma 2.1.

    For mu in [-pi/2, pi/2] (the fiber model's -theta_i) the interval's ends lie
    on either side of mu, so erf(z_high) - erf(z_low) adds two magnitudes.
    """
    return normalization_and_mass_drjit(mu, sigma)[0]


def normalization_and_mass_drjit(mu, sigma):
    """(G(mu, sigma), the Gaussian's own mass on [-pi/2, pi/2]) from one pair of erf evaluations:
    the mass normalises the truncated Gaussian the fiber plugin samples theta_o from."""
    import drjit as dr

    quarter = math.pi / 4
    below, above = mu < -quarter, mu > quarter
    centre = dr.select(below, THETA_LOW, dr.select(above, THETA_HIGH, 0.0))
    d = mu - centre
    low_q, mid_q, high_q = Q_ABOUT_CENTRES
    q = [dr.select(below, low_q[j], dr.select(above, high_q[j], mid_q[j])) for j in range(len(mid_q))]
    k = len(q) - 1
    for start in range(k):
        for j in range(k - 1, start - 1, -1):
            q[j] = dr.fma(d, q[j + 1], q[j])
    variance = sigma * sigma
    b = [None] * k
    b[k - 1], b[k - 2] = q[k], q[k - 1]
    for j in range(k - 3, -1, -1):
        b[j] = dr.fma((j + 2) * variance, b[j + 2], q[j + 1])
    a = dr.fma(variance, b[1], q[0])
    y_low, y_high = THETA_LOW - mu, THETA_HIGH - mu
    inv_scale = dr.rcp(math.sqrt(2.0) * sigma)
    mass = 0.5 * (dr.erf(y_high * inv_scale) - dr.erf(y_low * inv_scale))
    erf_part = a * mass

    def b_times_g(y):
        polynomial = b[-1]
        for coefficient in reversed(b[:-1]):
            polynomial = dr.fma(polynomial, y, coefficient)
        return polynomial * gaussian_drjit(y, 0.0, sigma)

    return erf_part - variance * (b_times_g(y_high) - b_times_g(y_low)), mass


def gaussian_drjit(theta, mu, sigma):
    """g(theta; mu, sigma) on Dr.Jit arrays."""
    import drjit as dr

    z = (theta - mu) / sigma
    return dr.exp(-0.5 * z * z) / (sigma * math.sqrt(2.0 * math.pi))


def normalized_gaussian_drjit(theta, mu, sigma):
    """g_bar(theta; mu, sigma) on Dr.Jit arrays."""
    return gaussian_drjit(theta, mu, sigma) / gaussian_normalization_drjit(mu, sigma)
