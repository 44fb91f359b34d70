"""The fiber model's R + TT lobes, shared by the fiber BSDF (`fiber_bcsdf`) and the Volume/BCSDF phase function
(`bcsdf_phase`): parameter reading, value, pdf and sampling in the fiber's local frame (axis +y).

The model itself (the lobes' formulas and why) is in `render_backend.plugins.fiber_bcsdf`'s docstring. The
plugins' method classes derive from `FiberLobes`; `registration.mitsuba_class` copies these methods onto each
plugin's Mitsuba class with the plugin's own.
"""

from __future__ import annotations

import math

from configuration import FIBER_PARAMETER_DOMAIN
from configuration.vocabulary import REC709_LUMINANCE
from render_backend.plugins.normalized_gaussian import Q_COEFFICIENTS, gaussian_drjit, normalization_and_mass_drjit
from render_backend.plugins.registration import dr, mi

_HALF_PI = math.pi / 2
_SQRT2 = math.sqrt(2.0)

# A parameter's value when the scene dict leaves it out; FIBER_PARAMETER_DOMAIN gives its domain.
DEFAULTS = {"c_r": 0.1, "beta_r_deg": 5.0, "c_tt": 0.5, "beta_tt_deg": 20.0, "gamma_tt_deg": 20.0}


def _luminance(c):
    red, green, blue = REC709_LUMINANCE
    return red * c[0] + green * c[1] + blue * c[2]


def _acceptance(theta):
    """Q(theta) / Q(0) in [0, 1]: the chance that a theta drawn from the lobe's Gaussian is kept on the first
    try. Q (the normalisation's polynomial, >= cos^2) is even and largest at 0."""
    t2 = theta * theta
    even = Q_COEFFICIENTS[::2]
    q = even[-1]
    for coefficient in reversed(even[:-1]):
        q = dr.fma(q, t2, coefficient)
    return dr.clip(q / Q_COEFFICIENTS[0], 0.0, 1.0)


def _theta_density(acceptance, gaussian, norm, mass):
    """The density in theta that `_sample_local` draws from, for one lobe: the truncated Gaussian g / mass
    reshaped by two tries, times a(theta) + 1 - A, where a = `acceptance` is the first try's chance of being
    kept at this theta and A = G / (mass Q(0)) its mean (G integrates g Q: `normalization_and_mass`)."""
    mean_acceptance = dr.clip(norm / dr.maximum(mass * Q_COEFFICIENTS[0], 1e-30), 0.0, 1.0)
    return gaussian / dr.maximum(mass, 1e-30) * (acceptance + 1.0 - mean_acceptance)


def _wrap(angle):
    """An angle mapped to [-pi, pi]."""
    return angle - 2.0 * math.pi * dr.round(angle / (2.0 * math.pi))


