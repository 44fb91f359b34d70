"""Exposure brackets merged to HDR: real DNGs of a scene wider than the sensor's range, at several exposures,
two noise realisations each, merged by inverse variance and measured against each single exposure."""

import numpy as np
import pytest
from conftest import BLACK, REFERENCE, WHITE, base_manifest, capture, sample_shot, to_toml

from catalog import Workspace
from ingest import IngestSettings, ingest_session, load_session
from ingest.dng_writer import DngExposure, write_dng
from ingest.exposure import exposure_scale
from ingest.hdr_merge import BracketExposure, SensorNoise, check_bracket, merge_exposures
from ingest.manifest import Exposure, ManifestError
from ingest.raw_decode import RawFile

ROWS, COLUMNS, BAND = 96, 256, 8  # mosaic size; half demosaic makes 48 x 128, in bands of 8 columns
SENSOR = SensorNoise(electrons_per_dn=4.0, read_noise_dn=3.0)  # the synthetic camera's own
NOISE = dict(shot_noise=True, electrons_per_dn=4.0, read_noise_dn=3.0)
# Scene 1.0 is 80 % of the sensor's range at the reference exposure: what a value decodes to.
DECODED_PER_SCENE = 0.8 * (WHITE - max(BLACK)) / (WHITE - min(BLACK))


def ramp_scene(low: float, high: float) -> np.ndarray:
    """A grey ramp along x, logarithmic from `low` to `high` (uniform down each column), slightly coloured."""
    values = np.geomspace(low, high, COLUMNS)
    return np.broadcast_to(values[None, :, None] * np.array([1.0, 0.9, 0.8]), (ROWS, COLUMNS, 3)).copy()


def shutter(stops: float) -> DngExposure:
    return DngExposure(REFERENCE.iso, REFERENCE.exposure_s * 2.0**stops, REFERENCE.f_number)


def expose(tmp_path, scene, exposure: DngExposure, seed: int, demosaic: str = "half") -> BracketExposure:
    """Shoot `scene` at `exposure` as a DNG, decode it as ingest does (normalised to the reference)."""
    name = f"shot_{exposure.exposure_s:.6g}_{seed}.dng"
    mosaic = capture(scene, exposure, rng=np.random.default_rng(seed), **NOISE)
    path = write_dng(tmp_path / name, mosaic, black_levels=BLACK, white_level=WHITE, exposure=exposure)
    scale = exposure_scale(Exposure(exposure.iso, exposure.exposure_s, exposure.f_number),
                           Exposure(REFERENCE.iso, REFERENCE.exposure_s, REFERENCE.f_number))  # fmt: skip
    with RawFile.open(path) as raw:
        image = raw.decode(demosaic, scale=scale)
        level_range = raw.white_level - float(raw.black_levels.min())
    return BracketExposure(image, scale, exposure.iso, level_range, name)


def half_truth(scene: np.ndarray) -> np.ndarray:
    """What the half demosaic of `scene` decodes to: each channel at its own CFA sites (RGGB: R top left, the two
    greens' mean, B bottom right), on the decoder's scale."""
    red, blue = scene[0::2, 0::2, 0], scene[1::2, 1::2, 2]
    green = (scene[0::2, 1::2, 1] + scene[1::2, 0::2, 1]) / 2
    return np.stack([red, green, blue], axis=-1) * DECODED_PER_SCENE


