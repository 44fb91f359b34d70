"""Rendering: the fiber model's numerics, Mitsuba variant choice and scenes (Mitsuba imported lazily).

Never imports the catalogue: render jobs must run on remote workers.
"""

from render_backend.plugins.normalized_gaussian import gaussian_normalization, normalized_gaussian

__all__ = ["gaussian_normalization", "normalized_gaussian"]
