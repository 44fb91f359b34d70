"""`configuration.apparatus_layout`: the gonioreflectometer's stratified layout of shots that the truth-recovery
benchmark and the demo session share."""

import itertools
import math

import pytest

from configuration.apparatus_layout import (
    BACK_LIT_ELEVATIONS_DEG,
    FRONT_LIT_ELEVATIONS_DEG,
    ApparatusShot,
    direction,
    gonioreflectometer_layout,
)


@pytest.mark.parametrize(("azimuth", "elevation"), [(0.0, 0.0), (90.0, 30.0), (225.0, -60.0), (10.0, 89.9)])
def test_direction_is_a_unit_vector_at_its_angles(azimuth, elevation):
    x, y, z = direction(azimuth, elevation, 0.6)
    assert math.hypot(x, y, z) == pytest.approx(0.6)
    assert math.degrees(math.asin(z / 0.6)) == pytest.approx(elevation)
    if elevation < 89:
        assert math.degrees(math.atan2(y, x)) % 360 == pytest.approx(azimuth)


def test_each_split_fills_both_bands_in_equal_solid_angle_and_takes_every_camera_in_turn():
    layout = gonioreflectometer_layout(8, 8, (54.462, 30.0))
    for split, shots in layout.items():
        front = [shot for shot in shots if not shot.back_lit]
        back = [shot for shot in shots if shot.back_lit]
        assert (len(front), len(back)) == (5, 3), split
        assert all(FRONT_LIT_ELEVATIONS_DEG[1] < s.light_elevation_deg < FRONT_LIT_ELEVATIONS_DEG[0] for s in front)
        assert all(BACK_LIT_ELEVATIONS_DEG[1] < s.light_elevation_deg < BACK_LIT_ELEVATIONS_DEG[0] for s in back)
        # stratified in sin(elevation): the strata's midpoints, each band's strata of equal solid angle
        sines = [math.sin(math.radians(s.light_elevation_deg)) for s in front]
        steps = [a - b for a, b in itertools.pairwise(sines)]
        assert max(steps) - min(steps) < 1e-4
        assert min(s.light_elevation_deg for s in front) < 20.0  # a grazing light in every split
        assert [s.camera_elevation_deg for s in shots] == [54.462, 30.0] * 4
    assert not {(s.light_azimuth_deg, s.light_elevation_deg) for s in layout["fit"]} & {
        (s.light_azimuth_deg, s.light_elevation_deg) for s in layout["holdout"]
    }


def test_a_shot_puts_its_light_at_its_angles():
    shot = ApparatusShot(camera_elevation_deg=60.0, light_azimuth_deg=90.0, light_elevation_deg=-30.0)
    assert shot.back_lit
    assert shot.light_position(2.0) == pytest.approx((0.0, math.sqrt(3.0), -1.0))


@pytest.mark.parametrize(("fit", "holdout", "cameras", "message"), [
    (1, 8, (60.0,), "fit shots 1"), (8, 0, (60.0,), "holdout shots 0"),
    (8, 8, (), "camera elevations"), (8, 8, (90.0,), "camera elevations"), (8, 8, (-5.0,), "camera elevations"),
])  # fmt: skip
def test_the_layout_refuses_what_it_cannot_lay_out(fit, holdout, cameras, message):
    with pytest.raises(ValueError, match=message):
        gonioreflectometer_layout(fit, holdout, cameras)
