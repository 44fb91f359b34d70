"""`make demo`'s command: the built-in session is written deterministically, and the whole pipeline runs on
it: ingest, calibrate, fit one material, render every model, compare, with photographs of a truth model that
none of the models is, on another fabric, framed so that the weave is resolved; and the generator of shipped
captures (`swatchlab.demo.captures`), with the noise and weave-period measurements it records."""

import hashlib
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import DEMO_FIT_STEPS, run_cli

from catalog import Workspace
from fit.settings import FitSettings
from ingest import load_session
from ingest.synthetic_capture import weave_scene
from render_backend.geometry.fabric_presets import preset
from render_backend.quality import quality_preset
from render_backend.settings import RenderSettings
from render_backend.visibility import sample_fibers
from swatchlab.demo import session as demo_session
from swatchlab.demo.captures import (
    median_relative_noise,
    redo_demo_captures,
    relative_noise,
    weave_period_px,
    write_demo_captures,
    yarn_period_px,
)
from swatchlab.demo.session import write_demo_session
from swatchlab.demo.truth import TRUTH_GEOMETRY_SEED, TruthSettings, truth_fibers


def _digest(folder) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()}


@pytest.fixture(scope="module")
def demo_shots(tmp_path_factory):
    """The demo manifest's shots, by file."""
    folder = tmp_path_factory.mktemp("manifest")
    demo_session.write_manifest(folder)
    return {shot.file: shot for shot in load_session(folder).shots}


def test_the_truth_fabric_is_another_than_the_pipeline_renders(demo_shots):
    """The pipeline renders geometry seed 0 (renders, fits); the truth another seed, shifted by a fraction of
    a yarn: no fiber of the truth lies where a render's does."""
    assert TRUTH_GEOMETRY_SEED not in (RenderSettings().geometry_seed, FitSettings().geometry_seed)
    truth = TruthSettings()
    assert all(0.1 <= u < 0.9 for u in truth.offset_fraction)
    assert truth.offset_fraction == TruthSettings().offset_fraction  # drawn from the seed: recorded, repeatable
    assert truth.to_dict("cotton")["offset_m"] == pytest.approx([u * 0.30e-3 for u in truth.offset_fraction])
    shot = demo_shots["cotton_01.dng"].configuration
    # An eighth of the shot's field (the test's fibers generate 10 times faster), the same fabric
    configuration = replace(shot, camera=replace(shot.camera, fov_deg=shot.camera.fov_deg / 8))
    resolution = (32, 24)
    quality = quality_preset("final")
    pipeline = sample_fibers(configuration, "cotton", resolution, quality, seed=0)
    same_seed = sample_fibers(configuration, "cotton", resolution, quality, seed=TRUTH_GEOMETRY_SEED)
    fibers = truth_fibers(configuration, "cotton", resolution, truth)
    assert fibers.count == same_seed.count > 100
    np.testing.assert_allclose(fibers.points[:, :2] - same_seed.points[:, :2],
                               np.broadcast_to(truth.offset_m("cotton"), same_seed.points[:, :2].shape))  # fmt: skip
    assert fibers.points.shape != pipeline.points.shape or np.abs(fibers.points - pipeline.points).max() > 1e-5
    unshifted = truth_fibers(configuration, "cotton", resolution, TruthSettings(offset_yarns=(0.0, 0.0)))
    np.testing.assert_array_equal(unshifted.points, same_seed.points)


@pytest.mark.parametrize(("changes", "message"), [({"spp": 0}, "spp 0"), ({"sampler": "sobol"}, "sampler 'sobol'"),
                                                  ({"max_depth": 1}, "max_depth 1"), ({"rr_depth": 0}, "rr_depth 0")])  # fmt: skip
def test_truth_settings_refuse_what_mitsuba_would_not_render(changes, message):
    with pytest.raises(ValueError, match=message):
        TruthSettings(**changes)


