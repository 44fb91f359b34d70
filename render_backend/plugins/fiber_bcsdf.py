"""The Fiber/BCSDF model as a Mitsuba 3 BSDF for curve fibers: an R lobe and a TT lobe, no TRT.

In the local frame the fiber axis is +y and the surface normal +z (Mitsuba's
curve convention, as its `hair` plugin uses): theta = asin(w.y) is the
longitudinal angle, phi = atan2(w.z, w.x) the azimuth. Mitsuba's `si.wi` (toward
the camera) is the incident direction of Khungurn et al. 2015 (supplementary
material), `wo` (toward the light) its outgoing one. With delta_phi = phi_o - phi_i,

    S = C_R g_bar(theta_o; -theta_i, beta_R) N_R(delta_phi)
      + (1 - C_R) C_TT g_bar(theta_o; -theta_i, beta_TT) N_TT(delta_phi),

and `eval` returns S cos(theta_o), the throughput a path tracer integrates.

- g_bar is the normalised Gaussian of Khungurn et al. 2015 (supplementary
  material), Section 2: the integral of g_bar cos^2 over theta_o is <= 1, and
  N integrates to 1 over the circle.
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

The lobes are `fiber_lobes.FiberLobes`, shared with the Volume/BCSDF phase function.
"""

from __future__ import annotations

from render_backend.plugins.fiber_lobes import FiberLobes
from render_backend.plugins.registration import Plugin, dr, mi


class FiberBCSDF(FiberLobes):
    """R + TT fiber scattering (see the module docstring); parameters as the manifest names them."""

    def _init(self, props):
        self._read_parameters(props, PLUGIN.name)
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


PLUGIN = Plugin(name="fiber_bcsdf", kind="bsdf", methods=FiberBCSDF)
