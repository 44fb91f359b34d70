"""The fit: parameter vectors, finite gradients at the domain's corners, recovery of known parameters, and
the rescaled parameterisation against raw values (Khungurn et al. 2015's reason for r_p, supplementary Section 3)."""

import math
import time
from dataclasses import replace

import numpy as np
import pytest

from configuration import FIBER_PARAMETER_DOMAIN
from fit import rescaling
from fit.fitting import FitSettings, fit
from fit.gradient import loss_and_gradient
from fit.parameters import SLOTS, from_vector, parameter_error, project, slot_label, to_vector, value_derivative
from fit.synthetic_targets import KNOWN_PARAMETERS, apparatus_configuration, synthetic_targets
from fit.targets import FitTarget
from render_backend.geometry.fabric_presets import PRESETS
from render_backend.quality import quality_preset

TRUTH = KNOWN_PARAMETERS
START = dict(PRESETS["cotton"].parameters)
# The convergence tests fit targets rendered at the fit's own quality (self-consistent: no preset bias to
# absorb), so they may use the cheap dials the presets no longer have: a quarter of the fibers, depth 6.
SKETCH = replace(quality_preset("preview"), name="sketch", fiber_density=0.25, max_depth=6)


def corner(which: str) -> dict:
    """Every parameter at its domain's low or high bound."""
    pick = 0 if which == "low" else 1
    return {
        name: ((bounds[pick],) * 3 if bounds[2] else bounds[pick]) for name, bounds in FIBER_PARAMETER_DOMAIN.items()
    }


def test_vectors_round_trip_in_both_parameterisations():
    for kind in ("rescaled", "raw"):
        x = to_vector(TRUTH, kind)
        assert x.shape == (len(SLOTS),) == (9,)
        back = from_vector(x, kind)
        for name, value in TRUTH.items():
            np.testing.assert_allclose(back[name], value, rtol=1e-12)
    assert [slot_label(s) for s in SLOTS][:4] == ["c_r[r]", "c_r[g]", "c_r[b]", "beta_r_deg"]


def test_projection_keeps_the_fit_inside_its_bounds():
    beta_tt = next(k for k, (name, _) in enumerate(SLOTS) if name == "beta_tt_deg")
    rescaled = project(np.full(9, -0.5), "rescaled")
    assert from_vector(rescaled, "rescaled")["beta_tt_deg"] == pytest.approx(10.0)  # the paper's clamp
    assert rescaled[0] == 0.0 and project(np.full(9, 1.5), "rescaled").max() == 1.0
    raw = from_vector(project(np.full(9, 1e6), "raw"), "raw")
    assert raw == corner("high")
    assert from_vector(project(np.full(9, -1e6), "raw"), "raw")["beta_tt_deg"] == 10.0
    # The chain rule's factor is the rescaling curve's own slope.
    x = to_vector(TRUTH, "rescaled")
    assert value_derivative(x, "rescaled")[beta_tt] == pytest.approx(
        float(rescaling.from_unit_derivative("beta_tt_deg", x[beta_tt]))
    )
    assert (value_derivative(x, "raw") == 1).all()


def test_targets_are_validated():
    configuration = apparatus_configuration(60, 90, 60)
    with pytest.raises(ValueError, match="H x W x 3"):
        FitTarget(configuration, np.zeros((4, 4)), np.ones((4, 4)), name="flat")
    with pytest.raises(ValueError, match="no pixel has weight"):
        FitTarget(configuration, np.zeros((4, 4, 3)), np.zeros((4, 4)), name="masked")
    with pytest.raises(ValueError, match="non-finite"):
        FitTarget(configuration, np.full((4, 4, 3), np.nan), np.ones((4, 4)), name="nan")
    with pytest.raises(ValueError, match="parameterisation"):
        FitSettings(parameterisation="log")


