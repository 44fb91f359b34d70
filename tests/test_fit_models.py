"""Every model fitted: each model's unknowns and curves, the yarn-scale objective against the comparison's metric,
fits started at the corners of the rescaled domain, the warning for what one light cannot identify, each model's
recovery from a perturbed start, and what a repeated fit reproduces."""

import numpy as np
import pytest

from compare.texture import yarn_scale_error
from fit import rescaling
from fit.fitting import ROUNDING_UNIT, FitSettings, fit
from fit.model_spaces import FIT_SPACES, fit_space
from fit.parameters import at_bounds, bounds, from_vector, parameter_error, project, to_vector
from fit.synthetic_targets import apparatus_configuration, synthetic_targets
from fit.target_loss import TargetLoss
from fit.targets import FitTarget
from render_backend.geometry.fabric_presets import PRESETS
from render_backend.models.microflake import sggx_sigma, single_scattering_albedo

COTTON = dict(PRESETS["cotton"].parameters)
TINY = (16, 12)


def test_each_model_has_its_unknowns_and_the_bcsdf_ones_are_shared():
    assert set(FIT_SPACES) == {"fiber", "volume-bcsdf", "microflake"}
    assert FIT_SPACES["fiber"].slots == FIT_SPACES["volume-bcsdf"].slots and len(FIT_SPACES["fiber"].slots) == 9
    assert FIT_SPACES["fiber"].integrator == "prb" and FIT_SPACES["microflake"].integrator == "prbvolpath"
    microflake = FIT_SPACES["microflake"]
    assert [microflake.slot_label(s) for s in microflake.slots] == ["sggx_sigma", "albedo[r]", "albedo[g]",
                                                                    "albedo[b]"]  # fmt: skip
    with pytest.raises(ValueError, match="expected one of fiber, volume-bcsdf, microflake"):
        fit_space("hair")
    # The microflake fit starts where the fiber parameters put the model: sigma = sin(beta_R), the total albedo.
    start = microflake.start(COTTON)
    assert start["sggx_sigma"] == pytest.approx(np.sin(np.radians(COTTON["beta_r_deg"])))
    assert start["albedo"] == pytest.approx(tuple(single_scattering_albedo(COTTON)))


@pytest.mark.parametrize("name", ["sggx_sigma", "albedo"])
def test_the_microflake_curves_are_monotone_round_trips_over_their_domains(name):
    knots = rescaling.curve(name)
    low, high = rescaling.CURVES[name].low, rescaling.CURVES[name].high
    assert knots[0] == low and knots[-1] == high and (np.diff(knots) > 0).all()
    values = np.linspace(low, high, 101)
    np.testing.assert_allclose(rescaling.from_unit(name, rescaling.to_unit(name, values)), values, rtol=1e-12)
    assert rescaling.to_unit(name, low) == 0.0 and rescaling.to_unit(name, high) == 1.0
    with pytest.raises(ValueError, match=f"{name} = .* outside its domain"):
        rescaling.to_unit(name, high * 1.01)
    if name == "albedo":  # sqrt(1 - albedo) evenly spaced: equal steps of u, equal steps of similarity
        np.testing.assert_allclose(np.diff(np.sqrt(1 - knots)), np.diff(np.sqrt(1 - knots))[0], rtol=1e-12)
    else:  # geometric: each knot the last times 100^(1/8)
        np.testing.assert_allclose(knots[1:] / knots[:-1], 100 ** (1 / 8), rtol=1e-12)


def test_the_microflake_model_uses_its_own_parameters_and_otherwise_the_fiber_ones():
    assert sggx_sigma(COTTON) == pytest.approx(np.sin(np.radians(COTTON["beta_r_deg"])))
    own = {**COTTON, "sggx_sigma": 0.3, "albedo": (0.9, 0.8, 0.7)}
    assert sggx_sigma(own) == 0.3 and single_scattering_albedo(own) == [0.9, 0.8, 0.7]


