"""session.toml validation: a complete example parses; every fault is named by file, shot and field."""

import math

import pytest
from conftest import base_manifest, sample_shot, to_toml

from configuration import Configuration
from ingest.manifest import CHART_SIZE_M, ManifestError, load_session


def write(folder, manifest: dict):
    (folder / "session.toml").write_text(to_toml(manifest))
    return folder


def problems_of(folder, manifest: dict) -> list[str]:
    with pytest.raises(ManifestError) as caught:
        load_session(write(folder, manifest))
    return caught.value.problems


def test_complete_manifest_resolves_configurations(tmp_path):
    (tmp_path / "lamp.csv").write_text("wavelength_nm,value\n400,0.5\n500,1.0\n600,0.8\n700,0.6\n")
    manifest = base_manifest(
        materials={
            "silk": {"preset": "silk", "parameters": {"beta_r_deg": 5.0, "c_tt": [0.5, 0.4, 0.3]}},
            "cotton": {"preset": "cotton"},
        },
        shots=[
            {"file": "chart.dng", "role": "chart", "chart": {"center_m": [0.0, 0.01, 0.0], "rotation_deg": 3.0}},
            {"file": "dark.dng", "role": "dark"},
            sample_shot("a.dng", camera={"fov_deg": 30.0}),
            sample_shot(
                "b.dng",
                material="cotton",
                split="holdout",
                camera={"focal_length_mm": 50.0, "sensor_width_mm": 36.0},
                light={"position": [0.0, 0.3, 0.3], "spectrum": "lamp.csv", "intensity_w_sr": 2.5},
                sample={"rotation_deg": 45.0},
                exposure={"iso": 200},
            ),
            sample_shot("c.dng", light={"spectrum": "blackbody:3200"}),
        ],
    )
    session = load_session(write(tmp_path, manifest))
    assert session.name == "test-session"
    assert [s.role for s in session.shots] == ["chart", "dark", "sample", "sample", "sample"]
    chart, dark, a, b, c = session.shots
    assert chart.configuration.chart.size_m == CHART_SIZE_M
    assert chart.configuration.chart.center_m == (0.0, 0.01, 0.0)
    assert chart.configuration.sample is None
    assert dark.configuration is None
    assert a.configuration.camera.fov_deg == 30.0
    assert a.configuration.camera.position == (0.0, -0.3, 0.3)  # inherited from [camera]
    assert b.configuration.camera.fov_deg == pytest.approx(math.degrees(2 * math.atan(18 / 50)))
    assert b.configuration.light.spectrum.kind == "tabulated"
    assert b.configuration.light.spectrum.wavelengths_nm == (400.0, 500.0, 600.0, 700.0)
    assert b.configuration.light.intensity_w_sr == 2.5
    assert b.configuration.sample.rotation_deg == 45.0
    assert b.exposure.iso == 200 and b.exposure.exposure_s is None
    assert c.configuration.light.spectrum.kelvin == 3200.0
    assert c.configuration.light.position == (0.2, 0.0, 0.4)  # the shot overrode only the spectrum
    assert session.materials["silk"].parameters == {"beta_r_deg": 5.0, "c_tt": (0.5, 0.4, 0.3)}
    # The configuration survives the JSON round trip the catalogue and remote workers use.
    for shot in (chart, a, b, c):
        assert Configuration.from_dict(shot.configuration.to_dict()) == shot.configuration


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (lambda m: m["shots"][0].update(fov=3), "shot 1 (a.dng).fov: unknown key"),
        (lambda m: m["camera"].update(fov_deg="wide"), "camera.fov_deg: expected a number"),
        (lambda m: m["camera"].update(fov_deg=0), "camera.fov_deg: expected a number in (0.0, 179.0]"),
        (lambda m: m["shots"][0].update(role="photo"), "shot 1 (a.dng).role: expected one of chart, sample, dark"),
        (lambda m: m["shots"][0].update(material="wool"), "shot 1 (a.dng).material: 'wool' is not in [materials]"),
        (lambda m: m["shots"][0].pop("split"), "shot 1 (a.dng).split: missing (required for a sample shot"),
        (lambda m: m["shots"][0].update(split="train"), "shot 1 (a.dng).split: expected one of fit, holdout"),
        (lambda m: m["shots"][0].update(camera={"position": [0, 0]}), "shot 1 (a.dng).camera.position: expected a list of 3"),
        (lambda m: m["shots"][0].update(camera={"position": [0.0, 0.0, 0.0]}), "position and target are the same"),
        (lambda m: m["shots"][0].update(camera={"up": [0.0, 1.0, -1.0]}), "shot 1 (a.dng).camera.up: must not be parallel"),
        (
            lambda m: m["shots"][0].update(light={"spectrum": "blackbody:hot"}),
            "shot 1 (a.dng).light.spectrum: expected blackbody",
        ),
        (lambda m: m["shots"][0].update(light={"spectrum": "missing.csv"}), "spectrum file 'missing.csv' not found"),
        (
            lambda m: m["shots"][0].update(light={"intensity_w_sr": -1}),
            "shot 1 (a.dng).light.intensity_w_sr: expected a number",
        ),
        (lambda m: m["shots"][0].update(exposure={"iso": 0}), "shot 1 (a.dng).exposure.iso: expected a number"),
        (lambda m: m["shots"][0].update(chart={"rotation_deg": 1}), "shot 1 (a.dng).chart: only chart shots"),
        (lambda m: m["shots"].append(dict(m["shots"][0])), "shot 2 (a.dng).file: 'a.dng' is already shot 1"),
        (lambda m: m["shots"][0].update(file="../escape.dng"), "shot 1 (../escape.dng).file: expected a path inside"),
        (lambda m: m.pop("reference_exposure"), "reference_exposure.iso: missing (required)"),
        (
            lambda m: m["apparatus"].update(sample_size_m=[0.05, -1]),
            "apparatus.sample_size_m: expected a list of 2 positive",
        ),
        (lambda m: m["materials"].update(silk={"preset": "denim"}), "materials.silk.preset: expected one of fleece"),
        (
            lambda m: m["materials"].update(silk={"preset": "silk", "parameters": {"beta_tt_deg": 5.0}}),
            "materials.silk.parameters.beta_tt_deg: expected a number in [10.0, 45.0]",
        ),
        (
            lambda m: m["materials"].update(silk={"preset": "silk", "parameters": {"c_r": [0.5, 0.5, 1.5]}}),
            "materials.silk.parameters.c_r: expected 3 values in [0.001, 0.999]",
        ),
        (
            lambda m: m["camera"].update(focal_length_mm=50.0),
            "give fov_deg, or focal_length_mm with sensor_width_mm, not both",
        ),
        (lambda m: m.update(shots=[]), "shots: expected at least one [[shots]] entry"),
        (lambda m: m.update(colour="red"), "colour: unknown key"),
    ],
)
def test_each_fault_is_named(tmp_path, change, expected):
    manifest = base_manifest(shots=[sample_shot("a.dng")])
    change(manifest)
    problems = problems_of(tmp_path, manifest)
    assert any(expected in p for p in problems), problems


