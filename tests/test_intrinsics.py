"""Lens intrinsics and distortion: OpenCV's calibration of synthesised checkerboards recovers the lens they were
drawn through; photographs are undistorted at ingest back to the pinhole; renders use the principal point."""

import dataclasses
import math

import numpy as np
import pytest
from conftest import SessionFolder, base_manifest, capture, run_cli, to_toml

from calib.intrinsics import (
    IntrinsicsError,
    calibrate_intrinsics,
    calibrate_intrinsics_from_files,
    parse_pattern,
)
from configuration import Camera, CameraIntrinsics, ChartPlacement, Configuration, Light, Spectrum
from ingest.manifest import ManifestError, parse_session
from ingest.raw_decode import LinearImage
from ingest.undistortion import undistort_linear_image, undistortion_maps

SIZE = (640, 480)
# A mild lens: barrel distortion, a principal point off centre, pixels 0.3% taller than wide.
LENS = CameraIntrinsics(fx=560.0, fy=561.5, cx=331.2, cy=228.7, width_px=640, height_px=480, k1=-0.12, k2=0.05,
                        p1=0.0008, p2=-0.0005, k3=0.0)  # fmt: skip
PATTERN = (9, 6)
SQUARE_M = 0.02
SUPERSAMPLE = 4
# The boards' poses: (rotation vector, translation in metres of the board's first corner), into each corner of the
# frame and across its middle, tilted: calibration pins k1 k2 k3 apart only where the corners are seen.
POSES = [
    ((0.0, 0.0, 0.0), (-0.09, -0.06, 0.38)),
    ((0.3, 0.0, 0.0), (-0.184, -0.145, 0.38)),
    ((-0.3, 0.2, 0.0), (-0.003, -0.132, 0.38)),
    ((0.2, -0.3, 0.1), (-0.2, 0.04, 0.4)),
    ((-0.2, -0.2, -0.1), (0.03, 0.04, 0.38)),
    ((0.0, 0.4, 0.0), (-0.07, -0.05, 0.37)),
    ((0.25, 0.25, -0.2), (-0.06, -0.08, 0.42)),
    ((0.0, 0.0, 0.5), (-0.04, -0.11, 0.36)),
    ((0.1, 0.1, 0.0), (-0.26, -0.06, 0.45)),
    ((-0.1, 0.1, 0.0), (0.055, -0.06, 0.45)),
]


def draw_checkerboard(lens: CameraIntrinsics, rvec, tvec, size=SIZE) -> np.ndarray:
    """An 8-bit grey photograph of a checkerboard (PATTERN inner corners, SQUARE_M squares, a white margin of a
    square) through `lens`: each square's outline, finely subdivided, projected with cv2.projectPoints and the
    lens's distortion, filled at 4x and box-filtered down (anti-aliased edges)."""
    import cv2

    width, height = size[0] * SUPERSAMPLE, size[1] * SUPERSAMPLE
    matrix = lens.lens_matrix((width, height))
    canvas = np.full((height, width), 40, np.uint8)  # the room around the board
    steps = np.linspace(0.0, 1.0, 17)[:-1]

    def outline(x0, y0, x1, y1):
        corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        points = [
            np.add(a, np.multiply(np.subtract(b, a), t))
            for a, b in zip(corners, corners[1:] + corners[:1], strict=True)
            for t in steps
        ]
        board = np.column_stack([np.array(points) * SQUARE_M, np.zeros(len(points))])
        projected, _ = cv2.projectPoints(board, np.array(rvec, float), np.array(tvec, float), matrix, lens.distortion)
        return np.round(projected.reshape(-1, 2) * 16).astype(np.int32)

    columns, rows = PATTERN[0] + 1, PATTERN[1] + 1
    cv2.fillPoly(canvas, [outline(-2, -2, columns, rows)], 235, lineType=cv2.LINE_8, shift=4)
    for row in range(-1, rows - 1):
        for col in range(-1, columns - 1):
            if (row + col) % 2 == 0:
                cv2.fillPoly(canvas, [outline(col, row, col + 1, row + 1)], 20, lineType=cv2.LINE_8, shift=4)
    return cv2.resize(canvas, size, interpolation=cv2.INTER_AREA)


