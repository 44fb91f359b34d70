"""The Fiber/BCSDF model as a Mitsuba 3 BSDF for curve fibers: an R lobe and a TT lobe, no TRT.

In the local frame the fiber axis is +y and the surface normal +z (Mitsuba's
curve convention, as its `hair` plugin uses): theta = asin(w.y) is the
longitudinal angle, phi = atan2(w.z, w.x) the azimuth. Mitsuba's `si.wi` (toward
the camera) is the seed's incident direction, `wo` (toward the light) its
outgoing one. With delta_phi = phi_o - phi_i,

    S = C_R g_bar(theta_o; -theta_i, beta_R) N_R(delta_phi)
      + (1 - C_R) C_TT g_bar(theta_o; -theta_i, beta_TT) N_TT(delta_phi),

and `eval` returns S cos(theta_o), the throughput a path tracer integrates.

- g_bar is the seed's normalised Gaussian (Section 2): the integral of
  g_bar cos^2 over theta_o is <= 1, and N integrates to 1 over the circle.
- N_R(dphi) = cos(dphi / 2) / 4: a smooth cylinder's specular reflection
  averaged over the fiber's width. Averaged rather than per hit offset because
  fabric fibers (~10 um) are far below a pixel: the far-field distribution is
  what a pixel sees, it is exactly samplable, and the volume models (which have
  no offset at all) use the very same function. Uniform would lose the forward
  /backward asymmetry that distinguishes R from TT.
- N_TT is a Gaussian of width gamma_TT about the forward direction (dphi = pi),
  truncated to the circle and normalised there.
- TT carries (1 - C_R): C_TT is the share of the light that R did not reflect
  which is transmitted. The albedo is then <= C_R + (1 - C_R) C_TT <= 1 over the
  whole domain; two independent C's would allow up to 2.
"""

from __future__ import annotations

import math

from configuration import FIBER_PARAMETER_DOMAIN
from render_backend.plugins.normalized_gaussian import gaussian_drjit, normalization_and_mass_drjit

PLUGIN_NAME = "fiber_bcsdf"
_HALF_PI = math.pi / 2
_SQRT2 = math.sqrt(2.0)

_registered: set[str] = set()
_mixins: dict = {}


def _luminance(c):
    return 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]