def test_the_framing_resolves_every_yarn(demo_shots):
    """Every sample shot's yarn spans at least 2.5 output pixels (`--demosaic half`): cotton's 0.30 mm about 7,
    silk's 0.12 mm about 3, from either of the camera's elevations (one distance from the sample, its position
    written to 5 decimals); the old 3 degree framing gave silk under one."""
    width = demo_session.RAW_SIZE[1]
    for file, material, *_ in demo_session.SAMPLE_SHOTS:
        period = yarn_period_px(demo_shots[file].configuration, material, width)
        assert period >= 2.5, (file, period)
        footprint = preset(material).weave.yarn_spacing_m / period
        assert footprint == pytest.approx(2 * math.hypot(0.25, 0.35) * demo_session.CAMERA.sensor.pixel_pitch_m
                                          / demo_session.FOCAL_LENGTH_M, rel=1e-5)  # fmt: skip


def test_each_material_has_eight_fit_and_eight_held_out_shots_some_back_lit_some_grazing(demo_shots):
    """Like the seed's apparatus: per material and split, 8 shots laid out as a gonioreflectometer does, 3 of them
    lit from under the sample (seen through it), the lowest light grazing, the camera at both elevations; the
    manifest puts camera and light where the layout says."""
    for material in demo_session.MATERIALS:
        for split in ("fit", "holdout"):
            shots = [layout for _, m, s, layout, _ in demo_session.SAMPLE_SHOTS if (m, s) == (material, split)]
            assert len(shots) == 8 and sum(layout.back_lit for layout in shots) == 3, (material, split)
            assert min(layout.light_elevation_deg for layout in shots if not layout.back_lit) < 20.0
            assert {layout.camera_elevation_deg for layout in shots} == set(demo_session.CAMERA_ELEVATIONS_DEG)
    assert min(demo_session.CAMERA_ELEVATIONS_DEG) <= 30.0  # a grazing view
    for file, _, _, layout, _ in demo_session.SAMPLE_SHOTS:
        configuration = demo_shots[file].configuration
        light = layout.light_position(demo_session.LIGHT_DISTANCE_M)
        assert configuration.light.position == pytest.approx(light, abs=1e-5), file
        x, y, z = configuration.camera.position
        assert math.degrees(math.asin(z / math.hypot(x, y, z))) == pytest.approx(layout.camera_elevation_deg, abs=1e-3)
        assert configuration.camera.intrinsics == demo_session.LENS  # one lens, on the arm at either height


@pytest.mark.parametrize(("iso", "f_number"), [(100, 8.0), (400, 5.6), (200, 11.0)])
def test_metering_puts_the_995th_percentile_near_the_fill_at_a_standard_shutter_time(iso, f_number):
    """A uniform scene at 0.3: the chosen shutter time is a camera's third-stop one, and the scene then fills
    EXPOSURE_FILL of the raw range at that ISO (the full well at base ISO, a quarter of it at ISO 400) to
    within a sixth of a stop; a few bright pixels above the 99.5th percentile do not move it."""
    camera = demo_session.CAMERA
    image = np.full((40, 40, 3), 0.3)
    image[0, :4] = 50.0  # 0.25 % of the pixels: glints
    exposure = demo_session.metered_exposure(image, iso, f_number)
    assert (exposure.iso, exposure.f_number) == (iso, f_number)
    assert exposure.exposure_s in demo_session.SHUTTER_TIMES_S
    electrons = 0.3 * camera.electrons_per_unit(exposure.exposure_s, f_number)
    wanted = demo_session.EXPOSURE_FILL * camera.sensor.full_well_e * min(1.0, camera.sensor.base_iso / iso)
    assert abs(math.log2(electrons / wanted)) <= 1 / 6 + 1e-9
    with pytest.raises(ValueError, match="black"):
        demo_session.metered_exposure(np.zeros((4, 4, 3)), 100, 8.0)


def test_the_bracketed_shot_is_two_stops_over_its_meter_and_its_bracket_one_and_two_under_it():
    exposure = next(e for file, *_, e in demo_session.SAMPLE_SHOTS if file == demo_session.BRACKETED)
    members = [e for _, e in demo_session.BRACKETS[demo_session.BRACKETED]]
    stops = [math.log2(exposure.exposure_s / member.exposure_s) for member in members]
    assert stops == pytest.approx([1.0, 2.0], abs=0.1)
    assert all(member.exposure_s in demo_session.SHUTTER_TIMES_S for member in members)
    assert {(m.iso, m.f_number) for m in members} == {(exposure.iso, exposure.f_number)}


