"""`swatchlab render -o DIR`: a session's renders as named EXR files (`<shot>_<model>.exr`), for users who take
them elsewhere, each with what made it in its header.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from pathlib import Path, PurePosixPath

import numpy as np

from catalog import Workspace
from catalog.exr_io import write_exr

ATTRIBUTE_PREFIX = "swatchlab:"  # the header's attributes of ours: swatchlab:shot, swatchlab:model, ...


def export_names(outcomes: list) -> dict[int, str]:
    """File names by outcome index: the shot's file without its extension (folders joined by "_") and the
    model, `<shot>_<model>.exr`; where two shots would share a name (a.dng, a.nef), the extension stays."""

    def stem(file: str, keep_suffix: bool) -> str:
        path = PurePosixPath(file)
        return "_".join((path.parent / (path.name if keep_suffix else path.stem)).parts)

    plain = {i: f"{stem(o.file, False)}_{o.model}.exr" for i, o in enumerate(outcomes)}
    taken = Counter(plain.values())
    return {i: name if taken[name] == 1 else f"{stem(outcomes[i].file, True)}_{outcomes[i].model}.exr"
            for i, name in plain.items()}  # fmt: skip


def render_attributes(workspace: Workspace, session: str, outcome) -> dict[str, str]:
    """What made the render of `outcome` (a `RenderOutcome`), as EXR string attributes: session, shot, model,
    quality, spp, seed, the fiber parameters (JSON), size, fit, target noise, variant, object hash, version."""
    from swatchlab import __version__

    render = workspace.renders.get(outcome.render_id)
    values = {
        "session": session,
        "shot": outcome.file,
        "material": outcome.material,
        "model": render.model,
        "quality": render.quality,
        "spp": render.spp,
        "seed": render.seed,
        "parameters": json.dumps(render.parameters, sort_keys=True),
        "resolution": f"{render.width}x{render.height}",
        "fit_id": render.fit_id,
        "target_noise": render.target_noise,
        "variant": render.variant,
        "render_sha256": render.object_sha256,
        "swatchlab_version": __version__,
    }
    return {ATTRIBUTE_PREFIX + name: "" if value is None else str(value) for name, value in values.items()}


def export_renders(workspace: Workspace, session: str, outcomes: list, folder: str | os.PathLike) -> list[Path]:
    """Write the image of every outcome that has one (rendered, reused or unchanged) to `folder` (made when
    missing), each atomically (a temp file beside it, fsynced, renamed: a reader never sees half a file);
    returns the paths written."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    done = [o for o in outcomes if o.render is not None and o.render_id is not None]
    written = []
    for index, name in export_names(done).items():
        outcome = done[index]
        image = np.ascontiguousarray(workspace.objects.get(outcome.render)["RGB"], dtype=np.float32)
        path = folder / name
        temporary = folder / f".{name}.{os.getpid()}.tmp"
        try:
            write_exr(temporary, {"RGB": image}, compression="zip",
                      attributes=render_attributes(workspace, session, outcome))  # fmt: skip
            with open(temporary, "rb") as handle:
                os.fsync(handle.fileno())
            os.replace(temporary, path)
        finally:
            temporary.unlink(missing_ok=True)
        written.append(path)
    return written
