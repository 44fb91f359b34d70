"""A small gallery workspace built in seconds, no Mitsuba: real DNG shots of two materials ingested as a user's
are, a calibration with a known (non-diagonal) matrix, a "render" of every shot per model that is its calibrated
photograph changed in a known way, compared by the real `compare` stage, and a fit of two models per material.

What the gallery shows of it is then computed, not typed in: the metrics are `compare`'s, the fits' errors
the renders' against the photographs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import REFERENCE, SessionFolder, base_manifest

from catalog import EvaluationRecord, FitRecord, RenderRecord, Workspace
from configuration import FIBER_PARAMETER_DOMAIN
from configuration.vocabulary import MODEL_NAMES
from ingest import IngestSettings, ingest_session, load_session
from ingest.dng_writer import DngExposure

SESSION = "gallery"
# The camera records camera RGB; render RGB = MATRIX @ camera RGB (a chart calibration would find this).
MATRIX = np.array([[1.6, -0.4, 0.1], [-0.2, 1.3, -0.1], [0.05, -0.3, 1.5]])
# How each model's "render" departs from the calibrated photograph: a gain and a blur (pixels), so the models rank.
MODEL_CHANGES = {"fiber": (0.97, 0.0), "volume-bcsdf": (0.8, 1.0), "microflake": (1.35, 2.0)}
# (file, material, split, exposure, light position)
SHOTS = (
    ("cotton_01.dng", "cotton", "fit", DngExposure(iso=100, exposure_s=0.01, f_number=8.0), (0.2, 0.0, 0.4)),
    ("cotton_02.dng", "cotton", "fit", DngExposure(iso=200, exposure_s=0.01, f_number=8.0), (0.0, 0.2, 0.4)),
    ("cotton_03.dng", "cotton", "holdout", DngExposure(iso=100, exposure_s=0.02, f_number=11.0), (-0.2, 0.0, 0.3)),
    ("silk_01.dng", "silk", "fit", DngExposure(iso=400, exposure_s=0.005, f_number=8.0), (0.2, 0.1, 0.4)),
    ("silk_02.dng", "silk", "holdout", DngExposure(iso=100, exposure_s=0.01, f_number=5.6), (0.1, -0.2, 0.5)),
)
# The fits the workspace holds: (material, model) -> parameters; cotton's fiber fit ends at beta_tt_deg's upper bound.
FITS = {
    ("cotton", "fiber"): {"c_r": [0.2, 0.18, 0.15], "beta_r_deg": 6.0, "c_tt": [0.5, 0.45, 0.4],
                          "beta_tt_deg": FIBER_PARAMETER_DOMAIN["beta_tt_deg"][1], "gamma_tt_deg": 20.0},
    ("cotton", "volume-bcsdf"): {"c_r": [0.3, 0.25, 0.2], "beta_r_deg": 4.0, "c_tt": [0.6, 0.5, 0.45],
                                 "beta_tt_deg": 25.0, "gamma_tt_deg": 12.0},
    ("silk", "fiber"): {"c_r": [0.1, 0.1, 0.12], "beta_r_deg": 2.5, "c_tt": [0.7, 0.7, FIBER_PARAMETER_DOMAIN["c_tt"][0]],
                        "beta_tt_deg": 15.0, "gamma_tt_deg": 8.0},
    ("silk", "microflake"): {"c_r": [0.1, 0.1, 0.12], "beta_r_deg": 2.5, "c_tt": [0.7, 0.7, 0.6], "beta_tt_deg": 15.0,
                             "gamma_tt_deg": 8.0, "sggx_sigma": 0.3, "albedo": [0.95, 0.9, 0.85]},
}  # fmt: skip
# What a fit stores of its own (`swatchlab.sessions.fitting._history`): its slots and those that ended at a bound.
# Cotton's fits stored none (as before fits said so): the gallery measures their bounds against the domain.
HISTORIES = {
    ("silk", "fiber"): {"labels": ["c_r[r]", "c_r[g]", "c_r[b]", "beta_r_deg", "c_tt[r]", "c_tt[g]", "c_tt[b]",
                                   "beta_tt_deg", "gamma_tt_deg"], "at_bound": {"c_tt[b]": "lower"},
                        "warnings": ["c_tt[b] ended at its lower bound"]},
    ("silk", "microflake"): {"labels": ["sggx_sigma", "albedo[r]", "albedo[g]", "albedo[b]"], "at_bound": {},
                             "warnings": ["the photographs hardly constrain sggx_sigma: the gradient stayed below its"
                                          " noise"]},
}  # fmt: skip


def weave_scene(height: int, width: int, colour, period_px: float = 6.0) -> np.ndarray:
    """A plain weave's shading: two crossed sinusoids over a gentle gradient, linear RGB in (0, 0.7)."""
    y, x = np.mgrid[0:height, 0:width].astype(np.float64)
    weave = 0.55 + 0.25 * np.sin(2 * np.pi * x / period_px) * np.sin(2 * np.pi * y / period_px)
    gradient = 0.7 + 0.3 * x / width
    return np.clip(weave * gradient, 0, 1)[..., None] * np.asarray(colour, dtype=np.float64) * 0.7