def fiber_lobes(mi):
    """The R + TT lobes for the variant now set, as a class of methods: parameter reading, value, pdf
    and sampling in the fiber's local frame (axis +y). The BSDF here and the Volume/BCSDF phase
    function share them (`with_fiber_lobes`)."""
    variant = mi.variant()
    if variant in _mixins:
        return _mixins[variant]
    import drjit as dr

    class FiberLobes:
        def _read_parameters(self, props, plugin: str):
            defaults = {"c_r": 0.1, "beta_r_deg": 5.0, "c_tt": 0.5, "beta_tt_deg": 20.0, "gamma_tt_deg": 20.0}
            values = {}
            for name, (low, high, is_rgb) in FIBER_PARAMETER_DOMAIN.items():
                value = props.get(name, defaults[name])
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

        def _angles(self, w):
            sin_theta = dr.clip(w.y, -1.0, 1.0)
            return dr.asin(sin_theta), dr.safe_sqrt(1.0 - sin_theta * sin_theta), dr.atan2(w.z, w.x)

        def _widths(self):
            to_rad = math.pi / 180.0
            return self.beta_r_deg * to_rad, self.beta_tt_deg * to_rad, self.gamma_tt_deg * to_rad

        def _lobe_weights(self):
            return self.c_r, (1.0 - self.c_r) * self.c_tt

        @staticmethod
        def _wrap(angle):
            """An angle mapped to [-pi, pi]."""
            return angle - 2.0 * math.pi * dr.round(angle / (2.0 * math.pi))

        def _azimuthal(self, delta_phi, gamma_tt):
            n_r = 0.25 * dr.maximum(dr.cos(0.5 * self._wrap(delta_phi)), 0.0)  # cos(pi/2) rounds below 0
            deviation = self._wrap(delta_phi - math.pi)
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
            density_r = g_r * n_r / dr.maximum(mass_r, 1e-30)
            density_tt = g_tt * n_tt / dr.maximum(mass_tt, 1e-30)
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
            truncated Gaussian's inverse CDF, phi by the lobe's exact inverse CDF."""
            theta_i, _, phi_i = self._angles(wi)
            beta_r, beta_tt, gamma_tt = self._widths()
            terms = self._lobe_terms(theta_i)
            choose_r = sample1 < self._lobe_probability()
            beta = dr.select(choose_r, beta_r, beta_tt)
            mass = dr.select(choose_r, terms[0][1], terms[1][1])
            theta_o = self._sample_theta(sample2.x, -theta_i, beta, mass)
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

    _mixins[variant] = FiberLobes
    return FiberLobes


def with_fiber_lobes(mi, cls):
    """`cls` (a Mitsuba plugin class) given the lobes' methods. nanobind types take one base class
    only, so the methods are copied onto the plugin class instead of inherited."""
    for name, member in vars(fiber_lobes(mi)).items():
        if not name.startswith("__"):
            setattr(cls, name, member)
    return cls


def register(mi) -> str:
    """Register the plugin with Mitsuba for the variant now set (once per variant); returns its name."""
    variant = mi.variant()
    if variant in _registered:
        return PLUGIN_NAME
    import drjit as dr

    class FiberBCSDF(mi.BSDF):
        """R + TT fiber scattering (see the module docstring); parameters as the manifest names them."""

        def __init__(self, props):
            super().__init__(props)
            self._read_parameters(props, PLUGIN_NAME)
            glossy = (
                mi.BSDFFlags.GlossyReflection
                | mi.BSDFFlags.GlossyTransmission
                | mi.BSDFFlags.FrontSide
                | mi.BSDFFlags.NonSymmetric
                | mi.BSDFFlags.Anisotropic
            )
            # A ray inside the fiber's tube (the TT path) passes its back side untouched, as `hair` does.
            passthrough = mi.BSDFFlags.Null | mi.BSDFFlags.BackSide
            self.m_components = [glossy, passthrough]
            self.m_flags = glossy | passthrough

        # -- the Mitsuba interface -----------------------------------------------------

        def sample(self, ctx, si, sample1, sample2, active=True):
            front = active & (si.wi.z >= 0)
            wo, value, pdf = self._sample_local(si.wi, sample1, sample2)

            bs = dr.zeros(mi.BSDFSample3f)
            bs.wo = dr.select(front, wo, -si.wi)
            bs.pdf = dr.select(front, pdf, 1.0)
            bs.eta = 1.0
            bs.sampled_type = dr.select(front, mi.UInt32(+mi.BSDFFlags.Glossy), mi.UInt32(+mi.BSDFFlags.Null))
            bs.sampled_component = dr.select(front, mi.UInt32(0), mi.UInt32(1))
            weight = dr.select(front & (pdf > 0), value / dr.maximum(pdf, 1e-30), dr.select(front, 0.0, 1.0))
            return bs, mi.Color3f(weight) & active

        def eval(self, ctx, si, wo, active=True):
            value, _ = self._lobes(si.wi, wo)
            return mi.Color3f(value) & (active & (si.wi.z >= 0))

        def pdf(self, ctx, si, wo, active=True):
            _, pdf = self._lobes(si.wi, wo)
            return dr.select(active & (si.wi.z >= 0), pdf, 0.0)

        def eval_pdf(self, ctx, si, wo, active=True):
            value, pdf = self._lobes(si.wi, wo)
            front = active & (si.wi.z >= 0)
            return mi.Color3f(value) & front, dr.select(front, pdf, 0.0)

        def to_string(self):
            return (
                f"FiberBCSDF[c_r={self.c_r}, beta_r_deg={self.beta_r_deg}, c_tt={self.c_tt}, "
                f"beta_tt_deg={self.beta_tt_deg}, gamma_tt_deg={self.gamma_tt_deg}]"
            )

    with_fiber_lobes(mi, FiberBCSDF)
    mi.register_bsdf(PLUGIN_NAME, lambda props: FiberBCSDF(props))
    _registered.add(variant)
    return PLUGIN_NAME
