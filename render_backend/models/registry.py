"""The appearance models a render can use, one file each; adding a model is one file and one line here.

A model turns the configuration's fibers into the scene's shapes and says
which integrator transports light through them (`path` for surfaces, `volpath`
for media). A model that can also render a voxel grid directly (a CT scan of
the fabric) says so with `grid_shapes`; the fiber model cannot: it needs
fiber curves, which a scan does not have.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from configuration.vocabulary import MODEL_NAMES
from render_backend.models import fiber as model_fiber
from render_backend.models import microflake as model_microflake
from render_backend.models import volume_bcsdf as model_volume_bcsdf


@dataclass(frozen=True)
class AppearanceModel:
    name: str
    integrator: str
    build_shapes: Callable  # (mi, fibers, parameters, folder, quality) -> {name: shape dict}
    description: str
    grid_shapes: Callable | None = None  # (mi, VoxelGrid, parameters, quality) -> {name: shape dict}


MODELS: dict[str, AppearanceModel] = {
    m.name: m
    for m in (
        AppearanceModel("fiber", model_fiber.INTEGRATOR, model_fiber.fiber_shapes,
                        "Fiber/BCSDF: explicit fibers (B-spline curves) with the R + TT fiber BCSDF"),
        AppearanceModel("volume-bcsdf", model_volume_bcsdf.INTEGRATOR, model_volume_bcsdf.volume_bcsdf_shapes,
                        "Volume/BCSDF: voxelised fibers, heterogeneous medium, the fiber BCSDF as phase function",
                        model_volume_bcsdf.volume_bcsdf_grid_shapes),
        AppearanceModel("microflake", model_microflake.INTEGRATOR, model_microflake.microflake_shapes,
                        "Volume/microflake: voxelised fibers, heterogeneous medium, fiber-like SGGX phase",
                        model_microflake.microflake_grid_shapes),
    )
}  # fmt: skip


assert tuple(MODELS) == MODEL_NAMES, "the registry's models are configuration.vocabulary.MODEL_NAMES"


def appearance_model(name: str) -> AppearanceModel:
    try:
        return MODELS[name]
    except KeyError:
        raise ValueError(f"model {name!r}: expected one of {', '.join(MODELS)}") from None