@pytest.mark.slow  # a volume render's compile: 10 s on an idle 2-core machine
def test_a_parameter_set_with_the_derived_values_renders_as_the_fiber_parameters_do():
    """Render results for given fiber parameters are unchanged: giving the microflake model the values it
    derived itself renders the same image, bit for bit."""
    from render_backend.render import render
    from render_backend.settings import RenderSettings

    configuration = apparatus_configuration(60, 90, 60)
    settings = RenderSettings("preview", spp=4)
    plain = render(configuration, "microflake", COTTON, settings, resolution=(8, 6), fabric="cotton")
    own = {**COTTON, **FIT_SPACES["microflake"].start(COTTON)}
    explicit = render(configuration, "microflake", own, settings, resolution=(8, 6), fabric="cotton")
    assert np.array_equal(plain.image, explicit.image)


def _random_target(seed: int, shape=(12, 16)):
    rng = np.random.default_rng(seed)
    image = rng.uniform(0.05, 1.0, (*shape, 3))
    usable = rng.uniform(size=shape) > 0.2
    return image, usable


@pytest.mark.parametrize("scale_px", [0.7, 2.5])
def test_the_yarn_scale_loss_is_the_square_of_the_comparisons_yarn_scale_error(scale_px):
    photo, usable = _random_target(1)
    render = photo * np.random.default_rng(2).uniform(0.5, 1.5, photo.shape)
    loss = TargetLoss.of(photo, usable.astype(float), scale_px)
    assert loss.value(render) == pytest.approx(yarn_scale_error(photo, render, usable, scale_px=scale_px) ** 2,
                                               rel=1e-10)  # fmt: skip
    assert loss.value(photo) == pytest.approx(0.0, abs=1e-15)
    assert loss.value(2.0 * photo) == pytest.approx(1.0, rel=1e-12)  # twice as bright: relative error 1


@pytest.mark.parametrize("scale_px", [None, 1.3])
def test_the_loss_gradient_is_the_adjoint_of_its_low_pass(scale_px):
    photo, usable = _random_target(3)
    loss = TargetLoss.of(photo, usable.astype(float), scale_px)
    rng = np.random.default_rng(4)
    x, y = rng.normal(size=photo.shape), rng.normal(size=photo.shape)
    y = np.where(usable[..., None], y, 0.0)
    assert np.sum(loss.lowpass(x) * y) == pytest.approx(np.sum(x * loss.adjoint(y)), rel=1e-10)
    render = photo * 1.3
    direction = rng.normal(size=photo.shape)
    step = 1e-6
    numeric = (loss.value(render + step * direction) - loss.value(render - step * direction)) / (2 * step)
    assert np.sum(loss.render_gradient(render) * direction) == pytest.approx(numeric, rel=1e-6)


def test_a_black_target_or_a_bad_yarn_period_is_refused_by_name():
    configuration = apparatus_configuration(60, 90, 60)
    with pytest.raises(ValueError, match="'dark': black over its usable pixels"):
        FitTarget(configuration, np.zeros((4, 4, 3)), np.ones((4, 4)), name="dark", yarn_period_px=1.0).loss("pixel")
    target = FitTarget(configuration, np.ones((4, 4, 3)), np.ones((4, 4)), name="flat")
    with pytest.raises(ValueError, match="'flat': the yarn-scale loss needs its yarn period"):
        target.loss("yarn-scale")
    with pytest.raises(ValueError, match="loss 'ssim'"):
        FitSettings(loss="ssim")


def test_parameters_at_a_bound_are_named_with_the_bound():
    space = FIT_SPACES["fiber"]
    low, high = bounds("rescaled", space)
    x = 0.5 * (low + high)  # beta_TT's lower bound is the paper's 10 deg clamp, u = 0.6
    x[3] = low[3]  # beta_r_deg
    x[-1] = high[-1]  # gamma_tt_deg
    assert at_bounds(x, "rescaled", space) == {"beta_r_deg": "lower", "gamma_tt_deg": "upper"}
    assert from_vector(x, "rescaled", space)["beta_r_deg"] == 1.0
    microflake = FIT_SPACES["microflake"]
    assert at_bounds(np.array([1.0, 0.0, 0.5, 0.5]), "rescaled", microflake) == {"sggx_sigma": "upper",
                                                                                 "albedo[r]": "lower"}  # fmt: skip


def _corner_start(space, u: float) -> dict:
    return {**COTTON, **from_vector(project(np.full(len(space.slots), u), "rescaled", space), "rescaled", space)}


