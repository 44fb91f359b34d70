"""The fiber-like SGGX specular microflake phase function (Heitz et al. 2015) as a Mitsuba plugin, `fiber_sggx`.

Why not Mitsuba's built-in `sggx`: in Mitsuba 3.9.1 its `sample` does not
draw the distribution its `eval_pdf` describes once the incident direction is
oblique to the medium frame (a chi-square test rejects it by a statistic of
2e7 for any anisotropic S; the frame rotation inside `sggx_sample` is the
suspect, as mitsuba3 issue #1728 reports). The phase function claims perfect
importance sampling, so renders through it would be biased. This plugin
implements the same distribution, checked by chi-square.

Per voxel: S = I + (sigma^2 - 1) t t^T for the fiber direction t read from an
`orientation` grid (nearest filtering; a zero vector gives S = I, isotropic).

- D(w_m) = 1 / (pi sqrt(det S) (w_m^T S^-1 w_m)^2), the flake normal density;
- sigma(w) = sqrt(w^T S w), the projected area (the medium's extinction is
  sigma_t * sigma(w): the `Microflake` flag makes Mitsuba's volpath apply it);
- p(w_i, w_o) = D(w_h) / (4 sigma(w_i)), w_h = normalise(w_i + w_o): specular
  flakes; sampled exactly through the visible normals (Heitz et al.'s
  algorithm 3), so sample() returns weight 1 and pdf = p.
"""

from __future__ import annotations

import math

from render_backend.plugins.registration import Plugin, dr, mi

# -- S as six coefficients (xx, yy, zz, xy, xz, yz), per lane ----------------------------------


def matrix(t, sigma):
    """S's six coefficients for unit (or zero) direction t."""
    has = dr.squared_norm(t) > 0.25
    k = dr.select(has, sigma * sigma - 1.0, 0.0)
    return (1 + k * t.x * t.x, 1 + k * t.y * t.y, 1 + k * t.z * t.z, k * t.x * t.y, k * t.x * t.z, k * t.y * t.z)


def quadratic(s, w):
    """w^T S w."""
    xx, yy, zz, xy, xz, yz = s
    return (xx * w.x * w.x + yy * w.y * w.y + zz * w.z * w.z
            + 2 * (xy * w.x * w.y + xz * w.x * w.z + yz * w.y * w.z))  # fmt: skip


def bilinear(s, a, b):
    """a^T S b."""
    xx, yy, zz, xy, xz, yz = s
    return (xx * a.x * b.x + yy * a.y * b.y + zz * a.z * b.z + xy * (a.x * b.y + a.y * b.x)
            + xz * (a.x * b.z + a.z * b.x) + yz * (a.y * b.z + a.z * b.y))  # fmt: skip


def ndf(s, wm):
    """D(w_m), the flake normal density."""
    xx, yy, zz, xy, xz, yz = s
    det = xx * yy * zz - xx * yz * yz - yy * xz * xz - zz * xy * xy + 2 * xy * xz * yz
    # w^T S^-1 w = w^T adj(S) w / det(S)
    adjugate = (yy * zz - yz * yz, xx * zz - xz * xz, xx * yy - xy * xy,
                xz * yz - xy * zz, xy * yz - xz * yy, xy * xz - xx * yz)  # fmt: skip
    inverse = quadratic(adjugate, wm) / det
    return dr.select(det > 0, 1.0 / (math.pi * dr.sqrt(det) * inverse * inverse), 0.0)


def projected(s, w):
    """sigma(w), the projected area."""
    return dr.sqrt(dr.maximum(quadratic(s, w), 0.0))


