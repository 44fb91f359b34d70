"""The layout's import rules at run time. The static rules (which package may import which, imports inside
functions included) are import-linter's contracts in pyproject.toml, run by `make test`; what they cannot see
is what an import *loads*: importing any module of a Mitsuba-free stage, or the command line, must not start
Mitsuba or Dr.Jit (both are slow to load, and a bad libLLVM aborts the process)."""

import pkgutil
import subprocess
import sys

import pytest

MITSUBA_FREE = ("catalog", "configuration", "ingest", "calib", "compare", "web")


def modules_of(package: str) -> list[str]:
    module = __import__(package)
    return [package] + [info.name for info in pkgutil.walk_packages(module.__path__, prefix=f"{package}.")]


def loaded_after(statement: str) -> set[str]:
    code = f"import sys; {statement}; print(' '.join(sorted(sys.modules)))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return set(result.stdout.split())


@pytest.mark.parametrize("package", MITSUBA_FREE)
def test_importing_every_module_of_a_mitsuba_free_stage_loads_no_mitsuba(package):
    modules = modules_of(package)
    assert len(modules) > 1, f"{package}: no modules found"
    loaded = loaded_after("; ".join(f"import {name}" for name in modules))
    assert not {"mitsuba", "drjit"} & loaded


def test_the_command_line_and_the_model_registry_load_no_mitsuba():
    loaded = loaded_after("import swatchlab.cli, render_backend.models.registry, render_backend.settings")
    assert not {"mitsuba", "drjit"} & loaded


def test_the_import_contracts_cover_every_top_level_package():
    """A new top-level package must be named in the contracts, or nothing checks its imports."""
    import tomllib
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    config = tomllib.loads((root / "pyproject.toml").read_text())
    listed = set(config["tool"]["importlinter"]["root_packages"])
    packages = {p.parent.name for p in root.glob("*/__init__.py")} - {"tests", "benchmarks"}
    assert packages == listed