@pytest.fixture(scope="module")
def checkerboards():
    return {f"board_{i}.png": draw_checkerboard(LENS, rvec, tvec) for i, (rvec, tvec) in enumerate(POSES)}


def test_calibration_recovers_the_lens_the_boards_were_drawn_through(checkerboards):
    result = calibrate_intrinsics(checkerboards, PATTERN, SQUARE_M)
    lens = result.intrinsics
    assert not result.skipped and len(result.per_shot_rms_px) == len(POSES)
    assert (lens.width_px, lens.height_px) == SIZE
    assert lens.fx == pytest.approx(LENS.fx, rel=0.005) and lens.fy == pytest.approx(LENS.fy, rel=0.005)
    assert lens.cx == pytest.approx(LENS.cx, abs=1.5) and lens.cy == pytest.approx(LENS.cy, abs=1.5)
    assert lens.k1 == pytest.approx(LENS.k1, abs=0.01)
    # Where it matters, the whole model agrees: the undistortion maps differ by a small part of a pixel.
    true_x, true_y = undistortion_maps(LENS, SIZE)
    got_x, got_y = undistortion_maps(lens, SIZE)
    assert np.percentile(np.hypot(true_x - got_x, true_y - got_y)[40:-40, 40:-40], 95) < 0.3
    assert result.rms_px < 0.1  # anti-aliased synthetic corners: cornerSubPix is near exact
    lines = result.manifest_lines()
    assert lines[0] == "[camera.intrinsics]" and "width_px = 640" in lines and "height_px = 480" in lines


def test_no_distortion_gives_no_distortion(checkerboards):
    pinhole = dataclasses.replace(LENS, fy=LENS.fx, k1=0.0, k2=0.0, p1=0.0, p2=0.0)
    boards = {f"{i}.png": draw_checkerboard(pinhole, rvec, tvec) for i, (rvec, tvec) in enumerate(POSES[:5])}
    lens = calibrate_intrinsics(boards, PATTERN, SQUARE_M).intrinsics
    assert abs(lens.k1) < 0.01 and abs(lens.p1) < 1e-3 and abs(lens.p2) < 1e-3
    assert lens.fx == pytest.approx(pinhole.fx, rel=0.005)


def test_too_few_boards_and_bad_patterns_are_refused(checkerboards):
    blank = {name: np.full((480, 640), 128, np.uint8) for name in ("a.png", "b.png", "c.png")}
    with pytest.raises(IntrinsicsError, match="found in 0 of 3 shots"):
        calibrate_intrinsics(blank, PATTERN, SQUARE_M)
    with pytest.raises(IntrinsicsError, match="found in 0 of 2"):
        calibrate_intrinsics(dict(list(checkerboards.items())[:2]), (7, 4), SQUARE_M)
    with pytest.raises(IntrinsicsError, match="differ in size"):
        calibrate_intrinsics({"a": np.zeros((480, 640), np.uint8), "b": np.zeros((240, 320), np.uint8)}, PATTERN,
                             SQUARE_M)  # fmt: skip
    for text in ("9by6", "2x6", "x"):
        with pytest.raises(IntrinsicsError, match="pattern"):
            parse_pattern(text)
    assert parse_pattern("9x6") == (9, 6)