def test_weave_period_is_the_spectrum_peak_of_a_known_weave():
    """`weave_scene` shades one yarn per 24 photosites: 12 output pixels, the spectrum's peak."""
    period, prominence = weave_period_px(weave_scene(96, 192, (0.5, 0.4, 0.3), 30.0))
    assert period == pytest.approx(12.0, rel=0.05) and prominence > 100
    assert weave_period_px(np.full((96, 192, 3), 0.4))[1] == 0.0
    noise = 0.4 + 0.05 * np.random.default_rng(5).standard_normal((96, 192, 1)) * np.ones(3)
    assert weave_period_px(noise)[1] < 5  # white noise: no ring stands out


def test_sensor_noise_is_the_closed_form_over_an_output_pixel():
    """Mid-grey (0.25: a fifth of the full well) at the reference exposure and base ISO: 7 800 electrons,
    shot noise 1/sqrt(7 800) per photosite, half that over the 4 of an output pixel, plus a little read noise."""
    from ingest.dng_writer import DngExposure
    from swatchlab.demo.captures import sensor_noise

    image = np.full((8, 8, 3), 0.25)
    electrons = 0.25 * 0.8 * 39000
    assert sensor_noise(image, DngExposure(100, 1 / 60, 8.0)) == pytest.approx(0.5 / math.sqrt(electrons), rel=0.01)
    # four times the ISO and a quarter of the light: twice the noise
    assert sensor_noise(image, DngExposure(400, 1 / 60, 16.0)) == pytest.approx(1.0 / math.sqrt(electrons), rel=0.02)


def test_relative_noise_is_the_noise_of_the_mean_per_output_pixel():
    """Grey noise of sigma per photosite: an output pixel (2 x 2) has sigma / 2, the mean of two renders
    sigma / (2 sqrt 2), and so does half their difference."""
    rng = np.random.default_rng(4)
    mean, sigma = 0.3, 0.06
    a, b = (mean + sigma * rng.standard_normal((400, 400, 1)) * np.ones(3) for _ in range(2))
    assert relative_noise(a, b) == pytest.approx(sigma / (2 * math.sqrt(2)) / mean, rel=0.02)
    assert median_relative_noise(a, b) == pytest.approx(sigma / (2 * math.sqrt(2)) / mean, rel=0.03)
    a[::40, ::40] = 100.0  # fireflies in 1 photosite in 1600: they carry the RMS, not the median
    assert relative_noise(a, b) > 10 * median_relative_noise(a, b)
    assert median_relative_noise(a, b) == pytest.approx(sigma / (2 * math.sqrt(2)) / (0.5 * (a + b).mean()), rel=0.05)
    with pytest.raises(ValueError, match="black"):
        relative_noise(np.zeros((4, 4, 3)), np.zeros((4, 4, 3)))


@pytest.fixture(scope="module")
def generated_captures(tmp_path_factory) -> tuple[Path, dict]:
    """The capture generator's session at 1 spp and 32 x 24 photosites (the whole session rendered twice: tens of
    seconds on 2 cores): (its folder, what write_demo_captures returned). Tests that change it work on a copy."""
    folder = tmp_path_factory.mktemp("generated")
    truth = TruthSettings(spp=1, max_depth=4, sampler="ldsampler")
    return folder, write_demo_captures(folder, truth, raw_size=(24, 32), progress=lambda _: None)