@pytest.mark.parametrize("which", ["low", "high", "mixed"])
def test_gradients_are_finite_at_the_corners_of_the_domain(which):
    from fit.gradient import FitScenes
    from fit.model_spaces import FIT_SPACES
    from render_backend.mitsuba_setup import load_mitsuba
    from render_backend.quality import quality_preset

    mi = load_mitsuba()
    if which == "mixed":
        parameters = {**corner("low"), "c_tt": corner("high")["c_tt"], "gamma_tt_deg": 45.0}
    else:
        parameters = corner(which)
    targets = synthetic_targets(TRUTH, "cotton", apparatus=[(60, 90, 60), (60, 90, -40)], resolution=(16, 12),
                                spp=32)  # fmt: skip
    space = FIT_SPACES["fiber"]
    scenes = FitScenes(mi, targets, space, parameters, quality_preset("preview"), 8, 0, "cotton")
    for index, target in enumerate(targets):
        loss, gradient = loss_and_gradient(mi, scenes.scene(index), scenes.losses[index], target.configuration, space,
                                           parameters, spp=8, seed=3)  # fmt: skip
        print(which, target.name, loss, np.round(gradient, 4))
        assert np.isfinite(loss) and loss > 0
        assert np.isfinite(gradient).all()
        assert np.abs(gradient).max() > 0  # the parameters reach the image
        # Without the loss's independent render: no loss, the same gradient (its renders' seeds are the same; a
        # backward pass's float sums differ from run to run in their last bits)
        unmeasured, same = loss_and_gradient(mi, scenes.scene(index), scenes.losses[index], target.configuration,
                                             space, parameters, spp=8, seed=3, measure_loss=False)  # fmt: skip
        assert math.isnan(unmeasured)
        np.testing.assert_allclose(same, gradient, rtol=1e-4, atol=1e-6 * np.abs(gradient).max())


@pytest.mark.slow
def test_a_fit_recovers_known_parameters_within_a_tenth_of_each_range():
    """Photographs rendered from TRUTH (another seed, the same fabric); the fit starts at the cotton preset.
    On the same geometry the pixel-wise loss is the right one: it sees the fibers' own highlights, which pin
    beta_R; the yarn-scale loss (the default, for photographs of other fibers) averages them away, and from
    these eight 32 x 24 shots it left beta_R 0.49 off (every other parameter within 0.022; measured)."""
    targets = synthetic_targets(TRUTH, "cotton", resolution=(32, 24), spp=256, quality=SKETCH)
    before = parameter_error(START, TRUTH)
    started = time.perf_counter()
    # 45 steps at 0.07, 4 of the 8 shots a step: every parameter within 0.057, in 158 CPU s where 35 steps of all 8
    # took 226 (within 0.055; measured side by side, 18 Dec). 35 steps of 4 left beta_R 0.141 off; 35 of 8 at
    # 0.05 ended 0.084 off (beta_R), too close to the bound; at 8 spp a step, beta_R ended 0.39 off (23 Dec)
    result = fit(targets, "cotton", START, FitSettings(iterations=45, learning_rate=0.07, spp=16, loss="pixel",
                                                       quality=SKETCH, targets_per_step=4))  # fmt: skip
    after = parameter_error(result.parameters, TRUTH)
    print(f"fit: {time.perf_counter() - started:.1f} s, loss {result.losses[0]:.3f} -> {result.final_loss:.3f}")
    for slot, b, a in zip(SLOTS, before, after, strict=True):
        print(f"  {slot_label(slot):13s} error (rescaled units) {b:.3f} -> {a:.3f}")
    assert before.max() > 0.25  # the start is far from the truth
    # At SKETCH every parameter ends well within 0.1 (above). At today's preview (every fiber, depth 12) beta_R
    # ends 0.29-0.37 off, the others within 0.06: all those fibers hide the R lobe.
    assert after.max() < 0.1, dict(zip(map(slot_label, SLOTS), np.round(after, 3), strict=True))
    assert result.final_loss < result.losses[0]


def iterations_to_converge(result, truth, tolerance: float) -> int:
    """The first step at which every parameter's error (rescaled units) is below `tolerance` (the first,
    not "from then on": at a few samples per pixel the parameters jitter about the optimum)."""
    errors = [parameter_error(step.parameters, truth).max() for step in result.steps]
    errors.append(parameter_error(result.parameters, truth).max())
    return next((k for k, error in enumerate(errors) if error < tolerance), len(errors) + 1000)


class _Stopped(Exception):
    """A fit stopped at step `iteration`: it converged there, or it can no longer converge before `limit`."""

    def __init__(self, iteration: int, converged: bool) -> None:
        self.iteration, self.converged = iteration, converged


