"""The rendered reference of a chart shot: colour-science's spectral ColorChecker through the shot's configuration."""

from __future__ import annotations

import numpy as np

from calib.chart_detection import PATCH_NAMES

WAVELENGTHS_NM = np.arange(380.0, 781.0, 5.0)


def reference_reflectances(reference: str = "BabelColor Average") -> np.ndarray:
    """24 x K spectral reflectances of a ColorChecker data set (colour-science), in PATCH_NAMES order,
    sampled at WAVELENGTHS_NM."""
    import colour

    try:
        data = colour.SDS_COLOURCHECKERS[reference]
    except KeyError:
        known = ", ".join(k for k in colour.SDS_COLOURCHECKERS if " " in k)
        raise ValueError(f"chart reference {reference!r}: expected one of {known}") from None
    names = list(data)
    if len(names) != len(PATCH_NAMES):
        raise ValueError(f"chart reference {reference!r} has {len(names)} patches, not 24")
    return np.array([np.interp(WAVELENGTHS_NM, data[n].wavelengths, data[n].values) for n in names])


def render_reference(configuration, resolution: tuple[int, int], *, spp: int = 64, seed: int = 0):
    """Render the chart shot's configuration (render_backend.chart_scene) with its reference data set."""
    from render_backend.chart_scene import render_chart

    if configuration.chart is None:
        raise ValueError("render_reference: the configuration has no chart placement (a sample shot?)")
    reflectances = reference_reflectances(configuration.chart.reference)
    return render_chart(configuration, resolution, reflectances, WAVELENGTHS_NM, spp=spp, seed=seed)