@pytest.mark.slow
def test_the_capture_generator_writes_the_session_its_settings_and_measurements(generated_captures):
    import rawpy

    tmp_path, settings = generated_captures
    on_disk = json.loads((tmp_path / "settings.json").read_text())
    assert on_disk == json.loads(json.dumps(settings))
    assert {path.name for path in tmp_path.iterdir() if path.suffix == ".dng"} == set(demo_session.capture_files())
    assert on_disk["truth"]["cotton"]["spp"] == 1 and on_disk["truth"]["silk"]["sampler"] == "ldsampler"
    assert on_disk["truth"]["cotton"]["geometry_seed"] == TRUTH_GEOMETRY_SEED
    assert on_disk["truth"]["cotton"]["offset_m"] != on_disk["truth"]["silk"]["offset_m"]  # per yarn spacing
    assert on_disk["camera"]["sensor"]["bits"] == 14 and on_disk["camera"]["lens"]["olpf_split_px"] == 1.0
    assert sum(photo["layout"]["back_lit"] for photo in on_disk["photos"].values()) == 12  # 3 + 3 a material
    for file, photo in on_disk["photos"].items():
        assert photo["spp"] == 1 and photo["render_noise"] > 0.05 and math.isfinite(photo["render_noise"])  # noisy
        assert photo["render_noise_through_optics"] < photo["render_noise"]
        # a real camera's: about 1 % at base ISO (a back-lit shot's light needs more than these 4 bounces: dark here)
        assert 0.001 < photo["sensor_noise"] < (0.5 if photo["layout"]["back_lit"] else 0.1), file
        assert photo["weave_period_px"] > 0 and photo["yarn_period_px"] > 0 and len(photo["render_seconds"]) == 2
        assert set(photo["layout"]) == {"camera_elevation_deg", "light_azimuth_deg", "light_elevation_deg", "back_lit"}
        with rawpy.imread(str(tmp_path / file)) as raw:
            assert raw.raw_image.shape == (24, 32) and raw.white_level == 16383
    assert not list(tmp_path.glob(".*tmp"))
    load_session(tmp_path)  # a valid session
    # The demo copies shipped captures byte for byte, and refuses ones made for another manifest.
    copied = write_demo_session(tmp_path / "demo", truth_spp=None, shipped=tmp_path)
    assert _digest(copied) == {name: digest for name, digest in _digest(tmp_path).items() if name != "demo"}
    (tmp_path / "session.toml").write_text((tmp_path / "session.toml").read_text().replace("fov_deg", "fov_deg ", 1))
    with pytest.raises(ValueError, match=r"not the manifest this swatchlab writes.*make_demo_captures"):
        write_demo_session(tmp_path / "again", truth_spp=None, shipped=tmp_path)
    (tmp_path / "silk_02.dng").unlink()
    demo_session.write_manifest(tmp_path)
    with pytest.raises(FileNotFoundError, match=r"silk_02\.dng missing"):
        write_demo_session(tmp_path / "again", truth_spp=None, shipped=tmp_path)


@pytest.mark.slow  # builds a rendered workspace (minutes on 2 cores); `make test` runs it
def test_demo_session_is_valid_and_deterministic(demo_run, tmp_path):
    """The demo's session is the shipped captures, byte for byte; rendered instead (`demo --truth-spp`), it is
    the same bytes every time (at 1 spp and depth 4 here: about 10 s a write)."""
    workspace, _ = demo_run
    assert _digest(workspace / "demo") == _digest(demo_session.SHIPPED_CAPTURES)
    cheap = TruthSettings(spp=1, max_depth=4)
    first = write_demo_session(tmp_path / "a", truth=cheap)
    assert _digest(first) == _digest(write_demo_session(tmp_path / "b", truth=cheap))
    session = load_session(first)
    roles = [shot.role for shot in session.shots]
    assert roles.count("chart") == 1 and roles.count("dark") == 1
    materials = {shot.material for shot in session.shots if shot.role == "sample"}
    assert len(materials) >= 2
    assert {shot.split for shot in session.shots if shot.role == "sample"} == {"fit", "holdout"}