@pytest.mark.slow
def test_intrinsics_command_reads_png_tiff_and_dng_and_prints_manifest_lines(checkerboards, tmp_path):
    import cv2

    from ingest.dng_writer import write_dng
    from ingest.synthetic_capture import mosaic_from_linear

    paths = []
    for index, (name, board) in enumerate(checkerboards.items()):
        if index % 3 == 0:
            path = tmp_path / name.replace(".png", ".tif")
            cv2.imwrite(str(path), (board.astype(np.uint16) * 257))  # a 16-bit TIFF
        elif index % 3 == 1:
            path = tmp_path / name.replace(".png", ".dng")  # linear raw: the display values undone
            linear = (board / 255.0) ** 2.2
            write_dng(path, mosaic_from_linear(np.repeat(linear[..., None], 3, axis=2), gain=0.8 * (16383 - 512)))
        else:
            path = tmp_path / name
            cv2.imwrite(str(path), board)
        paths.append(path)
    (tmp_path / "empty.png").write_bytes(b"")
    result = run_cli("intrinsics", *map(str, paths), "--pattern", "9x6", "--square-mm", "20")
    assert result.returncode == 0, result.stderr
    assert "RMS reprojection error" in result.stdout and "[camera.intrinsics]" in result.stdout
    lines = result.stdout[result.stdout.index("[camera.intrinsics]") :].strip().splitlines()
    # The printed lines are a valid manifest table that gives back the calibrated lens.
    manifest = base_manifest(shots=[{"file": "a.dng", "role": "sample", "material": "silk", "split": "fit"}])
    del manifest["camera"]["fov_deg"]
    text = to_toml(manifest).replace("\n[light]", "\n" + "\n".join(lines) + "\n\n[light]")
    lens = parse_session(text.encode(), tmp_path).shots[0].configuration.camera.intrinsics
    expected = calibrate_intrinsics_from_files(paths, PATTERN, SQUARE_M).intrinsics
    assert lens.fx == pytest.approx(expected.fx, abs=1e-3) and lens.k1 == pytest.approx(expected.k1, rel=1e-4)
    assert lens.fx == pytest.approx(LENS.fx, rel=0.01) and lens.cx == pytest.approx(LENS.cx, abs=2.0)
    bad = run_cli("intrinsics", str(tmp_path / "empty.png"), str(paths[0]), "--pattern", "9x6", "--square-mm", "20")
    assert bad.returncode == 1 and "empty.png" in bad.stderr and "not an image" in bad.stderr


def smooth_scene(size=SIZE) -> np.ndarray:
    """A smooth linear RGB image (no detail finer than about 20 px): interpolation is near exact on it."""
    width, height = size
    y, x = np.mgrid[0:height, 0:width] + 0.5
    return np.stack([0.3 + 0.2 * np.sin(x / 23.0) * np.cos(y / 31.0), 0.2 + 0.1 * np.cos((x + y) / 37.0),
                     0.1 + 0.05 * x / width + 0.05 * y / height], axis=-1).astype(np.float32)  # fmt: skip


def distort(undistorted: np.ndarray, lens: CameraIntrinsics) -> np.ndarray:
    """What `lens` photographs of a pinhole image (the pinhole of `undistorted_matrix`): each photograph pixel
    from where its ray lands in the pinhole image, by OpenCV's iterative cv2.undistortPoints (independent of
    the forward model the undistortion maps use)."""
    import cv2

    height, width = undistorted.shape[:2]
    y, x = np.mgrid[0:height, 0:width].astype(np.float64)
    points = np.column_stack([x.ravel(), y.ravel()])[:, None, :]
    ideal = cv2.undistortPoints(points, lens.lens_matrix((width, height)), lens.distortion,
                                P=lens.undistorted_matrix((width, height)),
                                criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-9))  # fmt: skip
    map_x, map_y = (ideal[:, 0, k].reshape(height, width).astype(np.float32) for k in (0, 1))
    return cv2.remap(undistorted, map_x, map_y, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)


