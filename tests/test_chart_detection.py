"""Chart detection on real DNG chart shots (rotated, in perspective, noisy), patch sampling, verification."""

import cv2
import numpy as np
import pytest
from chart_fixtures import COLORCHECKER_SRGB8, chart_scene, srgb_to_linear
from conftest import capture

from calib import (
    WHITE_INDEX,
    ChartNotFound,
    detect_chart,
    quads_from_corners,
    sample_patches,
    verify_chart,
)
from catalog import Workspace
from ingest import IngestSettings, ingest_session, load_session
from ingest.synthetic_capture import weave_scene

TRUTH = srgb_to_linear(np.array(COLORCHECKER_SRGB8))
H, W = 480, 640


def warp(scene, corners):
    """The scene as a camera in perspective sees it: the image corners moved to `corners`."""
    source = np.float32([[0, 0], [W, 0], [W, H], [0, H]])
    homography = cv2.getPerspectiveTransform(source, np.float32(corners))
    return cv2.warpPerspective(scene.astype(np.float32), homography, (W, H), flags=cv2.INTER_AREA,
                               borderValue=(0.02, 0.02, 0.02))  # fmt: skip


VIEWS = {
    "straight": [[0, 0], [W, 0], [W, H], [0, H]],
    "perspective": [[40, 25], [W - 10, 45], [W - 50, H - 10], [5, H - 35]],
    "rotated": [[W, H], [0, H], [0, 0], [W, 0]],  # the chart upside down
    "tilted": [[70, -20], [W + 10, 60], [W - 70, H + 20], [-10, H - 60]],
}


def ingest_chart(session_folder, workspace_dir, scene, gain_scale=1.0):
    mosaic = capture(scene * gain_scale, read_noise_dn=4.0, shot_noise=True, rng=np.random.default_rng(3))
    session_folder.add_dng("chart.dng", mosaic=mosaic, shot={"file": "chart.dng", "role": "chart"})
    session_folder.write()
    with Workspace(workspace_dir) as workspace:
        report = ingest_session(load_session(session_folder.root), workspace, IngestSettings(demosaic="full"))
        image = workspace.objects.get(report.shots[0].image)["RGB"]
        row = workspace.images.of_session("test-session")[0]
        mask = workspace.objects.get(row.mask_sha256)["Y"] > 0 if row.mask_sha256 else None
    return image, mask


@pytest.mark.parametrize("view", list(VIEWS))
def test_detects_and_samples_real_chart_shots(session_folder, workspace_dir, view):
    image, mask = ingest_chart(session_folder, workspace_dir, warp(chart_scene(H, W), VIEWS[view]))
    detection = detect_chart(image)
    assert detection.source == "mcc" and detection.quads.shape == (24, 4, 2)
    samples = sample_patches(image, mask, detection)
    verify_chart(samples)
    assert not samples.excluded.any() and samples.count.min() > 50
    # The linear values are the scene's times one exposure factor, patch by patch and channel by channel
    # (within 3%, or 0.2% of the white where a channel is nearly black and demosaicing leaks into it).
    scale = np.median(samples.mean / TRUTH)
    np.testing.assert_allclose(samples.mean / scale, TRUTH, rtol=0.03, atol=0.002 * TRUTH[WHITE_INDEX].max())


def test_no_chart_is_a_clear_error():
    scene = weave_scene(H, W, (0.6, 0.5, 0.3), 30.0)
    with pytest.raises(ChartNotFound, match="corners_px"):
        detect_chart(scene.astype(np.float32))


def test_hand_placed_corners_give_the_same_patches():
    scene = chart_scene(H, W).astype(np.float32)
    automatic = sample_patches(scene, None, detect_chart(scene))
    # The demo chart's patch area, from its layout: 80% of the width, centred, 6 x 4 pitches.
    chart_w = int(W * 0.8)
    chart_h = int(chart_w * 4 / 6)
    x0, y0 = (W - chart_w) // 2, (H - chart_h) // 2
    corners = [[x0, y0], [x0 + chart_w, y0], [x0 + chart_w, y0 + chart_h], [x0, y0 + chart_h]]
    manual = sample_patches(scene, None, detect_chart(scene, corners_px=corners))
    np.testing.assert_allclose(manual.mean, automatic.mean, rtol=1e-6)
    np.testing.assert_allclose(manual.mean, TRUTH, rtol=1e-6)
    with pytest.raises(ValueError, match="4 \\[x, y\\] pairs"):
        quads_from_corners([[0, 0], [1, 1]])


def test_a_clipped_white_is_excluded_and_a_misread_chart_refused(session_folder, workspace_dir):
    # Exposed so that only the white (and nothing else) saturates.
    image, mask = ingest_chart(session_folder, workspace_dir, chart_scene(H, W), gain_scale=1.35)
    samples = sample_patches(image, mask, detect_chart(image))
    assert samples.excluded[WHITE_INDEX] and samples.clipped_fraction[WHITE_INDEX] > 0.05
    assert samples.excluded.sum() == 1
    verify_chart(samples)  # the other neutrals still darken in order
    reversed_order = detect_chart(image)
    flipped = type(reversed_order)(quads=reversed_order.quads[::-1].copy(), source="mcc")
    with pytest.raises(ChartNotFound, match="neutral row"):
        verify_chart(sample_patches(image, mask, flipped))
