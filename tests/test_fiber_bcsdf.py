"""The fiber BCSDF tested as Mitsuba tests its plugins: chi-square, white furnace, eval/pdf, the domain's corners."""

import itertools
import math

import numpy as np
import pytest
from scipy.integrate import quad

from configuration import FIBER_PARAMETER_DOMAIN, fiber_domain_corner
from render_backend.plugins.normalized_gaussian import normalized_gaussian


@pytest.fixture(scope="module")
def mi():
    from render_backend.mitsuba_setup import load_mitsuba
    from render_backend.plugins import fiber_bcsdf
    from render_backend.plugins.registration import register_plugin

    mitsuba = load_mitsuba()
    register_plugin(mitsuba, fiber_bcsdf.PLUGIN)
    return mitsuba


def local_direction(theta_deg: float, phi_deg: float = 30.0) -> list[float]:
    """A direction in the fiber frame: theta from the normal plane toward the axis (+y), phi about it."""
    theta, phi = math.radians(theta_deg), math.radians(phi_deg)
    return [math.cos(theta) * math.cos(phi), math.sin(theta), math.cos(theta) * math.sin(phi)]


def plugin(mi, **params):
    return mi.load_dict({"type": "fiber_bcsdf", **params})


def interaction(mi, wi, n):
    import drjit as dr

    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(wi)
    return si


CHI2_CASES = [
    ({"c_r": 0.3, "beta_r_deg": 5.0, "c_tt": 0.6, "beta_tt_deg": 20.0, "gamma_tt_deg": 25.0}, 20.0),
    ({"c_r": 0.8, "beta_r_deg": 10.0, "c_tt": 0.2, "beta_tt_deg": 10.0, "gamma_tt_deg": 10.0}, -50.0),
    ({"c_r": 0.05, "beta_r_deg": 3.0, "c_tt": 0.9, "beta_tt_deg": 45.0, "gamma_tt_deg": 45.0}, 0.0),
    ({"c_r": 0.5, "beta_r_deg": 8.0, "c_tt": 0.5, "beta_tt_deg": 30.0, "gamma_tt_deg": 5.0}, 75.0),
    # near grazing, where the two tries reshape the Gaussian most (the value's mass far from its centre)
    ({"c_r": 0.9, "beta_r_deg": 3.0, "c_tt": 0.9, "beta_tt_deg": 45.0, "gamma_tt_deg": 45.0}, 83.0),
]
# At 86 degrees the same narrow R lobe puts 41 % of the samples within 4 degrees of the fiber's axis, where the
# density in solid angle grows as 1 / cos(theta_o): the test's integral of the pdf over each bin needs 64 x 64
# points there (at its default 16 x 16 the expected counts are off and it rejects, p 1e-6, whatever the sampler;
# at 64 x 64, p 0.36).
GRAZING_CASE = ({"c_r": 0.9, "beta_r_deg": 3.0, "c_tt": 0.9, "beta_tt_deg": 45.0, "gamma_tt_deg": 45.0}, 86.0)


@pytest.mark.parametrize(("params", "theta_i_deg", "ires"), [*((*case, 16) for case in CHI2_CASES), (*GRAZING_CASE, 64)])
def test_sampling_matches_pdf_chi_square(mi, params, theta_i_deg, ires):
    from mitsuba.chi2 import BSDFAdapter, ChiSquareTest, SphericalDomain

    sample_func, pdf_func = BSDFAdapter(
        "fiber_bcsdf", {"type": "fiber_bcsdf", **params}, wi=local_direction(theta_i_deg)
    )
    test = ChiSquareTest(
        domain=SphericalDomain(), sample_func=sample_func, pdf_func=pdf_func, sample_dim=3, res=101, ires=ires
    )
    assert test.run(), test.messages


def furnace(mi, bsdf, theta_i_deg: float, n: int = 400_000) -> tuple[np.ndarray, np.ndarray]:
    """The albedo by importance sampling and by uniform sphere sampling (two independent estimates)."""
    ctx = mi.BSDFContext()
    rng = np.random.default_rng(7)
    si = interaction(mi, local_direction(theta_i_deg), n)
    u = rng.random((3, n)).astype(np.float32)
    _, weight = bsdf.sample(ctx, si, mi.Float(u[0]), mi.Point2f(u[1], u[2]))
    wo = mi.warp.square_to_uniform_sphere(mi.Point2f(u[1], u[2]))
    value = bsdf.eval(ctx, si, wo)
    # Dr.Jit colours come back as (3, n) arrays.
    sampled = np.array(weight).mean(axis=1)
    uniform = np.array(value).mean(axis=1) * 4 * math.pi
    return sampled, uniform