def test_all_problems_are_reported_at_once_with_the_manifest_path(tmp_path):
    manifest = base_manifest(shots=[sample_shot("a.dng", role="sample", split="x"), {"file": "b.dng", "role": "?"}])
    manifest["camera"]["fov_deg"] = -5
    with pytest.raises(ManifestError) as caught:
        load_session(write(tmp_path, manifest))
    text = str(caught.value)
    assert str(tmp_path / "session.toml") in text
    assert "shot 1 (a.dng).split" in text and "shot 2 (b.dng).role" in text and "camera.fov_deg" in text
    # A fault in the session-wide [camera] is reported once, not once per shot.
    assert sum("camera.fov_deg" in p for p in caught.value.problems) == 1


def test_missing_and_malformed_manifests(tmp_path):
    with pytest.raises(ManifestError, match="not found"):
        load_session(tmp_path)
    (tmp_path / "session.toml").write_text("name = [unclosed")
    with pytest.raises(ManifestError, match="not valid TOML"):
        load_session(tmp_path)
    with pytest.raises(ManifestError, match="does not exist"):
        load_session(tmp_path / "nowhere")


def test_bad_spectrum_csv_is_named_with_its_line(tmp_path):
    (tmp_path / "lamp.csv").write_text("wavelength_nm,value\n400,0.5\n500,bright\n")
    manifest = base_manifest(shots=[sample_shot("a.dng", light={"spectrum": "lamp.csv"})])
    problems = problems_of(tmp_path, manifest)
    assert any("lamp.csv:3" in p for p in problems), problems