@pytest.mark.slow
@pytest.mark.parametrize("model", ["fiber", "volume-bcsdf", "microflake"])
def test_fits_started_at_the_corners_of_the_rescaled_domain_stay_finite_and_inside(model):
    space = FIT_SPACES[model]
    targets = synthetic_targets(COTTON, "cotton", apparatus=[(60, 90, 60)], resolution=TINY, spp=32, model=model)
    low, high = bounds("rescaled", space)
    for u in (0.0, 1.0):
        result = fit(targets, "cotton", _corner_start(space, u), FitSettings(iterations=2, spp=4), model=model)
        x = to_vector(result.parameters, "rescaled", space)
        print(model, u, np.round(result.losses, 4), np.round(x, 3))
        assert np.isfinite(result.losses).all() and np.isfinite(x).all()
        assert ((x >= low - 1e-12) & (x <= high + 1e-12)).all()


def _perturbed(space, truth: dict, offset: float) -> dict:
    """`truth` with every unknown moved `offset` in rescaled units, alternately up and down."""
    u = to_vector(truth, "rescaled", space)
    signs = np.where(np.arange(len(u)) % 2 == 0, 1.0, -1.0)
    return {**truth, **from_vector(project(np.clip(u + signs * offset, 0.02, 0.98), "rescaled", space),
                                   "rescaled", space)}  # fmt: skip


# One front-lit, one back-lit and one from behind: reflection and transmission both seen.
RECOVERY_APPARATUS = [(60, 90, 60), (60, -90, 45), (60, 90, -40)]


@pytest.mark.slow
@pytest.mark.parametrize("model", ["volume-bcsdf", "microflake"])
def test_each_volume_model_recovers_its_parameters_from_a_perturbed_start(model):
    """Targets rendered by the model itself from known parameters (the cotton preset's, and for the
    microflake model what they derive); the fit starts 0.15 away from them in every rescaled unknown.
    (The fiber model's recovery: tests/test_fitting.py.)"""
    space = FIT_SPACES[model]
    truth = {**COTTON, **space.start(COTTON)}
    start = _perturbed(space, truth, 0.15)
    targets = synthetic_targets(truth, "cotton", apparatus=RECOVERY_APPARATUS[:2] if model == "microflake"
                                else RECOVERY_APPARATUS, resolution=(12, 9), spp=128, model=model)  # fmt: skip
    settings = FitSettings(iterations=12, spp=8, learning_rate=0.05, warmup_iterations=2)
    result = fit(targets, "cotton", start, settings, model=model)
    before, after = parameter_error(start, truth, space), parameter_error(result.parameters, truth, space)
    print(model, "loss", np.round(result.losses, 4), "\nerror before", np.round(before, 3), "after", np.round(after, 3))
    assert np.isfinite(result.losses).all()
    assert after.mean() < 0.5 * before.mean()
    assert np.mean(result.losses[-3:]) < 0.5 * result.losses[0]


@pytest.mark.slow
def test_one_light_gives_a_fit_with_a_warning_naming_what_it_could_not_identify():
    """A material photographed under one front light: the TT lobe's widths barely reach the image."""
    targets = synthetic_targets(COTTON, "cotton", apparatus=[(60, 90, 60)], resolution=TINY, spp=64)
    start = _perturbed(FIT_SPACES["fiber"], COTTON, 0.1)
    result = fit(targets, "cotton", start, FitSettings(iterations=2, spp=8))
    print(result.weak, result.warnings())
    assert np.isfinite(result.losses).all()
    assert result.weak and set(result.weak) <= {FIT_SPACES["fiber"].slot_label(s) for s in FIT_SPACES["fiber"].slots}
    (warning,) = [w for w in result.warnings() if "hardly constrain" in w]
    assert all(label in warning for label in result.weak)
    assert result.back_lit_targets == 0 and "back-lit ones for transmission" in warning
    for mean, error in result.weak.values():
        assert abs(mean) < 2 * error


