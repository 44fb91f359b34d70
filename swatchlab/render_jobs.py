"""`swatchlab render`: render every sample shot of a session in its own configuration, and catalogue each render.

Each shot renders at its photograph's resolution, with its material's fiber
parameters: its latest fit's (`swatchlab fit`) when there is one, else the
preset's overridden by the manifest's `[materials.M.parameters]`.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from catalog import Workspace
from catalog.workspace import RenderRecord
from configuration import Configuration, MaterialSpec, parameters_as_lists
from ingest import parse_session


class RenderJobError(ValueError):
    """The session cannot be rendered as asked; the message says why and what to do."""


@dataclass
class RenderOutcome:
    file: str
    material: str
    model: str
    render: str  # object sha256
    render_path: str
    spp: int
    seconds: float
    noise: float
    fibers_kept: int
    control_points: int
    fit_id: int | None = None  # the fit whose parameters it used; None: preset and manifest


def material_parameters(spec: MaterialSpec) -> dict:
    """The fiber parameters a material renders with: its preset's, overridden by the manifest."""
    from render_backend.fabric_presets import preset

    base = dict(preset(spec.preset).parameters) if spec.preset else {}
    base.update(spec.parameters)
    missing = {"c_r", "beta_r_deg", "c_tt", "beta_tt_deg", "gamma_tt_deg"} - set(base)
    if missing:
        raise RenderJobError(
            f"material {spec.name!r}: no preset, and [materials.{spec.name}.parameters] lacks {', '.join(sorted(missing))}"
        )
    return base


def fabric_of(spec: MaterialSpec, root: Path):
    """What a material's fibers are made of, as `render` takes it: a preset name, a traced-fiber file
    (Path), or a `ScannedFabric`."""
    from render_backend.voxel_grid import ScannedFabric

    if spec.scanned:
        return ScannedFabric(root / spec.density_grid, root / (spec.orientation_grid or spec.density_grid),
                             spec.fiber_radius_m)  # fmt: skip
    return root / spec.geometry_file if spec.geometry_file else spec.preset


def render_session(
    workspace: Workspace,
    session_name: str,
    *,
    model: str = "fiber",
    quality: str = "preview",
    spp: int | None = None,
    seed: int = 0,
    on_progress: Callable[[RenderOutcome], None] | None = None,
    on_skip: Callable[[str, str], None] | None = None,
) -> list[RenderOutcome]:
    """Render the newest image of every sample shot of `session_name`; returns what was stored. A shot
    the model cannot render (a scanned material for the fiber model) is skipped: `on_skip(file, why)`."""
    from render_backend.appearance_models import appearance_model
    from render_backend.render import render

    model_spec = appearance_model(model)

    manifest = workspace.latest_manifest(session_name)
    if manifest is None:
        known = ", ".join(workspace.session_names()) or "none yet"
        raise RenderJobError(
            f"no session {session_name!r} in {workspace.root} (sessions: {known}); run swatchlab ingest"
        )
    session = parse_session(manifest["text"].encode(), manifest["root"])
    shots = [row for row in workspace.images_of_session(session_name) if row["role"] == "sample"]
    if not shots:
        raise RenderJobError(f"session {session_name!r} has no ingested sample shots to render")
    outcomes = []
    scenes: dict = {}  # shots under one camera share their fibers and scene; only the light moves
    for row in shots:
        spec = session.materials[row["material"]]
        if spec.scanned and model_spec.grid_shapes is None:
            if on_skip:
                on_skip(row["file"], f"material {spec.name!r} is a scanned grid; the {model} model needs fiber curves")
            continue
        # The volume models are built from the fiber parameters too, so a fit serves every model.
        fitted = workspace.latest_fit(session_name, row["material"])
        parameters = json.loads(fitted["parameters"]) if fitted else material_parameters(spec)
        fit_id = fitted["id"] if fitted else None
        configuration = Configuration.from_dict(json.loads(row["configuration"]))
        result = render(
            configuration,
            model,
            parameters,
            quality,
            resolution=(row["width"], row["height"]),
            fabric=fabric_of(spec, session.root),
            seed=seed,
            spp=spp,
            scenes=scenes,
        )
        sha, size = workspace.objects.put({"RGB": result.image})
        workspace.add_render(render_record(row, result, sha, size, seed=seed, fit_id=fit_id))
        outcome = RenderOutcome(
            file=row["file"],
            material=row["material"],
            model=model,
            render=sha,
            render_path=str(workspace.objects.path(sha)),
            spp=result.spp,
            seconds=result.seconds,
            noise=result.noise,
            fibers_kept=result.fibers_kept,
            control_points=result.control_points,
            fit_id=fit_id,
        )
        outcomes.append(outcome)
        if on_progress:
            on_progress(outcome)
    return outcomes


def render_record(row, result, sha: str, size: int, *, seed: int, fit_id: int | None = None) -> RenderRecord:
    """The catalogue row of `result` (a `RenderResult`) of the shot image `row`, stored as object `sha`."""
    return RenderRecord(
        shot_id=row["shot_id"],
        image_id=row["id"],
        model=result.model,
        parameters=parameters_as_lists(result.parameters),
        quality=result.quality,
        spp=result.spp,
        seed=seed,
        width=row["width"],
        height=row["height"],
        seconds=result.seconds,
        noise=result.noise,
        fibers_kept=result.fibers_kept,
        control_points=result.control_points,
        variant=result.variant,
        object_sha256=sha,
        object_bytes=size,
        fit_id=fit_id,
    )


def outcomes_to_dict(session: str, outcomes: list[RenderOutcome]) -> dict:
    return {"session": session, "renders": [asdict(o) for o in outcomes]}