def bands(image: np.ndarray):
    """Column bands of an H x W (x C) array: (index, slice)."""
    return [(b, slice(b * BAND, (b + 1) * BAND)) for b in range(image.shape[1] // BAND)]


def realisations(tmp_path, scene, stops: list[float]):
    """Each exposure of the bracket shot twice (independent noise), and the two merges."""
    shots = [[expose(tmp_path, scene, shutter(s), seed=10 * i + r) for i, s in enumerate(stops)] for r in (1, 2)]
    return shots, [merge_exposures(bracket, SENSOR) for bracket in shots]


def noise_of(a: np.ndarray, b: np.ndarray) -> float:
    """The noise of one realisation, from two: std(a - b) / sqrt(2)."""
    return float(np.std(a - b) / np.sqrt(2))


def test_the_merge_beats_the_best_single_exposure_and_its_variance_is_the_noise_models(tmp_path):
    scene = ramp_scene(1e-3, 4.0)
    shots, merges = realisations(tmp_path, scene, [2.0, 0.0, -2.0])  # +2, 0, -2 stops
    merged = [m.image.rgb[..., 0] for m in merges]  # red: one raw site per half-mode pixel, as the model has it
    ratios, gains = [], []
    for _, columns in bands(merged[0]):
        singles = []
        for a, b in zip(shots[0], shots[1], strict=True):
            if not (a.image.clipped[:, columns].any() or b.image.clipped[:, columns].any()):
                singles.append(noise_of(a.image.rgb[:, columns, 0], b.image.rgb[:, columns, 0]))
        assert singles, "the shortest exposure clips nowhere"
        noise = noise_of(merged[0][:, columns], merged[1][:, columns])
        ratios.append(noise / min(singles))
        if len(singles) >= 2:
            gains.append(ratios[-1])
        predicted = np.sqrt(merges[0].variance[:, columns, 0].mean())
        assert noise == pytest.approx(predicted, rel=0.2)
    assert max(ratios) < 1.08  # never worse than the best exposure (within the estimate's few % of noise)
    assert len(gains) >= 8 and np.mean(gains) < 0.94  # better wherever two or more exposures overlap
    assert not merges[0].image.clipped.any()


@pytest.mark.parametrize("stops", [[2.0, 0.0, -2.0], [5.0, -5.0]], ids=["2-stop steps", "10 stops apart"])
def test_the_merge_agrees_with_each_exposure_where_it_is_unclipped(tmp_path, stops):
    scene = ramp_scene(1e-4, 20.0) if len(stops) == 2 else ramp_scene(1e-3, 4.0)
    shots, merges = realisations(tmp_path, scene, stops)
    merged = merges[0]
    assert np.isfinite(merged.image.rgb).all() and not merged.image.clipped.any()
    assert merged.exposures_used.min() >= 1
    checked = 0
    for exposure in shots[0]:
        for _, columns in bands(merged.image.rgb):
            use = ~exposure.image.clipped[:, columns]
            if use.sum() < 64:
                continue
            difference = (merged.image.rgb[:, columns] - exposure.image.rgb[:, columns])[use]
            error = difference.std(axis=0) / np.sqrt(use.sum())
            assert (np.abs(difference.mean(axis=0)) < 4 * error + 1e-7).all(), (exposure.file, columns)
            checked += 1
    assert checked >= len(bands(merged.image.rgb))
    # And it is the scene: known values, to 1 % where the signal is well above the read noise.
    truth = half_truth(scene)
    bright = truth[..., 0] > 0.01
    ratio = merged.image.rgb[bright].mean(axis=0) / truth[bright].mean(axis=0)
    np.testing.assert_allclose(ratio, 1.0, atol=0.01)
    if len(stops) == 2:  # 10 stops apart: the dark end is the long exposure's, not the read noise of the short
        long, short = shots[0][0], shots[0][1]
        dark = slice(0, 4 * BAND)
        assert noise_of(merges[0].image.rgb[:, dark], merges[1].image.rgb[:, dark]) < 1.08 * noise_of(
            long.image.rgb[:, dark], shots[1][0].image.rgb[:, dark]
        )
        assert noise_of(short.image.rgb[:, dark], shots[1][1].image.rgb[:, dark]) > 10 * noise_of(
            long.image.rgb[:, dark], shots[1][0].image.rgb[:, dark]
        )


def test_the_clip_mask_is_kept_only_where_every_exposure_clipped(tmp_path):
    scene = ramp_scene(0.05, 0.5)
    scene[:, 96:160] = 40.0  # a glint that clips even the shortest exposure (x 1/4: 10, above the range)
    scene[:, 200:] = 3.0  # clips only the two longer exposures
    shots, merges = realisations(tmp_path, scene, [2.0, 0.0, -2.0])
    merged, bracket = merges[0], shots[0]
    every = np.logical_and.reduce([e.image.clipped for e in bracket])
    assert np.array_equal(merged.image.clipped, every)
    assert every[:, 50:78].all() and not every[:, :46].any() and not every[:, 102:].any()
    # There, the shortest exposure's value (a lower bound) and its variance; elsewhere never a clipped sample.
    np.testing.assert_array_equal(merged.image.rgb[every], bracket[2].image.rgb[every])
    assert (merged.exposures_used[every] == 0).all()
    glint_free = scene[::2, ::2, 0] < 10
    assert (merged.exposures_used[glint_free & (scene[::2, ::2, 0] > 2)] == 1).all()
    np.testing.assert_allclose(merged.image.rgb[:, 104:, 0].mean(), 3.0 * DECODED_PER_SCENE, rtol=0.01)


def test_the_demosaics_neighbours_of_a_clipped_site_are_not_merged(tmp_path):
    """Full (AHD) demosaic: pixels up to 2 away from a clipped raw site are interpolated from it; the merge
    takes them from the other exposure alone, and there it is the scene's value."""
    scene = np.full((ROWS, COLUMNS, 3), 0.2)
    scene[32:64, 96:160] = 1.0  # clips the +2 stops exposure (x 4) only
    long, mid = (expose(tmp_path, scene, shutter(s), seed=3 + i, demosaic="full") for i, s in enumerate([2.0, 0.0]))
    merged = merge_exposures([long, mid], SENSOR)
    assert not merged.image.clipped.any()
    ring = np.zeros((ROWS, COLUMNS), bool)
    ring[30:66, 94:162] = True
    ring[32:64, 96:160] = False  # the 2-pixel ring outside the square, which AHD draws from the clipped sites
    assert long.image.clipped[ring].all() and not mid.image.clipped.any()
    assert (merged.exposures_used[ring] == 1).all() and (merged.exposures_used[:, :90] == 2).all()
    np.testing.assert_allclose(merged.image.rgb[ring], mid.image.rgb[ring], rtol=1e-6)
    values = merged.image.rgb[ring]
    error = values.std(axis=0) / np.sqrt(ring.sum())
    assert (np.abs(values.mean(axis=0) - 0.2 * DECODED_PER_SCENE) < 4 * error + 1e-4).all()


def test_one_exposure_all_clipped_and_bad_brackets(tmp_path):
    scene = ramp_scene(0.01, 1.0)
    single = expose(tmp_path, scene, shutter(0.0), seed=1)
    merged = merge_exposures([single], SENSOR)
    assert np.array_equal(merged.image.rgb, single.image.rgb)
    assert np.array_equal(merged.image.clipped, single.image.clipped)

    blown = [
        expose(tmp_path, np.full((ROWS, COLUMNS, 3), 50.0), shutter(s), seed=2 + i) for i, s in enumerate([0.0, -2.0])
    ]
    merged = merge_exposures(blown, SENSOR)
    assert merged.image.clipped.all() and np.array_equal(merged.image.rgb, blown[1].image.rgb)

    twin = expose(tmp_path, scene, shutter(0.001), seed=9)
    with pytest.raises(ValueError, match=r"'shot_0\.0100069_9\.dng' and 'shot_0\.01_1\.dng' are the same exposure"):
        check_bracket([single, twin])
    small = expose(tmp_path, scene[:32, :64], shutter(1.0), seed=4)
    with pytest.raises(ValueError, match=r"bracket: 'shot_0\.02_4\.dng' is 32 x 16 pixels"):
        check_bracket([single, small])
    with pytest.raises(ValueError, match="at least one exposure"):
        check_bracket([])


def test_noise_model_closed_form():
    """var = (k / R)^2 (DN / g(ISO) + r^2), g(ISO) = g_100 * 100 / ISO, DN = v R / k."""
    model = SensorNoise(electrons_per_dn=4.0, read_noise_dn=3.0)
    value, scale, level_range = np.array([0.0, 0.5, -0.1]), 2.0, 15000.0
    dn = np.maximum(value, 0) * level_range / scale
    for iso in (100.0, 400.0):
        expected = (dn / (4.0 * 100 / iso) + 9.0) * (scale / level_range) ** 2
        np.testing.assert_allclose(model.variance(value, scale=scale, iso=iso, level_range_dn=level_range), expected)
    with pytest.raises(ValueError, match="electrons_per_dn"):
        SensorNoise(electrons_per_dn=0.0)


# -- at ingest -----------------------------------------------------------------------------------------------------


def bracket_session(root, scene, seeds=(1, 2, 3)):
    for file, stops, seed in zip(("mid.dng", "long.dng", "short.dng"), (0.0, 2.0, -2.0), seeds, strict=True):
        mosaic = capture(scene, shutter(stops), rng=np.random.default_rng(seed), **NOISE)
        write_dng(root / file, mosaic, black_levels=BLACK, white_level=WHITE, exposure=shutter(stops))
    manifest = base_manifest(shots=[sample_shot("mid.dng", bracket=["long.dng", "short.dng"])],
                             sensor={"electrons_per_dn": 4.0, "read_noise_dn": 3.0})  # fmt: skip
    (root / "session.toml").write_text(to_toml(manifest))
    return root


def test_ingest_merges_a_bracket_into_one_image_that_records_its_files(tmp_path):
    root = tmp_path / "session"
    root.mkdir()
    scene = ramp_scene(1e-3, 4.0)
    session = load_session(bracket_session(root, scene))
    assert session.shots[0].bracket == ("long.dng", "short.dng") and session.sensor_noise == SENSOR
    with Workspace(tmp_path / "ws") as workspace:
        (outcome,) = ingest_session(session, workspace, IngestSettings(demosaic="half")).shots
        assert outcome.status == "ingested" and outcome.bracket == ["long.dng", "short.dng"], outcome
        image = workspace.objects.get(outcome.image)["RGB"]
        (row,) = workspace.images.of_session("test-session")
        stored = workspace.images.get(row.image_id)
        assert [m["file"] for m in stored.recipe["bracket"]] == ["long.dng", "short.dng"]
        assert stored.recipe["sensor_noise"] == {"electrons_per_dn": 4.0, "read_noise_dn": 3.0}
        assert row.mask_sha256 is None and row.clipped_fraction == 0.0  # the short exposure clips nowhere
        # It is the scene, across a range no single exposure holds unclipped.
        truth = half_truth(scene)
        bright = truth[..., 0] > 0.01
        np.testing.assert_allclose(image[bright].mean(axis=0) / truth[bright].mean(axis=0), 1.0, atol=0.01)
        again = ingest_session(load_session(root), workspace, IngestSettings(demosaic="half"))
        assert again.shots[0].status == "unchanged"
        bracket_session(root, scene, seeds=(1, 2, 7))  # one exposure of the bracket shot again
        changed = ingest_session(load_session(root), workspace, IngestSettings(demosaic="half"))
        assert changed.shots[0].status == "ingested" and changed.shots[0].image != outcome.image


def test_ingest_fails_a_bracket_with_a_missing_or_equal_exposure(tmp_path):
    root = tmp_path / "session"
    root.mkdir()
    bracket_session(root, ramp_scene(1e-3, 1.0))
    (root / "short.dng").unlink()
    with Workspace(tmp_path / "ws") as workspace:
        (outcome,) = ingest_session(load_session(root), workspace, IngestSettings(demosaic="half")).shots
        assert outcome.status == "failed" and outcome.error.startswith("bracket 'short.dng': not found")
        (root / "short.dng").write_bytes((root / "mid.dng").read_bytes())
        (outcome,) = ingest_session(load_session(root), workspace, IngestSettings(demosaic="half")).shots
        assert outcome.status == "failed" and "'mid.dng' and 'short.dng' are the same exposure" in outcome.error


def test_manifest_bracket_rules(tmp_path):
    def problems(shots, **manifest):
        (tmp_path / "session.toml").write_text(to_toml(base_manifest(shots=shots, **manifest)))
        with pytest.raises(ManifestError) as caught:
            load_session(tmp_path)
        return "\n".join(caught.value.problems)

    assert "'a.dng' is the shot's own file" in problems([sample_shot("a.dng", bracket=["a.dng", "b.dng"])])
    assert "'b.dng' is listed twice" in problems([sample_shot("a.dng", bracket=["b.dng", "b.dng"])])
    assert "'b.dng' is already shot 2 (b.dng)'s exposure" in problems(
        [sample_shot("a.dng", bracket=["b.dng"]), sample_shot("b.dng")]
    )
    assert "expected a non-empty list of file names" in problems([sample_shot("a.dng", bracket=[])])
    assert "expected a path inside the session folder" in problems([sample_shot("a.dng", bracket=["../x.dng"])])
    assert "only chart and sample shots have a bracket" in problems(
        [{"file": "d.dng", "role": "dark", "bracket": ["e.dng"]}]
    )
    faults = problems([sample_shot("a.dng")], sensor={"read_noise_dn": -1.0, "gain": 2})
    assert "sensor.read_noise_dn: expected a number in (0.0, inf]" in faults and "sensor.gain: unknown key" in faults
