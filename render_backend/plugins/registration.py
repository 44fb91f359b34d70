"""How swatchlab's Mitsuba plugins are declared and registered: a plugin is a plain class of methods, made a
Mitsuba class per variant.

Mitsuba's plugin base classes (`mi.BSDF`, `mi.PhaseFunction`) exist per variant, so a plugin cannot subclass
them when its module is imported. Each plugin module instead defines its methods in a plain module-level
class and describes itself with one `Plugin`; `register_plugin(mi, plugin)` builds the concrete subclass for
the variant now set and registers it with Mitsuba, once per (plugin, variant):

    from render_backend.plugins import fiber_bcsdf
    bsdf = {"type": register_plugin(mi, fiber_bcsdf.PLUGIN), ...}  # mi: what load_mitsuba() returns

The methods class's `_init(self, props)` is the plugin's construction, run after the base class's
`__init__`. Its methods (its bases' included: that is how the fiber plugins share their lobes) are copied
onto the Mitsuba class, because nanobind types take one base class only. They must not call `super()`:
its `__class__` cell would be the plain class.

`dr` and `mi` here are Dr.Jit and Mitsuba, imported at their first use rather than when a plugin module is
imported: Dr.Jit loads libLLVM when it is imported, the one DRJIT_LIBLLVM_PATH names then, and
`render_backend.mitsuba_setup.load_mitsuba()` must have chosen a working one by that time (Debian's default
libLLVM 15 aborts the process at the first kernel).
"""

from __future__ import annotations

import functools
import importlib
from dataclasses import dataclass
from typing import Literal


class _ImportedOnUse:
    """A module, imported at the first use of one of its attributes."""

    __slots__ = ("_module", "_name")

    def __init__(self, name: str):
        self._name = name
        self._module = None

    def __getattr__(self, attribute: str):
        if self._module is None:
            self._module = importlib.import_module(self._name)
        return getattr(self._module, attribute)

    def __repr__(self) -> str:
        return repr(self._module) if self._module is not None else f"<module {self._name!r}, not yet imported>"


dr = _ImportedOnUse("drjit")
mi = _ImportedOnUse("mitsuba")


@dataclass(frozen=True)
class Plugin:
    """A Mitsuba plugin: the name scene dicts give as "type", its kind, and the plain class of its methods."""

    name: str
    kind: Literal["bsdf", "phase"]
    methods: type


def register_plugin(mitsuba, plugin: Plugin) -> str:
    """Register `plugin` with Mitsuba (the module `load_mitsuba` returns) for the variant now set, once per
    variant; returns the plugin's name."""
    _registered_class(mitsuba, plugin, mitsuba.variant())
    return plugin.name


@functools.cache
def _registered_class(mitsuba, plugin: Plugin, variant: str) -> type:
    """The plugin's Mitsuba class for `variant` (the one set now), registered with Mitsuba."""
    base, register = {
        "bsdf": (mitsuba.BSDF, mitsuba.register_bsdf),
        "phase": (mitsuba.PhaseFunction, mitsuba.register_phase),
    }[plugin.kind]
    cls = mitsuba_class(plugin.methods, base)
    register(plugin.name, lambda props: cls(props))
    return cls


def mitsuba_class(methods: type, base: type) -> type:
    """A subclass of `base` with the methods of `methods` (and of its bases): `base.__init__`, then `_init`."""
    namespace = {}
    for owner in reversed(methods.__mro__[:-1]):  # object last in the MRO, left out; subclasses override
        namespace.update({name: member for name, member in vars(owner).items() if not name.startswith("__")})
    construct = namespace.pop("_init")

    def __init__(self, props):
        base.__init__(self, props)
        construct(self, props)

    namespace.update(__init__=__init__, __doc__=methods.__doc__, __module__=methods.__module__)
    return type(methods.__name__, (base,), namespace)