@pytest.mark.slow  # builds a rendered workspace (minutes on 2 cores); `make test` runs it
def test_swatchlab_demo_runs_and_says_where_everything_is(demo_run):
    workspace, result = demo_run
    assert result.returncode == 0, result.stderr
    assert f"catalogue:  {workspace / 'catalog.sqlite'}" in result.stderr
    assert "[demo] ingest:" in result.stderr and "[demo] render all at preview:" in result.stderr
    stages = json.loads(result.stdout)
    assert {shot["status"] for shot in stages["ingest"]["shots"]} == {"ingested"}
    calibration = stages["calibrate"]
    assert calibration["white_residual"] <= 1e-9 and calibration["delta_e"]["mean"] <= 1.5
    # Its report PNG is where calibrate puts one by default: the workspace's reports/.
    report_png = Path(calibration["report_png"])
    assert report_png.is_file() and report_png.parent == (workspace / "reports").absolute()
    assert calibration["objective"] == "ciede2000" and calibration["constraint_warning"] is None
    assert "[demo] calibrate:" in result.stderr
    from render_backend.models.registry import MODELS

    fits = {fitted["model"]: fitted for fitted in stages["fit"]["fits"]}  # every model it renders (--model all)
    assert f"[demo] fit cotton ({', '.join(MODELS)}; {DEMO_FIT_STEPS} steps each):" in result.stderr
    assert stages["fit"]["material"] == "cotton" and list(fits) == list(MODELS)
    assert all(f["iterations"] == DEMO_FIT_STEPS and f["parameters"] != f["initial"] for f in fits.values())
    renders = stages["render"]["renders"]

    shots = len(demo_session.SAMPLE_SHOTS)  # 16 a material
    assert len(renders) == shots * len(MODELS) and {r["material"] for r in renders} == {"silk", "cotton"}
    assert {r["model"] for r in renders} == set(MODELS)
    # the fit's evaluation renders are the render stage's: catalogued under their job's key, found unchanged
    assert {r["status"] for r in renders if r["material"] == "cotton"} == {"unchanged"}
    assert {r["status"] for r in renders if r["material"] == "silk"} == {"rendered"}
    assert all(r["spp"] == 16 and r["fibers_kept"] > 0 for r in renders)
    # each model renders cotton with its own fit; silk, not fitted, with the preset's parameters
    for model, fitted in fits.items():
        assert {r["fit_id"] for r in renders if r["material"] == "cotton" and r["model"] == model} == {fitted["fit_id"]}
    assert {r["fit_id"] for r in renders if r["material"] == "silk"} == {None}
    assert "[demo] compare:" in result.stderr
    comparisons = stages["compare"]["comparisons"]
    assert len(comparisons) == shots * len(MODELS) and {c["status"] for c in comparisons} == {"compared"}
    assert {(a["material"], a["split"]) for a in stages["compare"]["aggregates"]} == {
        (m, s) for m in ("silk", "cotton") for s in ("fit", "holdout")
    }
    # The photographs are the truth model's, not any model's: no comparison is near exact, even at the yarn
    # scale (measured: at least 0.064 relative, ΔE00 2.1). The fitted material's colour is much closer than
    # the unfitted one's (fiber model, held out, after the suite's 20 steps: 6.5 against 20.1, 23 Dec).
    assert min(c["yarn_scale_error"] for c in comparisons) > 0.03 and min(c["delta_e"] for c in comparisons) > 1.0
    colour = {(a["material"], a["model"], a["split"]): a["delta_e"] for a in stages["compare"]["aggregates"]}
    assert colour["cotton", "fiber", "holdout"] < 0.5 * colour["silk", "fiber", "holdout"]
    # The weave's period (the spectrum's peak from two yarns to the pixel, along the photograph's strongest
    # direction): cotton's photographs show their yarn period, and every model's renders show the photographs'
    # (measured on `make demo`'s 16 spp renders, 23 Dec: fiber 16, Volume/BCSDF 15, microflake 14 of 16 within
    # 20 %; the radially averaged spectrum's peak, before, gave 15, 11 and 10: it took the volume models' crossings
    # for their period).
    cotton = [c for c in comparisons if c["material"] == "cotton"]
    photo_periods = [c["photo_period_px"] for c in cotton if c["photo_period_px"]]
    assert abs(float(np.median(photo_periods)) / cotton[0]["yarn_scale_px"] - 1) < 0.2
    for model in MODELS:
        renders = [c for c in cotton if c["model"] == model]
        assert sum(abs(c["render_period_px"] / c["photo_period_px"] - 1) <= 0.2 for c in renders
                   if c["render_period_px"] and c["photo_period_px"]) >= 12, model  # fmt: skip
    with Workspace(workspace) as ws:
        rows = ws.database.execute(
            "SELECT r.width, r.height, i.width, i.height, r.object_sha256 FROM renders r"
            " JOIN images i ON r.image_id = i.id"
        ).fetchall()
        # silk's renders and the fits' evaluation renders of cotton, which the render stage found unchanged
        assert len(rows) == shots * len(MODELS)
        for render_w, render_h, image_w, image_h, sha in rows:
            assert (render_w, render_h) == (image_w, image_h)  # the photograph's own pixel grid
            image = ws.objects.get(sha)["RGB"]
            assert image.shape == (image_h, image_w, 3) and np.isfinite(image).all() and image.mean() > 0
    check = run_cli("check", "--workspace", str(workspace), "--rehash")
    assert check.returncode == 0 and "workspace is consistent" in check.stdout
    # Ingest again is a no-op; a render of an unknown session says what exists.
    again = run_cli("ingest", str(workspace / "demo"), "--workspace", str(workspace), "--json", "--demosaic", "half")
    assert {shot["status"] for shot in json.loads(again.stdout)["shots"]} == {"unchanged"}
    missing = run_cli("render", "nope", "--workspace", str(workspace))
    assert missing.returncode == 1 and "no session 'nope'" in missing.stderr and "demo" in missing.stderr


