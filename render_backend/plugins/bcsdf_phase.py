"""The Volume/BCSDF phase function: the fiber model's R + TT lobes as a phase function, `fiber_bcsdf_phase`.

Per voxel, with t the fiber direction read from an `orientation` grid (nearest
filtering: trilinear interpolation would cancel t against -t), the phase
function is the fiber BCSDF times cos(theta_o) in the fiber's frame (axis t;
the BCSDF's azimuthal lobes are already averaged over the fiber offset h, and
rotation-invariant about the axis, so any frame with y = t serves). It is
*not* normalised: its integral over the sphere, A(w_i) <= 1, is the
normalisation that the phase function of Khungurn et al. 2015 (supplementary
material) divides out, i.e. the medium's single-scattering albedo. Mitsuba's
media take an albedo per position, not per direction, so the medium's albedo
is 1 and A(w_i) stays in the phase function: eval returns the BCSDF
cos(theta_o), sample its ratio to the pdf. The same lobes and sampling as the
fiber BSDF (`fiber_lobes.FiberLobes`).

Extinction: sigma_t (normal incidence) times the projected area
sqrt(1 - (w.t)^2) <= 1, through the `Microflake` flag. A voxel without a
direction (empty, or a scan's zero vector) scatters isotropically with albedo
C_R + (1 - C_R) C_TT: the documented fallback.
"""

from __future__ import annotations

import math

from render_backend.plugins.fiber_lobes import FiberLobes
from render_backend.plugins.registration import Plugin, dr, mi


class FiberBCSDFPhase(FiberLobes):
    """The fiber lobes in each voxel's fiber frame (see the module docstring). The lobes' traverse() exposes
    the fiber parameters; the orientation grid is geometry, not fitted."""

    def _init(self, props):
        self.orientation = props.get("orientation")
        self._read_parameters(props, PLUGIN.name)
        self.m_flags = mi.PhaseFunctionFlags.Anisotropic | mi.PhaseFunctionFlags.Microflake
        self.m_components = [self.m_flags]

    def _frame(self, mei, active):
        value = self.orientation.eval_3(mei, active)
        t = mi.Vector3f(value[0], value[1], value[2])
        has = dr.squared_norm(t) > 0.25
        t = dr.normalize(dr.select(has, t, mi.Vector3f(0.0, 1.0, 0.0)))
        return mi.Frame3f(t), t, has

    @staticmethod
    def _to_local(frame, t, w):
        return mi.Vector3f(dr.dot(w, frame.s), dr.dot(w, t), dr.dot(w, frame.t))

    @staticmethod
    def _to_world(frame, t, w):
        return w.x * frame.s + w.y * t + w.z * frame.t

    def _isotropic_albedo(self):
        return self.c_r + (1.0 - self.c_r) * self.c_tt

    # -- the Mitsuba interface -----------------------------------------------------

    def sample(self, ctx, mei, sample1, sample2, active=True):
        frame, t, has = self._frame(mei, active)
        wi = self._to_local(frame, t, mei.wi)
        wo_local, value, pdf = self._sample_local(wi, sample1, sample2)
        wo = self._to_world(frame, t, wo_local)
        iso_wo = mi.warp.square_to_uniform_sphere(sample2)
        iso_pdf = 1.0 / (4.0 * math.pi)
        weight = dr.select(pdf > 0, mi.Color3f(value) / dr.maximum(pdf, 1e-30), 0.0)
        wo = dr.select(has, wo, iso_wo)
        pdf = dr.select(has, pdf, iso_pdf)
        weight = dr.select(has, weight, mi.Color3f(self._isotropic_albedo()))
        return wo, weight & active, dr.select(active, pdf, 0.0)

    def eval_pdf(self, ctx, mei, wo, active=True):
        frame, t, has = self._frame(mei, active)
        value, pdf = self._lobes(self._to_local(frame, t, mei.wi), self._to_local(frame, t, wo))
        iso = 1.0 / (4.0 * math.pi)
        value = dr.select(has, mi.Color3f(value), mi.Color3f(self._isotropic_albedo()) * iso)
        pdf = dr.select(has, pdf, iso)
        return value & active, dr.select(active, pdf, 0.0)

    def projected_area(self, mei, active=True):
        _, t, has = self._frame(mei, active)
        cos = dr.dot(mei.wi, t)
        return dr.select(has, dr.safe_sqrt(1.0 - cos * cos), 1.0)

    def max_projected_area(self):
        return 1.0

    def to_string(self):
        return f"FiberBCSDFPhase[c_r={self.c_r}, c_tt={self.c_tt}]"


PLUGIN = Plugin(name="fiber_bcsdf_phase", kind="phase", methods=FiberBCSDFPhase)
