"""The length unit of Mitsuba scenes: millimetres, while everything else in swatchlab is in metres.

Mitsuba traces in float32 and offsets every spawned ray by about 1e-5 scene
units (its ray epsilon, relative to coordinates of order 1). Fabric fibers are
about 1e-5 m thick and voxels 2.5e-5 m: in metres, ray offsets are as large as
the geometry. Measured: a 0.225 mm medium slab rendered 41% too dark in metres
(0.0185 against 0.0311), while in millimetres the same slab gives the same
radiance whatever its thickness. So scenes are built in millimetres: positions
and radii times 1000, extinction (1/length) divided by 1000, and point lights'
intensities times 1000^2 (irradiance is I / d^2), which leaves every radiance
as it was.
"""

SCENE_UNITS_PER_M = 1000.0


def to_scene(length_m):
    """A length (or a numpy array of them) in scene units."""
    return length_m * SCENE_UNITS_PER_M


def intensity_to_scene(intensity):
    """A point light's intensity such that its irradiance at scene distances equals the metric one."""
    return intensity * SCENE_UNITS_PER_M**2