@pytest.mark.slow
@pytest.mark.parametrize("model", ["fiber", "volume-bcsdf", "microflake"])
def test_a_fit_at_preview_is_the_fit_at_final_for_every_model(model):
    """The presets differ only in spp and a fit's steps render at its own `--spp`, so the preset moves no
    parameter (README, "A fit at preview, judged at final"): up to the float32 order of the gradients' sums,
    as between two repeats. Until 23 Dec the volume models' final had 25 um voxels against preview's 100 um,
    whose renders differed by x1.21-1.31, and their fits differed with them."""
    space = FIT_SPACES[model]
    targets = synthetic_targets(COTTON, "cotton", apparatus=[(60, 90, 60), (60, 90, -40)], resolution=TINY,
                                spp=32, model=model)  # fmt: skip
    start = _perturbed(space, {**COTTON, **space.start(COTTON)}, 0.1)
    preview, final = (fit(targets, "cotton", start, FitSettings(iterations=2, spp=4, quality=quality), model=model)
                      for quality in ("preview", "final"))  # fmt: skip
    u_preview, u_final = (to_vector(result.unrounded, "rescaled", space) for result in (preview, final))
    print(model, "largest difference (rescaled units):", np.abs(u_preview - u_final).max())
    assert np.abs(u_preview - u_final).max() < 1e-2 * ROUNDING_UNIT
    assert np.abs(u_preview - to_vector(start, "rescaled", space)).max() > 100 * ROUNDING_UNIT  # the steps moved


@pytest.mark.slow
def test_a_repeated_fit_gives_the_same_parameters_and_the_same_evaluation_render():
    """Repeats differ only in the float32 order of the gradients' sums: a few float32 ulps (measured up to
    1.5e-7 in rescaled units beside another busy worker). Rounded to ROUNDING_UNIT they are the same unless a
    value lies that close to a rounding boundary; renders of the same parameters are bit-identical."""
    from render_backend.render import render
    from render_backend.settings import RenderSettings

    targets = synthetic_targets(COTTON, "cotton", apparatus=[(60, 90, 60), (60, 90, -40)], resolution=TINY, spp=64)
    start = _perturbed(FIT_SPACES["fiber"], COTTON, 0.1)
    first, second = (fit(targets, "cotton", start, FitSettings(iterations=3, spp=8)) for _ in range(2))
    u1 = to_vector(first.unrounded, "rescaled")
    u2 = to_vector(second.unrounded, "rescaled")
    print("largest difference of the unrounded parameters (rescaled units):", np.abs(u1 - u2).max())
    assert np.abs(u1 - u2).max() < 1e-2 * ROUNDING_UNIT  # 1e-6: about 16 float32 ulps at 1
    units = np.round(u1 / ROUNDING_UNIT) - np.round(u2 / ROUNDING_UNIT)
    assert np.abs(units).max() <= 1  # at most one rounding unit apart, where a value straddles a boundary
    if not units.any():
        assert first.parameters == second.parameters
    configuration, settings = targets[0].configuration, RenderSettings("preview", spp=4)
    images = [render(configuration, "fiber", first.parameters, settings, resolution=TINY, fabric="cotton").image
              for _ in range(2)]  # fmt: skip
    assert np.array_equal(*images)


def test_the_printed_fit_names_bounds_and_puts_both_losses_in_one_unit():
    from swatchlab.sessions.fitting import fit_report_lines

    summary = {"model": "fiber", "fitted": ["c_r", "beta_r_deg"], "fit_id": 3,
               "parameters": {"c_r": [0.001, 0.2, 0.3], "beta_r_deg": 10.0},
               "initial": {"c_r": [0.1, 0.1, 0.1], "beta_r_deg": 5.0},
               "at_bound": {"c_r[r]": "lower", "beta_r_deg": "upper"}, "warnings": ["beta_r_deg ended at its upper bound"],
               "loss": 0.012, "loss_kind": "yarn-scale", "iterations": 40, "seconds": 12.0, "plot": "p.png",
               "mean_loss": {"fit": 0.011, "holdout": 0.05},
               "shots": [{"file": "a.dng", "split": "fit", "loss": 0.011, "rmse": 0.02},
                         {"file": "b.dng", "split": "holdout", "loss": 0.05, "rmse": 0.04}]}  # fmt: skip
    text = "\n".join(fit_report_lines({"fits": [summary]}))
    print(text)
    assert "beta_r_deg    5 -> 10 (at its upper bound)" in text
    assert "c_r           0.1, 0.1, 0.1 -> 0.001, 0.2, 0.3 (r at its lower bound)" in text
    assert "optimiser's final loss 0.012 (yarn-scale loss" in text and "fit shots 0.011, held-out 0.05" in text
    assert "held-out shots did not" in text and "warning: beta_r_deg ended at its upper bound" in text
