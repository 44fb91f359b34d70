"""Built Mitsuba scenes kept for reuse: `SceneCache`, bounded and least recently used, keyed by `SceneKey`.

Building a scene (sampling the fibers, writing and loading their curves, or
voxelising them) costs far more than rendering it at preview quality, and shots
under one camera differ only in their light, which `scene.move_light` changes
in place. A `SceneKey` says everything a built scene depends on; the light is
not in it (it moves on every hit) and neither is the Monte Carlo seed (an
argument of each `mi.render`), so a hit changes no pixel.

There is no module-level cache: whoever renders owns one and passes it to
`render.render` (see `swatchlab.jobs.RenderRunner` for where each executor's
lives).
"""

from __future__ import annotations

import os
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

from configuration import Camera, SamplePlacement
from render_backend.quality import Quality


def fabric_identity(fabric) -> tuple:
    """A hashable identity of what a fabric is made of: a preset by name; a traced-fiber file or a scan's
    grids by resolved path, size and modification time (a file rewritten under the same name, e.g. between
    two commands a long-lived Dask worker serves, is another fabric)."""
    from render_backend.geometry.voxel_grid import ScannedFabric

    def file(path) -> tuple:
        path = Path(path).resolve()
        stat = os.stat(path)
        return (str(path), stat.st_size, stat.st_mtime_ns)

    if isinstance(fabric, str):
        return ("preset", fabric)
    if isinstance(fabric, ScannedFabric):
        return ("scan", file(fabric.density), file(fabric.orientation), float(fabric.fiber_radius_m))
    return ("traced", file(fabric))


def canonical_parameters(parameters: dict) -> tuple:
    """Fiber parameters as a sorted tuple of (name, value) with every value a float or a tuple of floats:
    the same parameters give the same tuple whether a value came as a list, a tuple or an int."""

    def value(v):
        return tuple(float(x) for x in v) if isinstance(v, list | tuple) else float(v)

    return tuple(sorted((name, value(v)) for name, v in parameters.items()))


@dataclass(frozen=True)
class SceneKey:
    """What a built render scene depends on (and nothing it does not: the light, the seed)."""

    model: str
    fabric: tuple  # `fabric_identity`
    parameters: tuple  # `canonical_parameters`
    resolution: tuple[int, int]
    quality: Quality  # the preset itself (path depth, fiber density, voxels), not only its name
    sampler_spp: int  # samples per half of the first round: the sampler's sample count
    camera: Camera
    sample: SamplePlacement
    geometry_seed: int
    cull: bool
    variant: str  # Mitsuba's variant: a scene is built for one


class SceneCache:
    """At most `size` built scenes (default `DEFAULT_SIZE`), least recently used first out. An entry is
    whatever the renderer stores with its scene (`render` keeps the scene and its sampled fibers). Not
    thread-safe: one renderer uses it at a time (each worker process owns its own)."""

    DEFAULT_SIZE = 8  # scenes of 8 cameras (or models, resolutions...); a preview scene holds tens of MB

    def __init__(self, size: int = DEFAULT_SIZE) -> None:
        if size < 1:
            raise ValueError(f"scene cache size {size}: expected at least 1")
        self.size = size
        self._entries: OrderedDict[SceneKey, object] = OrderedDict()

    def get(self, key: SceneKey):
        """The entry under `key` (now the most recently used), or None."""
        if key not in self._entries:
            return None
        self._entries.move_to_end(key)
        return self._entries[key]

    def put(self, key: SceneKey, entry) -> None:
        """Keep `entry` under `key`, dropping the least recently used beyond `size`."""
        self._entries[key] = entry
        self._entries.move_to_end(key)
        while len(self._entries) > self.size:
            self._entries.popitem(last=False)

    def keys(self) -> list[SceneKey]:
        """The keys held, least recently used first."""
        return list(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, key: SceneKey) -> bool:
        return key in self._entries

    def clear(self) -> None:
        self._entries.clear()
