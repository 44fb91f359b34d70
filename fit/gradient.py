"""The fit's loss and its gradient for one target: prb renders (path replay backpropagation) of the fiber model.

Each step renders every target with `prb`; its gradient pass uses another seed
than its primal image, so the gradient is unbiased. A second, plain render
gives the loss without the render's own noise (see `loss_and_gradient`).

Loss: per target, the weighted squared error over the target's own mean
squared (so a dim configuration counts as much as a bright one); the render's
own noise is not in it (it may dip below zero by noise when the fit is near
exact). Weights are 0 outside the sample region and on clipped pixels.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from configuration import FIBER_PARAMETER_DOMAIN
from fit.parameters import SLOTS, _channels
from fit.targets import FitTarget
from render_backend.models.fiber import fiber_shapes
from render_backend.quality import Quality
from render_backend.scene import build_scene, move_light
from render_backend.visibility import sample_fibers


class PrbScenes:
    """The prb scenes of one fit's targets, all built up front and owned by that fit (not a cache: every step
    sets the scenes' parameters and moves their lights, so they are never shared with other renders).
    Targets under one camera, sample placement and resolution share a scene; only the light moves."""

    def __init__(self, mi, targets: list[FitTarget], initial: dict, quality: Quality, spp: int, geometry_seed: int,
                 fabric: str | Path) -> None:  # fmt: skip
        self.mi = mi
        views = [(t.configuration.camera, t.configuration.sample, t.resolution) for t in targets]
        distinct = list(dict.fromkeys(views))  # in order of first appearance
        self.view_of = [distinct.index(view) for view in views]  # target index -> index into self.scenes
        self.scenes = [self._build(targets[views.index(view)], initial, quality, spp, geometry_seed, fabric)
                       for view in distinct]  # fmt: skip
        self.tensors = [target.tensors(mi) for target in targets]

    def _build(self, target: FitTarget, initial: dict, quality: Quality, spp: int, geometry_seed: int, fabric):
        mi = self.mi
        fibers = sample_fibers(target.configuration, fabric, target.resolution, quality, seed=geometry_seed)
        if fibers.count == 0:
            raise ValueError(f"fit target {target.name!r}: the camera sees no fibers of the sample")
        with tempfile.TemporaryDirectory(prefix="swatchlab-fit-") as folder:
            shapes = fiber_shapes(mi, fibers, initial, Path(folder))
            return build_scene(mi, target.configuration, shapes, target.resolution, quality, spp, integrator="prb")

    def scene(self, index: int):
        """The scene of target `index`."""
        return self.scenes[self.view_of[index]]


def _set_parameters(mi, scene, parameters: dict):
    """The scene's fiber parameters set to `parameters`, each a fresh leaf with gradients on."""
    import drjit as dr

    values = mi.traverse(scene)
    for name, (_, _, is_rgb) in FIBER_PARAMETER_DOMAIN.items():
        leaf = mi.Color3f(_channels(parameters[name])) if is_rgb else mi.Float(float(parameters[name]))
        dr.enable_grad(leaf)
        values[f"fabric.bsdf.{name}"] = leaf
    values.update()
    return values


def loss_and_gradient(mi, scene, target: FitTarget, parameters: dict, *, spp: int, seed: int, tensors=None):
    """(loss, dLoss/dvalue per slot) of one target at `parameters`.

    The gradient: a prb render A at `seed` and its gradient pass at another seed,
    so 2 (A - T) dA multiplies two independent estimates and is unbiased.
    The loss reported: sum w (A - T)(B - T) with B an independent plain render;
    its expectation is the squared error of the *expected* render exactly. A
    plain (A - T)^2 would add the render's variance, which grows with some
    parameters (wide TT lobes): the reported loss would rise while the fit improves. `tensors`:
    the target's `tensors(mi)`, made once by a fit rather than uploaded again every step."""
    import drjit as dr

    move_light(mi, scene, target.configuration.light)
    values = _set_parameters(mi, scene, parameters)
    reference, weight, norm = tensors if tensors is not None else target.tensors(mi)
    with dr.suspend_grad():
        independent = mi.render(scene, seed=3 * seed + 2, spp=spp) - reference
    rendered = mi.render(scene, values, seed=3 * seed, seed_grad=3 * seed + 1, spp=spp)
    residual = rendered - reference
    unbiased = dr.sum(weight * dr.detach(residual) * independent, axis=None) / norm
    dr.backward(dr.sum(weight * dr.square(residual), axis=None) / norm)
    gradient = []
    for name, channel in SLOTS:
        grad = dr.grad(values[f"fabric.bsdf.{name}"])
        gradient.append(float(grad[channel][0] if FIBER_PARAMETER_DOMAIN[name][2] else grad[0]))
    return float(unbiased.array[0]), np.array(gradient)