def _generator_script():
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "scripts" / "make_demo_captures.py"
    spec = importlib.util.spec_from_file_location("make_demo_captures", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(("argv", "message"), [(["--spp-for", "wool=3"], "--spp-for 'wool=3'"),
                                               (["--sampler", "ldsampler", "--depth", "1"], "max_depth 1")])  # fmt: skip
def test_the_generator_script_refuses_bad_settings_before_rendering(tmp_path, capsys, argv, message):
    assert _generator_script().main([str(tmp_path / "out"), *argv]) == 2
    assert message in capsys.readouterr().err and not (tmp_path / "out").exists()


@pytest.mark.parametrize("spp", [1, 255, 256, 257, 1000, 4600])
def test_high_spp_truth_renders_go_in_passes_that_add_up(spp):
    from swatchlab.demo.truth import MAX_SPP_PER_PASS, spp_passes

    passes = spp_passes(spp)
    assert sum(passes) == spp and max(passes) <= MAX_SPP_PER_PASS and max(passes) - min(passes) <= 1
    assert len(passes) == math.ceil(spp / MAX_SPP_PER_PASS)


def test_the_spp_a_target_noise_needs_is_whole_passes_and_never_fewer():
    """`spp_for_noise` (1 / sqrt(spp) noise, passes of 256), and the captures module's doctests, which the suite's
    doctest collection (tests and calib) does not reach."""
    import doctest

    from swatchlab.demo import captures

    assert captures.spp_for_noise(0.145, 256, 0.048) == 2560  # 256 x 9.13 = 2336, up to 10 passes
    assert captures.spp_for_noise(0.1, 256, 0.05) == 1024  # exactly 4 x
    assert captures.spp_for_noise(0.04, 256, 0.05) == 256  # already under: never fewer than rendered
    assert captures.spp_for_noise(0.5, 1, 0.05) == 256  # 100 spp, rounded up to a whole pass
    for noise, spp, target in ((0.0, 256, 0.05), (0.1, 0, 0.05), (0.1, 256, 0.0)):
        with pytest.raises(ValueError, match="expected positive values"):
            captures.spp_for_noise(noise, spp, target)
    failures, tried = doctest.testmod(captures)
    assert tried >= 1 and failures == 0


@pytest.mark.slow  # two tiny spectral renders, after Mitsuba loads (seconds)
def test_the_camera_gain_of_a_back_lit_shot_is_its_front_lit_mirrors():
    """The spectral-to-camera gain is measured on a white diffuser, which a light below it leaves black: a back-lit
    shot measures it under its light mirrored above (once a back-lit shot rendered alone gave 0 / 0)."""
    from swatchlab.demo.truth import camera_gain

    shots = load_session(demo_session.SHIPPED_CAPTURES).shots
    below = next(shot.configuration for shot in shots if shot.role == "sample" and shot.configuration.back_lit)
    x, y, z = below.light.position
    above = replace(below, light=replace(below.light, position=(x, y, -z)))
    gain_below, gain_above = camera_gain(below, spp=16), camera_gain(above, spp=16)
    assert z < 0 and np.isfinite(gain_below).all() and (gain_below > 0).all()
    np.testing.assert_allclose(gain_below, gain_above, rtol=1e-12)


@pytest.mark.slow  # two shots at 256 spp (seconds), after the generated session
def test_a_redo_renders_the_named_shots_to_the_target_noise_and_leaves_the_others(generated_captures, tmp_path):
    import shutil

    from ingest.exif import exposure_tags

    tmp_path = Path(shutil.copytree(generated_captures[0], tmp_path / "captures"))
    before = {path.name: path.read_bytes() for path in tmp_path.glob("*.dng")}
    old = json.loads((tmp_path / "settings.json").read_text())["photos"]
    redone = ["cotton_06.dng", "silk_01.dng"]  # a back-lit shot, and the bracketed one
    lines: list[str] = []
    target = 0.5 * old["cotton_06.dng"]["render_noise_through_optics"]  # 4 x the samples: a whole pass, 256
    settings = redo_demo_captures(tmp_path, redone, target_noise=target, progress=lines.append)
    on_disk = json.loads((tmp_path / "settings.json").read_text())
    assert on_disk == json.loads(json.dumps(settings)) and len(lines) == 2 and "1 -> 256 spp" in lines[0]
    changed = {name for name, data in before.items() if (tmp_path / name).read_bytes() != data}
    assert changed == {"cotton_06.dng", "silk_01.dng", "silk_01_m1.dng", "silk_01_m2.dng"}
    for file in redone:
        photo = settings["photos"][file]
        assert photo["spp"] == 256 and len(photo["render_seconds"]) == 2
        # 256 x the samples: the noise falls about 16-fold (well under the target asked)
        assert photo["render_noise_through_optics"] < 0.25 * old[file]["render_noise_through_optics"], file
        tags = exposure_tags((tmp_path / file).read_bytes())
        assert tags["ExposureTime"].value == pytest.approx(photo["exposure"]["exposure_s"], rel=1e-6), file
        assert {key: photo[key] for key in ("material", "split", "layout")} == {key: old[file][key] for key in
                                                                                 ("material", "split", "layout")}  # fmt: skip
    assert {file: photo for file, photo in settings["photos"].items() if file not in redone} == {
        file: photo for file, photo in old.items() if file not in redone}  # fmt: skip
    load_session(tmp_path)  # still a valid session
    with pytest.raises(ValueError, match=r"cotton_99\.dng: not a sample shot"):
        redo_demo_captures(tmp_path, ["cotton_99.dng"], target_noise=0.05)
    with pytest.raises(FileNotFoundError, match=r"no settings\.json"):
        redo_demo_captures(tmp_path / "nothing", ["cotton_06.dng"], target_noise=0.05)


@pytest.mark.slow
def test_the_shipped_captures_are_this_codes_session_and_ingest(tmp_path):
    """`make demo` copies swatchlab/demo/shipped (scripts/make_demo_captures.py's): they must be the session this
    code writes (the copy refuses another manifest), carry their measured noise and weave period, and ingest."""
    shipped = demo_session.SHIPPED_CAPTURES
    assert (shipped / "settings.json").is_file(), f"{shipped}: no shipped captures; write them with the script"
    folder = demo_session.copy_shipped_captures(shipped, tmp_path / "demo")
    settings = json.loads((folder / "settings.json").read_text())
    assert set(settings["photos"]) == {file for file, *_ in demo_session.SAMPLE_SHOTS}
    for photo in settings["photos"].values():
        assert 0 < photo["render_noise"] < 1 and photo["weave_period_px"] > 0
    from ingest.exif import exposure_tags

    for file, *_, exposure in demo_session.SAMPLE_SHOTS:  # each DNG at the exposure the code's table gives it
        tags = exposure_tags((folder / file).read_bytes())
        recorded = settings["photos"][file]["exposure"]
        assert tags["ExposureTime"].value == pytest.approx(exposure.exposure_s, rel=1e-3), file
        assert (tags["ISO"].value, tags["FNumber"].value) == (exposure.iso, exposure.f_number), file
        assert recorded["exposure_s"] == pytest.approx(exposure.exposure_s, rel=1e-9), file
    # Light is not cut at any bounce: a fixed depth darkens these fabrics (12: by about a fifth).
    assert {truth["max_depth"] for truth in settings["truth"].values()} == {TruthSettings().max_depth} == {-1}
    result = run_cli("ingest", str(folder), "--workspace", str(tmp_path / "ws"), "--demosaic", "half", "--json")
    assert result.returncode == 0, result.stderr
    assert {shot["status"] for shot in json.loads(result.stdout)["shots"]} == {"ingested"}