def first_converged_step(targets, settings: FitSettings, truth, tolerance: float, *, limit: int | None = None) -> int:
    """`iterations_to_converge` of `fit(targets, ...)`, stopping the fit at the first converged step (the steps
    before it are the whole fit's: the optimiser's schedule is the full fit's) or, with `limit`, once step
    `limit` has not converged (then `limit` + 1000: "not before `limit`")."""

    def check(step) -> None:
        if parameter_error(step.parameters, truth).max() < tolerance:
            raise _Stopped(step.iteration, converged=True)
        if limit is not None and step.iteration >= limit:
            raise _Stopped(step.iteration, converged=False)

    try:
        result = fit(targets, "cotton", START, settings, on_step=check)
    except _Stopped as stopped:
        return stopped.iteration if stopped.converged else limit + 1000
    return iterations_to_converge(result, truth, tolerance)


@pytest.mark.slow
def test_rescaled_parameters_converge_in_fewer_iterations_than_raw_ones():
    """Each parameterisation at its best single learning rate of a small sweep (the claim of Khungurn et al. 2015, supplementary Section 3)."""
    # TT widths tens of degrees from the start, albedos a few tenths: no single raw step size suits both.
    # beta_R stays at the start's 9 deg: four 20 x 15 images barely see it (a yarn's twist spreads its
    # fibers' directions wider than the R lobe), so its error would measure noise, not the parameterisation.
    truth = {"c_r": (0.2, 0.2, 0.2), "beta_r_deg": 9.0, "c_tt": (0.5, 0.5, 0.5), "beta_tt_deg": 18.0,
             "gamma_tt_deg": 12.0}  # fmt: skip
    apparatus = [(60, 90, 60), (60, -90, 45), (60, 90, -40), (35, -90, -50)]
    targets = synthetic_targets(truth, "cotton", apparatus=apparatus, resolution=(20, 15), spp=512, quality=SKETCH)
    # A decade apart; raw in value units. Each sweep is a set (its best is the same in any order), run largest
    # first: the largest converged first here (rescaled 0.3 in 6 steps, 0.1 in 13, 0.03 not in 30; measured 23
    # Dec), so the fits after it stop once they are past it, and the test takes half the steps.
    sweeps = {"rescaled": (0.3, 0.1, 0.03), "raw": (3.0, 0.3, 0.03)}
    best = {}
    for kind, rates in sweeps.items():  # rescaled first: a fit that has not converged by the best so far stops there
        for rate in rates:
            settings = FitSettings(iterations=30, learning_rate=rate, parameterisation=kind, spp=8, loss="pixel",
                                   quality=SKETCH)
            so_far = min(best.values(), default=1000)
            limit = so_far if so_far < 30 else None
            steps = first_converged_step(targets, settings, truth, tolerance=0.15, limit=limit)
            print(f"{kind:8s} lr {rate:<5g}: converged after "
                  f"{steps if steps < 1000 else f'more than {limit}' if limit is not None else 'never'} steps")
            best[kind] = min(best.get(kind, 10**9), steps)
    print(f"best: rescaled {best['rescaled']}, raw {best['raw']} steps")
    assert best["rescaled"] < 30
    assert best["rescaled"] < best["raw"]


class _StubScenes:
    """`fit.gradient.FitScenes` without a renderer: a target's scene is its index (for a stubbed gradient)."""

    def __init__(self, mi, targets, *args, **kwargs):
        self.losses = [None] * len(targets)

    def scene(self, index):
        return index