def albedo_by_quadrature(params, theta_i_deg: float) -> np.ndarray:
    """C_R E_R + (1 - C_R) C_TT E_TT, E = the integral of g_bar(theta_o; -theta_i, beta) cos^2 theta_o."""
    theta_i = math.radians(theta_i_deg)

    def energy(beta_deg):
        beta = math.radians(beta_deg)
        return quad(
            lambda t: normalized_gaussian(t, -theta_i, beta) * math.cos(t) ** 2,
            -math.pi / 2,
            math.pi / 2,
            points=[-theta_i],
            limit=200,
        )[0]

    c_r, c_tt = np.broadcast_to(params["c_r"], 3), np.broadcast_to(params["c_tt"], 3)
    return c_r * energy(params["beta_r_deg"]) + (1 - c_r) * c_tt * energy(params["beta_tt_deg"])


@pytest.mark.parametrize(
    ("params", "theta_i_deg"),
    [*CHI2_CASES, ({"c_r": 0.999, "beta_r_deg": 1.0, "c_tt": 0.999, "beta_tt_deg": 45.0, "gamma_tt_deg": 1.0}, 89.9)],
)
def test_white_furnace_matches_quadrature_and_never_exceeds_one(mi, params, theta_i_deg):
    sampled, uniform = furnace(mi, plugin(mi, **params), theta_i_deg)
    expected = albedo_by_quadrature(params, theta_i_deg)
    assert np.all(expected <= 1.0)
    np.testing.assert_allclose(sampled, expected, rtol=0.01)
    np.testing.assert_allclose(uniform, expected, rtol=0.03)


def test_albedo_is_at_most_one_over_the_whole_domain(mi):
    # The most energetic corner: both C at their maximum, at every incidence including grazing.
    params = {"c_r": 0.999, "c_tt": 0.999}
    for beta_r, beta_tt, theta_i in itertools.product((1.0, 10.0), (10.0, 45.0), (0.0, 45.0, 89.9, -89.9)):
        albedo = albedo_by_quadrature({**params, "beta_r_deg": beta_r, "beta_tt_deg": beta_tt}, theta_i)
        assert np.all(albedo <= 1.0), (beta_r, beta_tt, theta_i, albedo)
        sampled, _ = furnace(mi, plugin(mi, **params, beta_r_deg=beta_r, beta_tt_deg=beta_tt), theta_i, n=100_000)
        assert np.all(sampled <= 1.0 + 0.01), (beta_r, beta_tt, theta_i, sampled)


def test_eval_pdf_and_sample_agree(mi):
    import drjit as dr

    bsdf = plugin(mi, c_r=[0.2, 0.3, 0.4], beta_r_deg=4.0, c_tt=[0.7, 0.5, 0.3], beta_tt_deg=25.0, gamma_tt_deg=15.0)
    ctx = mi.BSDFContext()
    n = 10_000
    rng = np.random.default_rng(3)
    si = interaction(mi, local_direction(35.0, 70.0), n)
    u = rng.random((3, n)).astype(np.float32)
    bs, weight = bsdf.sample(ctx, si, mi.Float(u[0]), mi.Point2f(u[1], u[2]))
    value, pdf = bsdf.eval_pdf(ctx, si, bs.wo)
    np.testing.assert_allclose(np.array(pdf), np.array(bs.pdf), rtol=1e-4)
    np.testing.assert_allclose(np.array(value), np.array(bsdf.eval(ctx, si, bs.wo)), rtol=1e-6)
    np.testing.assert_allclose(np.array(pdf), np.array(bsdf.pdf(ctx, si, bs.wo)), rtol=1e-6)
    np.testing.assert_allclose(np.array(weight), np.array(value / dr.maximum(pdf, 1e-30)), rtol=1e-4, atol=1e-6)
    assert np.all(np.isfinite(np.array(weight)))


def test_finite_at_every_corner_of_the_domain_and_at_grazing_angles(mi):
    ctx = mi.BSDFContext()
    corners = [(low, high) for low, high, _ in FIBER_PARAMETER_DOMAIN.values()]
    grazing = (-89.95, -89.9, 0.0, 89.9, 89.95)
    wi = [local_direction(t, p) for t in grazing for p in (0.0, 90.0, 180.0)]
    wo = [local_direction(t, p) for t in grazing for p in (0.0, 45.0, 180.0, -135.0)]
    pairs = np.array([(a, b) for a in wi for b in wo])
    rng = np.random.default_rng(11)
    for values in itertools.product(*corners):
        params = dict(zip(FIBER_PARAMETER_DOMAIN, values, strict=True))
        bsdf = plugin(mi, **params)
        si = interaction(mi, pairs[:, 0].T, len(pairs))
        value, pdf = bsdf.eval_pdf(ctx, si, mi.Vector3f(pairs[:, 1].T))
        value, pdf = np.array(value), np.array(pdf)
        assert np.all(np.isfinite(value)) and np.all(value >= 0), params
        assert np.all(np.isfinite(pdf)) and np.all(pdf >= 0), params
        u = rng.random((3, len(pairs))).astype(np.float32)
        bs, weight = bsdf.sample(ctx, si, mi.Float(u[0]), mi.Point2f(u[1], u[2]))
        assert np.all(np.isfinite(np.array(weight))) and np.all(np.isfinite(np.array(bs.wo))), params