def test_undistortion_recovers_the_pinhole_image_within_interpolation_error():
    original = smooth_scene()
    photographed = distort(original, LENS)
    restored = undistort_linear_image(LinearImage(photographed, np.zeros(original.shape[:2], bool)), LENS)
    assert not restored.clipped.any()  # a barrel lens sees beyond the pinhole's frame: every pixel has a source
    # Bilinear interpolation of this scene (|f''| <= 0.2/23^2 per px^2): h^2/8 |f''| <= 7e-5 per axis, plus
    # OpenCV's 1/32 px quantisation of the map (gradient <= 0.2/23 per px: 1.4e-4) and the bicubic resampling
    # that made the photograph; measured max 4.2e-4, mean 7e-5, on a scene spanning 0.4. The outermost pixels
    # are left out: there the photograph was made from reflected borders.
    error = np.abs(restored.rgb - original)[2:-2, 2:-2]
    assert error.max() < 6e-4 and float(np.mean(error)) < 1e-4, (error.max(), error.mean())
    assert float(np.abs(photographed - original).mean()) > 100 * float(np.mean(error))  # the lens did distort
    # Linear in the image: undistorting twice the light gives twice the values.
    doubled = undistort_linear_image(LinearImage(2 * photographed, np.zeros(original.shape[:2], bool)), LENS)
    np.testing.assert_allclose(doubled.rgb, 2 * restored.rgb, rtol=1e-6, atol=1e-7)


def test_the_clip_mask_is_remapped_conservatively():
    clipped = np.zeros(SIZE[::-1], bool)
    clipped[200:203, 300:303] = True
    image = LinearImage(np.ones((*SIZE[::-1], 3), np.float32), clipped)
    restored = undistort_linear_image(image, LENS)
    map_x, map_y = undistortion_maps(LENS, SIZE)
    # Every output pixel that draws on a clipped pixel (its 2 x 2 source block) is clipped.
    x0, y0 = np.floor(map_x).astype(int), np.floor(map_y).astype(int)
    touches = np.zeros_like(clipped)
    for dy in (0, 1):
        for dx in (0, 1):
            inside = (y0 + dy >= 0) & (y0 + dy < SIZE[1]) & (x0 + dx >= 0) & (x0 + dx < SIZE[0])
            touches |= inside & clipped[np.clip(y0 + dy, 0, SIZE[1] - 1), np.clip(x0 + dx, 0, SIZE[0] - 1)]
    assert touches.sum() >= 9 and np.all(restored.clipped[touches])
    near = restored.clipped[150:250, 250:350]
    assert near.sum() <= 4 * 4 + 8  # only the block's own neighbourhood, not a blur
    # An undistorted lens (fx = fy, no coefficients) leaves the image alone: not resampled.
    pinhole = dataclasses.replace(LENS, fy=LENS.fx, k1=0.0, k2=0.0, p1=0.0, p2=0.0)
    assert undistort_linear_image(image, pinhole) is image


@pytest.mark.parametrize(("field", "value", "message"), [
    ("fx", -560.0, "camera.intrinsics.fx: expected a number in (0.0, inf]"),
    ("cx", 700.0, "principal point (700.0, 228.7) lies off the 640 x 480 sensor"),
    ("fy", 2000.0, "a pixel aspect outside [0.5, 2]"),
    ("width_px", 0, "camera.intrinsics.width_px: expected a number in [1.0, inf]"),
])  # fmt: skip
def test_intrinsics_that_make_no_sense_are_refused_by_field(tmp_path, field, value, message):
    manifest = base_manifest(shots=[{"file": "a.dng", "role": "sample", "material": "silk", "split": "fit"}])
    del manifest["camera"]["fov_deg"]
    manifest["camera"]["intrinsics"] = {**dataclasses.asdict(LENS), field: value}
    with pytest.raises(ManifestError) as raised:
        parse_session(to_toml(manifest).encode(), tmp_path)
    assert message in str(raised.value), str(raised.value)


def test_a_configuration_with_intrinsics_survives_the_catalogue_and_without_keeps_its_keys():
    camera = Camera((0.0, -0.3, 0.3), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), LENS.fov_deg(), intrinsics=LENS)
    configuration = Configuration(camera=camera, light=Light((0.2, 0.0, 0.4), Spectrum("d65")))
    assert Configuration.from_dict(configuration.to_dict()) == configuration
    plain = dataclasses.replace(configuration, camera=dataclasses.replace(camera, intrinsics=None))
    assert "intrinsics" not in plain.to_dict()["camera"]  # render jobs keyed before intrinsics existed stay
    assert Configuration.from_dict(plain.to_dict()) == plain