def test_stochastic_steps_render_their_share_of_the_targets_in_turn(monkeypatch):
    """`targets_per_step`: the first step (twice: its two seeds judge the weak parameters) and the last render every
    target; the steps between render 2 of the 5, in turn, each with its own seed. The renderer is stubbed: this
    checks the loop's bookkeeping, not a render."""
    import fit.fitting as fitting

    rendered: list[tuple[int, int]] = []  # (target index, seed)

    def stub(mi, scene, loss, configuration, space, parameters, *, spp, seed, measure_loss=True):
        rendered.append((scene, seed))
        return 0.1, np.full(len(space.slots), 0.01)

    monkeypatch.setattr(fitting, "FitScenes", _StubScenes)
    monkeypatch.setattr(fitting, "loss_and_gradient", stub)
    targets = [FitTarget(apparatus_configuration(60.0, 36.0 * k, 40.0), np.full((6, 8, 3), 0.2), np.ones((6, 8)))
               for k in range(5)]  # fmt: skip
    result = fit(targets, "cotton", START, FitSettings(iterations=5, spp=4, targets_per_step=2))
    per_step = [[index for index, _ in rendered[:5]], [index for index, _ in rendered[5:10]]]
    assert per_step == [[0, 1, 2, 3, 4]] * 2  # the first step at two seeds
    middle = [index for index, _ in rendered[10:16]]
    assert middle == [0, 1, 2, 3, 4, 0]  # steps 1-3: two each, in turn
    assert [index for index, _ in rendered[16:]] == [0, 1, 2, 3, 4]  # the last: all
    assert len({seed for _, seed in rendered}) == len(rendered)  # no two renders share a seed
    assert len(result.steps) == 5
    with pytest.raises(ValueError, match="targets per step 0"):
        FitSettings(targets_per_step=0)


def test_a_fit_measures_its_loss_at_every_nth_step_and_the_last_and_takes_the_same_steps(monkeypatch):
    """`loss_every`: the first step, every n'th and the last measure their loss (the identifiability check's
    second gradient never does); the others' losses are NaN. The steps do not depend on it: stubbed gradients
    that depend only on the seed give the same parameters either way."""
    import fit.fitting as fitting

    asked: list[bool] = []

    def stub(mi, scene, loss, configuration, space, parameters, *, spp, seed, measure_loss=True):
        asked.append(measure_loss)
        gradient = np.sin(seed + np.arange(len(space.slots)))  # a function of the seed alone
        return (0.1 if measure_loss else math.nan), gradient

    monkeypatch.setattr(fitting, "FitScenes", _StubScenes)
    monkeypatch.setattr(fitting, "loss_and_gradient", stub)
    targets = [FitTarget(apparatus_configuration(60.0, 36.0 * k, 40.0), np.full((6, 8, 3), 0.2), np.ones((6, 8)))
               for k in range(2)]  # fmt: skip
    every_step = fit(targets, "cotton", START, FitSettings(iterations=7, spp=4))
    assert asked == [True] * 2 + [False] * 2 + [True] * 12  # step 0, its second seed, steps 1-6
    asked.clear()
    sparse = fit(targets, "cotton", START, FitSettings(iterations=7, spp=4, loss_every=3))
    # step 0, its second seed, steps 1 to 6: steps 0, 3 and 6 (the last) measure, the second seed never
    assert asked == [True] * 2 + [False] * 2 + [False] * 4 + [True] * 2 + [False] * 4 + [True] * 2
    assert [math.isfinite(loss) for loss in sparse.losses] == [True, False, False, True, False, False, True]
    assert sparse.final_loss == 0.1 and sparse.parameters == every_step.parameters
    with pytest.raises(ValueError, match="loss every 0 steps"):
        FitSettings(loss_every=0)


def test_the_weak_parameter_warning_asks_for_back_lit_shots_only_where_the_fit_had_none():
    from fit.fitting import FitResult

    weak = {"beta_tt_deg": (1e-4, 3e-4)}
    front_only = FitResult(model="fiber", parameters={}, initial={}, settings=FitSettings(spp=4), weak=weak)
    (line,) = front_only.warnings()
    assert "hardly constrain beta_tt_deg" in line and "back-lit ones for transmission" in line
    seen_through = FitResult(model="fiber", parameters={}, initial={}, settings=FitSettings(spp=4), weak=weak,
                             back_lit_targets=3)  # fmt: skip
    (line,) = seen_through.warnings()
    assert "back-lit" not in line and "--spp, 4 now" in line


def test_the_fit_loops_doctests_hold():
    """`step_targets` and `measures_loss` state their schedules as doctests (pytest collects doctests only in
    tests/ and calib/)."""
    import doctest

    import fit.fitting as fitting

    failures, tried = doctest.testmod(fitting)
    assert tried >= 2 and failures == 0