class FiberLobes:
    """The R + TT lobes' methods. Parameters (as the manifest names them, all differentiable and opaque):
    c_r, beta_r_deg, c_tt, beta_tt_deg, gamma_tt_deg."""

    def _read_parameters(self, props, plugin: str):
        values = {}
        for name, (low, high, is_rgb) in FIBER_PARAMETER_DOMAIN.items():
            value = props.get(name, DEFAULTS[name])
            channels = [float(value)] if isinstance(value, float | int) else [float(v) for v in value]
            if not all(low <= v <= high for v in channels):
                raise ValueError(f"{plugin}: {name} = {channels} is outside its domain [{low}, {high}]")
            values[name] = (
                mi.Color3f(channels if len(channels) == 3 else channels[0]) if is_rgb else mi.Float(channels[0])
            )
        self.c_r, self.c_tt = values["c_r"], values["c_tt"]
        self.beta_r_deg, self.beta_tt_deg = values["beta_r_deg"], values["beta_tt_deg"]
        self.gamma_tt_deg = values["gamma_tt_deg"]
        self._make_opaque()

    # -- the model ------------------------------------------------------------

    @staticmethod
    def _angles(w):
        sin_theta = dr.clip(w.y, -1.0, 1.0)
        return dr.asin(sin_theta), dr.safe_sqrt(1.0 - sin_theta * sin_theta), dr.atan2(w.z, w.x)

    def _widths(self):
        to_rad = math.pi / 180.0
        return self.beta_r_deg * to_rad, self.beta_tt_deg * to_rad, self.gamma_tt_deg * to_rad

    def _lobe_weights(self):
        return self.c_r, (1.0 - self.c_r) * self.c_tt

    @staticmethod
    def _azimuthal(delta_phi, gamma_tt):
        n_r = 0.25 * dr.maximum(dr.cos(0.5 * _wrap(delta_phi)), 0.0)  # cos(pi/2) rounds below 0
        deviation = _wrap(delta_phi - math.pi)
        n_tt = gaussian_drjit(deviation, 0.0, gamma_tt) / dr.erf(math.pi / (_SQRT2 * gamma_tt))
        return n_r, n_tt

    def _lobe_terms(self, theta_i):
        """Per lobe, what depends on theta_i only: (G, truncated mass) for R and for TT."""
        beta_r, beta_tt, _ = self._widths()
        return normalization_and_mass_drjit(-theta_i, beta_r), normalization_and_mass_drjit(-theta_i, beta_tt)

    def _lobes(self, wi, wo, terms=None):
        """(value, pdf) of both lobes together, in solid angle of wo. Each lobe's Gaussian, G and
        truncated mass are computed once and serve both the value and the pdf."""
        theta_i, _, phi_i = self._angles(wi)
        theta_o, cos_theta_o, phi_o = self._angles(wo)
        beta_r, beta_tt, gamma_tt = self._widths()
        (norm_r, mass_r), (norm_tt, mass_tt) = terms if terms is not None else self._lobe_terms(theta_i)
        n_r, n_tt = self._azimuthal(phi_o - phi_i, gamma_tt)
        g_r = gaussian_drjit(theta_o, -theta_i, beta_r)
        g_tt = gaussian_drjit(theta_o, -theta_i, beta_tt)
        weight_r, weight_tt = self._lobe_weights()
        value = (weight_r * (g_r * n_r / norm_r) + weight_tt * (g_tt * n_tt / norm_tt)) * cos_theta_o
        p_r = self._lobe_probability()
        acceptance = _acceptance(theta_o)
        density_r = _theta_density(acceptance, g_r, norm_r, mass_r) * n_r
        density_tt = _theta_density(acceptance, g_tt, norm_tt, mass_tt) * n_tt
        pdf = (p_r * density_r + (1.0 - p_r) * density_tt) / dr.maximum(cos_theta_o, 1e-7)
        # A degenerate curve frame (a zero-length segment) gives no direction: contribute nothing.
        valid = dr.all(dr.isfinite(value)) & dr.isfinite(pdf)
        return dr.select(valid, value, 0.0), dr.select(valid, pdf, 0.0)

    def _lobe_probability(self):
        weight_r, weight_tt = self._lobe_weights()
        lum_r, lum_tt = _luminance(weight_r), _luminance(weight_tt)
        return dr.select(lum_r + lum_tt > 0, lum_r / (lum_r + lum_tt), 0.5)

    @staticmethod
    def _sample_theta(u, mu, sigma, mass):
        """Invert the truncated Gaussian's CDF: erf(z_low) + 2 u mass, back through erfinv."""
        low = dr.erf((-_HALF_PI - mu) / (_SQRT2 * sigma))
        theta = mu + _SQRT2 * sigma * dr.erfinv(dr.clip(dr.fma(2.0 * u, mass, low), -1.0 + 1e-7, 1.0 - 1e-7))
        return dr.clip(theta, -_HALF_PI, _HALF_PI)

    def _sample_local(self, wi, sample1, sample2):
        """(wo, value, pdf) in the fiber's local frame (axis +y): the lobe by its luminance, theta by the
        truncated Gaussian's inverse CDF in up to two tries, phi by the lobe's exact inverse CDF.

        The value goes as g cos^2 in theta, the Gaussian alone as g, and near grazing incidence the value's
        mass moves from the Gaussian's centre toward theta = 0: drawn from g alone, the sample weights' second
        moment over their mean squared was 1.14-1.28 (`benchmarks/bcsdf_sample_weights.py`), which a long path
        multiplies (over 20 bounces, x134 at the demo's cotton fit). So the first theta is kept with
        probability a(theta) = Q(theta) / Q(0) (Q >= cos^2, the normalisation's polynomial), else a second one
        is drawn and kept: density g~ (a + 1 - A), A the mean of a, in closed form from G and the mass
        (`_theta_density`); the moment is then 1.08. The lobe choice's uniform, rescaled, decides; when it
        rejects, its rescaled remainder (uniform, and independent of the first theta) draws the second."""
        theta_i, _, phi_i = self._angles(wi)
        beta_r, beta_tt, gamma_tt = self._widths()
        terms = self._lobe_terms(theta_i)
        p_r = self._lobe_probability()
        choose_r = sample1 < p_r
        decide = dr.select(choose_r, sample1 / dr.maximum(p_r, 1e-30),
                           (sample1 - p_r) / dr.maximum(1.0 - p_r, 1e-30))  # fmt: skip
        decide = dr.clip(decide, 0.0, 1.0 - 1e-7)
        beta = dr.select(choose_r, beta_r, beta_tt)
        mass = dr.select(choose_r, terms[0][1], terms[1][1])
        first = self._sample_theta(sample2.x, -theta_i, beta, mass)
        keep = _acceptance(first)
        again = dr.clip((decide - keep) / dr.maximum(1.0 - keep, 1e-30), 0.0, 1.0 - 1e-7)
        theta_o = dr.select(decide < keep, first, self._sample_theta(again, -theta_i, beta, mass))
        delta_r = 2.0 * dr.asin(dr.clip(2.0 * sample2.y - 1.0, -1.0, 1.0))
        spread = dr.erf(math.pi / (_SQRT2 * gamma_tt))
        delta_tt = math.pi + _SQRT2 * gamma_tt * dr.erfinv(
            dr.clip((2.0 * sample2.y - 1.0) * spread, -1.0 + 1e-7, 1.0 - 1e-7)
        )
        phi_o = phi_i + dr.select(choose_r, delta_r, delta_tt)
        sin_t, cos_t = dr.sincos(theta_o)
        sin_p, cos_p = dr.sincos(phi_o)
        wo = mi.Vector3f(cos_t * cos_p, sin_t, cos_t * sin_p)
        value, pdf = self._lobes(wi, wo, terms)
        return wo, value, pdf

    # -- parameters, as Mitsuba sees them -------------------------------------

    def traverse(self, callback):
        differentiable = mi.ParamFlags.Differentiable
        callback.put("c_r", self.c_r, differentiable)
        callback.put("beta_r_deg", self.beta_r_deg, differentiable)
        callback.put("c_tt", self.c_tt, differentiable)
        callback.put("beta_tt_deg", self.beta_tt_deg, differentiable)
        callback.put("gamma_tt_deg", self.gamma_tt_deg, differentiable)

    def _make_opaque(self):
        # Parameters live in memory, not as literals in the kernel: a new value (another material,
        # a fit's next step) then reuses the compiled kernel instead of compiling a new one.
        dr.make_opaque(self.c_r, self.beta_r_deg, self.c_tt, self.beta_tt_deg, self.gamma_tt_deg)

    def parameters_changed(self, keys):
        self._make_opaque()
