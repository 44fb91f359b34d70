"""The layout's one-way imports: ingest never pulls in Mitsuba; the render stage never the catalogue."""

import subprocess
import sys

import pytest


def modules_after(statement: str) -> set[str]:
    code = f"import sys; {statement}; print(' '.join(sorted(sys.modules)))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return set(result.stdout.split())


@pytest.mark.parametrize("package", ["catalog", "configuration", "ingest", "calib", "compare", "swatchlab.cli"])
def test_importing_a_stage_does_not_import_mitsuba(package):
    loaded = modules_after(f"import {package}")
    assert not {"mitsuba", "drjit"} & loaded


def test_the_render_stage_never_imports_the_catalogue():
    loaded = modules_after(
        "import render_backend.render, render_backend.plugins.fiber_bcsdf, render_backend.chart_scene, "
        "render_backend.geometry.fabric_geometry, fit.rescaling, fit.fitting, "
        "fit.synthetic_targets, render_backend.models.registry, render_backend.geometry.voxel_grid, "
        "render_backend.models.microflake, render_backend.plugins.sggx_phase"
    )
    assert not {"catalog", "ingest", "calib", "swatchlab"} & {name.split(".")[0] for name in loaded}


def test_compare_needs_neither_the_renderer_nor_calibration():
    loaded = modules_after("import compare, compare.metrics, compare.error_images, compare.alignment")
    assert not {"render_backend", "calib", "ingest", "swatchlab", "mitsuba"} & {name.split(".")[0] for name in loaded}