def test_no_trt_lobe_and_the_back_side_passes_through(mi):
    ctx = mi.BSDFContext()
    bsdf = plugin(mi)
    si = interaction(mi, [0.0, 0.0, -1.0], 1)  # a ray that entered the tube meets its back side
    bs, weight = bsdf.sample(ctx, si, mi.Float(0.3), mi.Point2f(0.4, 0.6))
    assert np.allclose(np.array(bs.wo).ravel(), [0, 0, 1]) and np.allclose(np.array(weight), 1.0)
    assert mi.has_flag(bs.sampled_type, mi.BSDFFlags.Null)
    assert np.all(np.array(bsdf.eval(ctx, si, mi.Vector3f(0, 0, 1))) == 0)


def test_parameters_are_differentiable(mi):
    import drjit as dr

    bsdf = plugin(mi, c_r=0.3, beta_r_deg=5.0, c_tt=0.6, beta_tt_deg=20.0, gamma_tt_deg=20.0)
    params = mi.traverse(bsdf)
    assert {"c_r", "beta_r_deg", "c_tt", "beta_tt_deg", "gamma_tt_deg"} <= set(params.keys())
    for key in ("beta_r_deg", "beta_tt_deg", "gamma_tt_deg", "c_r", "c_tt"):
        dr.enable_grad(params[key])
    params.update()
    ctx = mi.BSDFContext()
    si = interaction(mi, local_direction(30.0, 0.0), 1)
    value = bsdf.eval(ctx, si, mi.Vector3f(local_direction(-28.0, 170.0)))
    dr.backward(dr.sum(value))
    for key in ("beta_r_deg", "beta_tt_deg", "gamma_tt_deg", "c_r", "c_tt"):
        gradient = np.array(dr.grad(params[key]))
        assert np.all(np.isfinite(gradient)) and np.any(gradient != 0), key


def test_parameters_outside_the_domain_are_refused(mi):
    with pytest.raises(Exception, match=r"beta_tt_deg = \[5.0\] is outside its domain \[10.0, 45.0\]"):
        plugin(mi, beta_tt_deg=5.0)
    with pytest.raises(Exception, match=r"c_r .* is outside its domain"):
        plugin(mi, c_r=[0.1, 0.2, 1.2])


def test_the_sample_weights_follow_the_value_closely_enough_for_long_paths(mi):
    """A path's throughput multiplies its bounces' weights, so their second moment over their mean squared
    compounds (1 for sampling that follows the value exactly). Theta drawn from the Gaussian alone left it at
    1.14-1.28 (the demo's cotton fit: 1.278, so x134 over 20 bounces; `benchmarks/bcsdf_sample_weights.py`);
    the two tries leave 1.08. Incident directions uniform over the front hemisphere, 2^18 samples."""
    import drjit as dr

    n = 1 << 18
    rng = np.random.default_rng(5)
    cases = [dict(c_r=[0.077, 0.124, 0.257], beta_r_deg=5.97, c_tt=[0.827, 0.905, 0.945], beta_tt_deg=35.95,
                  gamma_tt_deg=44.18),
             fiber_domain_corner()]  # fmt: skip
    for params in cases:
        bsdf = plugin(mi, **params)
        directions = rng.normal(size=(n, 3))
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        directions[:, 2] = np.abs(directions[:, 2])
        si = dr.zeros(mi.SurfaceInteraction3f, n)
        si.wi = mi.Vector3f(*directions.T)
        u = rng.random((3, n))
        _, weight = bsdf.sample(mi.BSDFContext(), si, mi.Float(u[0]), mi.Point2f(u[1], u[2]))
        green = np.array(weight)[1]
        moment = np.mean(green**2) / np.mean(green) ** 2
        print(params, f"second moment / mean^2 {moment:.3f}")
        assert moment < 1.11, f"{params}: the weights' second moment is {moment:.3f} x their mean squared"