def test_the_pinhole_matrix_scales_with_the_resolution_and_keeps_pixel_corners():
    half = LENS.lens_matrix((320, 240))
    assert half[0, 0] == pytest.approx(LENS.fx / 2) and half[0, 2] == pytest.approx((LENS.cx + 0.5) / 2 - 0.5)
    pinhole = LENS.undistorted_matrix(SIZE)
    assert pinhole[1, 1] == pinhole[0, 0] == LENS.fx and pinhole[0, 2] == LENS.cx and pinhole[1, 2] == LENS.cy
    camera = Camera((0.0, -0.3, 0.3), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 40.0)
    centred = camera.pinhole_matrix(SIZE)
    assert centred[0, 2] == 319.5 and centred[0, 0] == pytest.approx(320 / math.tan(math.radians(20)))


def chart_configuration(intrinsics=None) -> Configuration:
    return Configuration(
        camera=Camera((0.03, -0.3, 0.45), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 45.0, intrinsics=intrinsics),
        light=Light((0.1, -0.2, 0.5), Spectrum("d65"), 0.3),
        chart=ChartPlacement((0.005, 0.0, 0.0), 10.0, (0.2794, 0.2159), "BabelColor Average"),
    )


def test_projection_is_mitsubas_sensor_with_the_principal_point():
    """`project_points` and Mitsuba's perspective sensor (as `perspective_sensor` sets it up) agree to 1e-3 px
    with a principal point off centre."""
    import drjit as dr

    from render_backend.chart_scene import patch_corners_world, project_points
    from render_backend.mitsuba_setup import load_mitsuba
    from render_backend.scene import perspective_sensor

    mi = load_mitsuba(spectral=True)
    resolution = (64, 48)
    lens = CameraIntrinsics(fx=70.0, fy=70.0, cx=40.3, cy=19.2, width_px=64, height_px=48)
    configuration = chart_configuration(lens)
    sensor = mi.load_dict(perspective_sensor(mi, configuration.camera, resolution, spp=1, length=float,
                                             film={"type": "hdrfilm", "width": 64, "height": 48}))  # fmt: skip
    points = patch_corners_world(configuration).reshape(-1, 3)
    interaction = dr.zeros(mi.Interaction3f, len(points))
    interaction.p = mi.Point3f(points.T.astype(np.float32))
    direction, _ = sensor.sample_direction(interaction, mi.Point2f(0.5, 0.5))
    np.testing.assert_allclose(project_points(configuration, resolution, points), np.array(direction.uv).T, atol=1e-3)


@pytest.mark.slow
def test_a_render_with_the_principal_point_moved_is_shifted_by_as_many_pixels():
    from calib.reference_chart import render_reference

    resolution, shift = (64, 48), 5
    focal = 32 / math.tan(math.radians(22.5))  # the 45 degree view of chart_configuration
    centred = CameraIntrinsics(fx=focal, fy=focal, cx=31.5, cy=23.5, width_px=64, height_px=48)
    moved = dataclasses.replace(centred, cx=31.5 + shift, cy=23.5 - 2)
    base = render_reference(chart_configuration(centred), resolution, spp=16).image
    shifted = render_reference(chart_configuration(moved), resolution, spp=16).image
    # The pinhole with the centred principal point renders as the field of view does (the same rays).
    plain = render_reference(chart_configuration(), resolution, spp=16).image
    np.testing.assert_allclose(base, plain, atol=1e-5)

    def mismatch(dx, dy):  # the shifted render against the base moved right by dx and up by dy pixels
        return float(np.abs(shifted[: resolution[1] - dy, dx:] - base[dy:, : resolution[0] - dx]).mean())

    # Moving the principal point by (+5, -2) px moves the picture by exactly that: of the shifts around it, that
    # one matches best, by far (what is left is the renders' edge noise at 16 spp; measured 0.0025 against
    # 0.0070 for the nearest other).
    shifts = {(dx, dy): mismatch(dx, dy) for dx in (shift - 1, shift, shift + 1) for dy in (1, 2, 3)}
    best = sorted(shifts, key=shifts.get)
    assert best[0] == (shift, 2) and shifts[best[0]] < 0.5 * shifts[best[1]], shifts