def _changed(photo: np.ndarray, gain: float, blur_px: float) -> np.ndarray:
    if blur_px <= 0:
        return photo * gain
    from scipy.ndimage import gaussian_filter

    return gaussian_filter(photo, sigma=(blur_px, blur_px, 0), mode="nearest") * gain


def _render_record(row, model: str, sha: str, size: int, image: np.ndarray, parameters: dict) -> RenderRecord:
    return RenderRecord(shot_id=row.shot_id, image_id=row.image_id, model=model, parameters=parameters,
                        quality="preview", spp=4, seed=0, width=image.shape[1], height=image.shape[0], seconds=0.0,
                        noise=0.0, fibers_kept=0, control_points=0, variant="synthetic", object_sha256=sha,
                        object_bytes=size)  # fmt: skip


def build_gallery_workspace(root: Path) -> Path:
    """Write the session under `root`/session, ingest it into `root`/workspace (half demosaic), calibrate,
    render, compare and fit as the module docstring says; returns the workspace folder."""
    from swatchlab.sessions.comparison import CompareSettings, compare_session
    from swatchlab.sessions.photos import calibrated_photo

    session_dir = root / "session"
    session_dir.mkdir(parents=True)
    materials = {"cotton": {"preset": "cotton"}, "silk": {"preset": "silk"}}
    camera = {"position": [0.0, -0.12, 0.12], "target": [0.0, 0.0, 0.0], "up": [0.0, 0.0, 1.0], "fov_deg": 3.0}
    folder = SessionFolder(root=session_dir, manifest=base_manifest(name=SESSION, materials=materials, camera=camera))
    to_camera = np.linalg.inv(MATRIX)
    colours = {"cotton": (0.8, 0.55, 0.35), "silk": (0.35, 0.5, 0.8)}
    for index, (file, material, split, exposure, light) in enumerate(SHOTS):
        brightness = 0.7 + 0.1 * index  # each configuration its own photograph, so sorting has something to sort
        scene = (brightness * weave_scene(128, 192, colours[material])) @ to_camera.T  # what the camera records of it
        folder.add_dng(file, np.clip(scene, 0, None), exposure,
                       shot={"file": file, "role": "sample", "material": material, "split": split,
                             "light": {"position": list(light), "spectrum": "D65", "intensity_w_sr": 2.0}})  # fmt: skip
    folder.add_dng("chart.dng", None, REFERENCE, shot={"file": "chart.dng", "role": "chart"})
    folder.write()
    workspace_dir = root / "workspace"
    with Workspace(workspace_dir) as workspace:
        report = ingest_session(load_session(session_dir), workspace, IngestSettings(demosaic="half"))
        assert all(shot.error is None for shot in report.shots), [shot.error for shot in report.shots]
        rows = workspace.images.of_session(SESSION)
        chart = next(row for row in rows if row.role == "chart")
        workspace.calibrations.add(shot_id=chart.shot_id, image_id=chart.image_id, spp=1, seconds=0.0, report={
            "matrix": MATRIX.tolist(), "anchor_index": 18, "white_residual": 0.0, "delta_e": {"mean": 0.5},
            "verdict": "very good", "patches": []})  # fmt: skip
        samples = [row for row in rows if row.role == "sample"]
        photos = {row.shot_id: calibrated_photo(workspace, row, MATRIX) for row in samples}
        for row in samples:
            for model in MODEL_NAMES:
                gain, blur = MODEL_CHANGES[model]
                image = _changed(photos[row.shot_id][0], gain, blur).astype(np.float32)
                sha, size = workspace.objects.put({"RGB": image})
                workspace.renders.add(_render_record(row, model, sha, size, image, {}))
        compare_session(workspace, SESSION, CompareSettings())
        for (material, model), parameters in FITS.items():
            evaluations = []
            for row in (r for r in samples if r.material == material):
                photo, usable = photos[row.shot_id]
                image = _changed(photo, *MODEL_CHANGES[model]).astype(np.float32)
                sha, size = workspace.objects.put({"RGB": image})
                squared = float(((image - photo)[usable] ** 2).mean())
                mean = float(photo[usable].mean())
                evaluations.append(EvaluationRecord(render=_render_record(row, model, sha, size, image, parameters),
                                                    split=row.split, loss=squared / mean**2,
                                                    rmse=float(np.sqrt(squared)), pixels=int(usable.sum())))  # fmt: skip
            workspace.fits.add(FitRecord(session=SESSION, material=material, model=model, calibration_id=None,
                                         parameters=parameters, initial=parameters, settings={"iterations": 3},
                                         history=HISTORIES.get((material, model), {}), loss=min(e.loss for e in evaluations if e.split == "fit"),
                                         iterations=3, seconds=0.0, variant="synthetic", plot=None),
                               evaluations)  # fmt: skip
    return workspace_dir


@pytest.fixture(scope="session")
def gallery_workspace(tmp_path_factory) -> Path:
    """`build_gallery_workspace` once per test module that imports this fixture."""
    return build_gallery_workspace(tmp_path_factory.mktemp("gallery"))
