"""What a photograph and its renderings share: camera, light, placement, and the material's description.

Pure data (frozen dataclasses, numpy at most), importable by every stage and
by remote render workers, so it sits below the catalogue.
"""

from configuration.configuration import (
    Camera,
    CameraIntrinsics,
    ChartPlacement,
    Configuration,
    Light,
    SamplePlacement,
    Spectrum,
)
from configuration.materials import (
    FIBER_PARAMETER_DOMAIN,
    MATERIAL_PRESETS,
    MaterialSpec,
    fiber_domain_corner,
    parameters_as_lists,
)

__all__ = [
    "FIBER_PARAMETER_DOMAIN",
    "MATERIAL_PRESETS",
    "Camera",
    "CameraIntrinsics",
    "ChartPlacement",
    "Configuration",
    "Light",
    "MaterialSpec",
    "SamplePlacement",
    "Spectrum",
    "fiber_domain_corner",
    "parameters_as_lists",
]