@pytest.mark.slow
def test_ingest_undistorts_photographs_through_the_manifest_lens(tmp_path):
    """The same DNG ingested as a shot with and without [camera.intrinsics]: the first is the second undistorted
    (full demosaic), named in its recipe; the half demosaic scales the intrinsics."""
    from catalog import Workspace

    root = tmp_path / "session"
    root.mkdir()
    camera = {"position": [0.0, -0.3, 0.3], "target": [0.0, 0.0, 0.0], "up": [0.0, 0.0, 1.0]}
    folder = SessionFolder(root=root, manifest=base_manifest(camera={**camera, "fov_deg": 20.0}))
    scene = smooth_scene((96, 64))
    # Pincushion (k1 > 0): the pinhole frame's corners lie beyond what the lens saw, and are masked.
    lens = CameraIntrinsics(fx=90.0, fy=90.3, cx=49.0, cy=31.0, width_px=96, height_px=64, k1=0.1)
    for file in ("plain.dng", "lens.dng"):
        folder.add_dng(file, mosaic=capture(scene))
    folder.manifest["shots"][1]["camera"] = {"intrinsics": dataclasses.asdict(lens)}
    folder.write()
    for demosaic in ("full", "half"):
        workspace_dir = tmp_path / f"workspace-{demosaic}"
        result = run_cli("ingest", str(root), "--workspace", str(workspace_dir), "--demosaic", demosaic)
        assert result.returncode == 0, result.stderr
        with Workspace(workspace_dir) as workspace:
            rows = {row.file: row for row in workspace.images.of_session("test-session")}
            plain, undistorted = rows["plain.dng"], rows["lens.dng"]
            recipe = workspace.images.get(undistorted.image_id).recipe
            assert recipe["undistortion"]["k1"] == 0.1
            assert "undistortion" not in workspace.images.get(plain.image_id).recipe
            image = workspace.objects.get(plain.object_sha256)["RGB"]
            expected = undistort_linear_image(LinearImage(image, np.zeros(image.shape[:2], bool)), lens)
            got = workspace.objects.get(undistorted.object_sha256)["RGB"]
            assert got.shape == image.shape == ((64, 96, 3) if demosaic == "full" else (32, 48, 3))
            np.testing.assert_allclose(got, expected.rgb, atol=1e-6)
            if undistorted.mask_sha256 is None:  # no pixel clipped: no mask stored
                assert not expected.clipped.any()
            else:
                np.testing.assert_array_equal(workspace.objects.get(undistorted.mask_sha256)["Y"] > 0, expected.clipped)
            assert undistorted.configuration.camera.intrinsics == lens
            middle = (got.shape[0] // 2, got.shape[1] // 2)
            assert expected.clipped[0, 0] and expected.clipped[-1, -1] and not expected.clipped[middle]


def test_the_sample_region_moves_with_the_principal_point():
    """The pixels a fit and a comparison use follow the pinhole renders use: cx + 5 px moves them 5 px right."""
    from configuration import SamplePlacement
    from configuration.sample_region import sample_region_mask

    focal = 48 / math.tan(math.radians(10.0))
    centred = CameraIntrinsics(fx=focal, fy=focal, cx=47.5, cy=31.5, width_px=96, height_px=64)
    masks = {}
    for name, lens in (("centred", centred), ("moved", dataclasses.replace(centred, cx=52.5))):
        camera = Camera((0.01, -0.12, 0.1), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), lens.fov_deg(), intrinsics=lens)
        configuration = Configuration(camera=camera, light=Light((0.0, 0.0, 1.0), Spectrum("d65")),
                                      sample=SamplePlacement((0.02, 0.02), 10.0))  # fmt: skip
        masks[name] = sample_region_mask(configuration, (96, 64))
    assert 0.1 < masks["centred"].mean() < 0.9  # the sample's edge is in view
    np.testing.assert_array_equal(masks["moved"][:, 5:], masks["centred"][:, :-5])
