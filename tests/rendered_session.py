"""A capture session whose photographs are renders of known fiber parameters, written as real DNGs and
ingested; with a calibration of known matrix, as `swatchlab calibrate` stores one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from conftest import BLACK, WHITE, SessionFolder, base_manifest, run_cli

from catalog import Workspace
from fit.synthetic_targets import apparatus_configuration
from ingest.dng_writer import write_dng
from ingest.synthetic_capture import mosaic_from_linear
from render_backend.render import render
from render_backend.settings import RenderSettings

PHOTO_GAIN = 0.5  # the camera records half the render's values; the calibration's matrix (2 I) undoes it


def write_rendered_session(root: Path, shots, materials: dict, truth: dict, *, fabric: str = "cotton",
                           raw_size: tuple[int, int] = (64, 48), spp: int = 256) -> Path:  # fmt: skip
    """`shots`: (file, material, split, camera elevation, light azimuth, light elevation). Every photograph
    is a render of `truth` on `fabric` at `raw_size`, ingested with --demosaic half (half the size).
    Returns the workspace folder, calibrated."""
    root.mkdir(parents=True, exist_ok=True)
    folder = SessionFolder(root=root, manifest=base_manifest(materials=materials))
    for file, material, split, *angles in shots:
        configuration = apparatus_configuration(*angles)
        photo = render(configuration, "fiber", truth, RenderSettings("preview", seed=777, spp=spp), resolution=raw_size,
                       fabric=fabric).image  # fmt: skip
        mosaic = mosaic_from_linear(photo, black_levels=BLACK, white_level=WHITE,
                                    gain=PHOTO_GAIN * (WHITE - min(BLACK)))  # fmt: skip
        write_dng(root / file, mosaic, black_levels=BLACK, white_level=WHITE)
        camera, light = configuration.camera, configuration.light
        folder.manifest["shots"].append({
            "file": file, "role": "sample", "material": material, "split": split,
            "camera": {"position": list(camera.position), "target": [0.0, 0.0, 0.0], "up": [0.0, 0.0, 1.0],
                       "fov_deg": camera.fov_deg},
            "light": {"position": list(light.position), "spectrum": "D65", "intensity_w_sr": light.intensity_w_sr},
        })  # fmt: skip
    folder.add_dng("chart.dng", shot={"file": "chart.dng", "role": "chart"})
    folder.write()
    workspace = root.parent / "workspace"
    result = run_cli("ingest", str(root), "--demosaic", "half", "--workspace", str(workspace))
    assert result.returncode == 0, result.stderr
    return workspace


def add_known_calibration(workspace: Path, session: str = "test-session") -> None:
    """A calibration as `swatchlab calibrate` stores it, with the matrix that undoes PHOTO_GAIN."""
    with Workspace(workspace) as ws:
        chart = next(row for row in ws.images.of_session(session) if row.role == "chart")
        report = {"matrix": (np.eye(3) / PHOTO_GAIN).tolist(), "anchor_index": 18, "white_residual": 0.0,
                  "delta_e": {"mean": 0.0}, "verdict": "good"}  # fmt: skip
        ws.calibrations.add(shot_id=chart.shot_id, image_id=chart.image_id, report=report, spp=1, seconds=0.0)