def visible_normal(s, wi, sample2):
    """A flake normal drawn from the normals visible from wi (Heitz et al. 2015, algorithm 3)."""
    frame = mi.Frame3f(wi)
    wk, wj = frame.s, frame.t
    s_kk, s_jj, s_ii = quadratic(s, wk), quadratic(s, wj), quadratic(s, wi)
    s_kj, s_ki, s_ji = bilinear(s, wk, wj), bilinear(s, wk, wi), bilinear(s, wj, wi)
    det = (s_kk * s_jj * s_ii - s_kj * s_kj * s_ii - s_ki * s_ki * s_jj - s_ji * s_ji * s_kk
           + 2 * s_kj * s_ki * s_ji)  # fmt: skip
    sqrt_det = dr.sqrt(dr.maximum(det, 1e-30))
    inv_sqrt_sii = dr.rsqrt(dr.maximum(s_ii, 1e-30))
    tmp = dr.sqrt(dr.maximum(s_jj * s_ii - s_ji * s_ji, 1e-30))
    mk = mi.Vector3f(sqrt_det / tmp, 0.0, 0.0)
    mj = mi.Vector3f(-inv_sqrt_sii * (s_ki * s_ji - s_kj * s_ii) / tmp, inv_sqrt_sii * tmp, 0.0)
    mi_ = mi.Vector3f(inv_sqrt_sii * s_ki, inv_sqrt_sii * s_ji, inv_sqrt_sii * s_ii)
    r = dr.sqrt(sample2.x)
    sin_phi, cos_phi = dr.sincos(2.0 * math.pi * sample2.y)
    u, v = r * cos_phi, r * sin_phi
    w = dr.safe_sqrt(1.0 - u * u - v * v)
    local = dr.normalize(u * mk + v * mj + w * mi_)
    return local.x * wk + local.y * wj + local.z * wi


# -- the plugin --------------------------------------------------------------------------------


class FiberSGGX:
    """The SGGX specular microflake phase function per voxel (see the module docstring)."""

    def _init(self, props):
        self.orientation = props.get("orientation")
        self.sigma = float(props.get("sigma", 0.1))
        if not 0.0 < self.sigma <= 1.0:
            raise ValueError(f"{PLUGIN.name}: sigma = {self.sigma} must lie in (0, 1]")
        self.sigma = dr.opaque(mi.Float, self.sigma)  # a value, not a literal: a microflake fit differentiates it
        self.m_flags = mi.PhaseFunctionFlags.Anisotropic | mi.PhaseFunctionFlags.Microflake
        self.m_components = [self.m_flags]

    def _s(self, mei, active):
        value = self.orientation.eval_3(mei, active)
        return matrix(mi.Vector3f(value[0], value[1], value[2]), self.sigma)

    @staticmethod
    def _value(s, wi, wo):
        wh = wi + wo
        length = dr.norm(wh)
        wh = wh / dr.maximum(length, 1e-12)
        area = projected(s, wi)
        value = ndf(s, wh) / (4.0 * dr.maximum(area, 1e-12))
        return dr.select((length > 1e-6) & (area > 0), value, 0.0)

    # -- the Mitsuba interface -----------------------------------------------------

    def sample(self, ctx, mei, sample1, sample2, active=True):
        s = self._s(mei, active)
        wi = mei.wi
        wm = visible_normal(s, wi, sample2)
        wo = 2.0 * dr.dot(wi, wm) * wm - wi
        pdf = self._value(s, wi, wo)
        ok = active & (pdf > 0)
        return dr.select(ok, wo, mi.Vector3f(0.0, 0.0, 1.0)), dr.select(ok, 1.0, 0.0), dr.select(ok, pdf, 0.0)

    def eval_pdf(self, ctx, mei, wo, active=True):
        value = dr.select(active, self._value(self._s(mei, active), mei.wi, wo), 0.0)
        return value, value

    def projected_area(self, mei, active=True):
        return projected(self._s(mei, active), mei.wi)

    def max_projected_area(self):
        return 1.0  # S's largest eigenvalue is 1 (sigma <= 1)

    def traverse(self, callback):
        callback.put("orientation", self.orientation, mi.ParamFlags.NonDifferentiable)
        callback.put("sigma", self.sigma, mi.ParamFlags.Differentiable)

    def parameters_changed(self, keys):
        dr.make_opaque(self.sigma)

    def to_string(self):
        return f"FiberSGGX[sigma={self.sigma}]"


PLUGIN = Plugin(name="fiber_sggx", kind="phase", methods=FiberSGGX)
