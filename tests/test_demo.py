"""`make demo`'s command: the built-in session is written deterministically and ingests cleanly."""

import hashlib
import json

from conftest import run_cli

from ingest import load_session
from swatchlab.demo_session import write_demo_session


def _digest(folder) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_demo_session_is_valid_and_deterministic(tmp_path):
    first = write_demo_session(tmp_path / "a")
    second = write_demo_session(tmp_path / "b")
    assert _digest(first) == _digest(second)
    session = load_session(first)
    roles = [shot.role for shot in session.shots]
    assert roles.count("chart") == 1 and roles.count("dark") == 1
    materials = {shot.material for shot in session.shots if shot.role == "sample"}
    assert len(materials) >= 2
    assert {shot.split for shot in session.shots if shot.role == "sample"} == {"fit", "holdout"}


def test_swatchlab_demo_runs_and_says_where_everything_is(tmp_path):
    workspace = tmp_path / "ws"
    result = run_cli("demo", "--workspace", str(workspace), "--demosaic", "half")
    assert result.returncode == 0, result.stderr
    assert f"catalogue:  {workspace / 'catalog.sqlite'}" in result.stdout
    assert (workspace / "demo" / "session.toml").is_file()
    again = run_cli("demo", "--workspace", str(workspace), "--demosaic", "half", "--json")
    report = json.loads(again.stdout)
    assert {shot["status"] for shot in report["shots"]} == {"unchanged"}
    check = run_cli("check", "--workspace", str(workspace), "--rehash")
    assert check.returncode == 0 and "workspace is consistent" in check.stdout
