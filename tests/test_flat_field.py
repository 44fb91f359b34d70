"""Flat fields: a vignetted capture written as real DNGs, its flat fitted, divided out at ingest, recorded."""

import numpy as np
import pytest
from conftest import BLACK, WHITE, base_manifest, capture, sample_shot, to_toml

from catalog import Workspace
from catalog.schema import SCHEMA_VERSION
from ingest import IngestSettings, ingest_session, load_session
from ingest.dng_writer import DngExposure, write_dng
from ingest.flat_field import (
    FLAT_MAX_NOISE,
    FlatFieldError,
    divide_by_flat,
    flat_field_from_image,
    sample_centre_pixel,
)
from ingest.manifest import ManifestError
from ingest.raw_decode import LinearImage, RawFile

HEIGHT, WIDTH = 96, 128  # mosaic size; half demosaic makes 48 x 64
NOISE = dict(shot_noise=True, electrons_per_dn=4.0, read_noise_dn=3.0)
CORNER_FALLOFF = 0.3


def falloff_at(my, mx) -> np.ndarray:
    """The lens's known falloff at mosaic coordinates (my, mx): 1 at the centre, 1 - 0.3 (r / r_corner)^2,
    so 30 % darker in the corners."""
    cy, cx = (HEIGHT - 1) / 2, (WIDTH - 1) / 2
    return 1.0 - CORNER_FALLOFF * ((mx - cx) ** 2 + (my - cy) ** 2) / (cx**2 + cy**2)


def vignetting(height: int = HEIGHT, width: int = WIDTH) -> np.ndarray:
    """The falloff each pixel of an image decoded from the mosaic saw, per channel (H x W x 3): at its own
    pixel in full mode; in half mode at the CFA sites it is made of (RGGB: R top left, B bottom right, G the
    mean of the other two)."""
    y, x = np.mgrid[0:height, 0:width].astype(float)
    if height == HEIGHT:
        return np.repeat(falloff_at(y, x)[..., None], 3, axis=2)
    green = (falloff_at(2 * y, 2 * x + 1) + falloff_at(2 * y + 1, 2 * x)) / 2
    return np.stack([falloff_at(2 * y, 2 * x), green, falloff_at(2 * y + 1, 2 * x + 1)], axis=-1)


def uniform(level: float) -> np.ndarray:
    return np.full((HEIGHT, WIDTH, 3), level) * np.array([1.0, 1.0, 0.9])


def vignetted_mosaic(level: float, seed: int, pedestal_dn: float = 0.0, **extra) -> np.ndarray:
    """A uniform scene at `level` seen through the vignetting lens, with noise, and a dark signal of
    `pedestal_dn` (hot sensor) on top of the black level."""
    scene = uniform(level) * vignetting()
    mosaic = capture(scene, rng=np.random.default_rng(seed), **NOISE, **extra).astype(np.float64)
    return np.clip(mosaic + pedestal_dn, 0, WHITE).astype(np.uint16)


def decode(path, demosaic: str) -> LinearImage:
    with RawFile.open(path) as raw:
        return raw.decode(demosaic)


def write(path, mosaic, exposure: DngExposure | None = None):
    return write_dng(path, mosaic, black_levels=BLACK, white_level=WHITE, exposure=exposure or DngExposure())


@pytest.mark.parametrize("demosaic", ["half", "full"])
def test_the_gain_map_recovers_a_known_falloff_and_measures_its_own_noise(tmp_path, demosaic):
    images = [decode(write(tmp_path / f"flat{seed}.dng", vignetted_mosaic(0.6, seed)), demosaic) for seed in (1, 2)]
    height, width, _ = images[0].rgb.shape
    centre = ((width - 1) / 2, (height - 1) / 2)
    flats = [flat_field_from_image(image, centre, name="flat.dng") for image in images]
    truth = vignetting(height, width)
    for flat in flats:
        assert flat.gain.shape == images[0].rgb.shape and flat.gain.dtype == np.float32
        np.testing.assert_allclose(flat.gain[round(centre[1]), round(centre[0])], 1.0, atol=2e-3)
        assert np.abs(flat.gain - truth).max() < 0.006
        assert flat.min_gain == pytest.approx(truth.min(), abs=0.006)
        assert 0 < flat.noise < FLAT_MAX_NOISE
        # Level: the fraction of the sensor's range at the centre (scene 1.0 = 80 %).
        assert flat.level[0] == pytest.approx(0.6 * 0.8 * (WHITE - max(BLACK)) / (WHITE - min(BLACK)), rel=0.01)
    # The noise it measures from two halves of one flat is, at least, the noise two independent flats show:
    # right for AHD (noise correlated over several pixels, hence the 8 px cells), up to 2-3x above it in half
    # mode (independent pixels; the halves' 8 px holes cost the fit more than half the pixels would).
    independent = np.sqrt(np.mean((flats[0].gain - flats[1].gain) ** 2, axis=(0, 1))).max() / np.sqrt(2)
    for flat in flats:
        assert 0.7 * independent < flat.noise < 3.0 * independent


def test_dividing_by_the_flat_makes_a_vignetted_sample_uniform_within_noise(tmp_path):
    flat = flat_field_from_image(decode(write(tmp_path / "flat.dng", vignetted_mosaic(0.6, 1)), "half"),
                                 ((WIDTH / 2 - 1) / 2, (HEIGHT / 2 - 1) / 2), name="flat.dng")  # fmt: skip
    photo = decode(write(tmp_path / "sample.dng", vignetted_mosaic(0.4, 7)), "half")
    corrected = divide_by_flat(photo, flat.gain, flat_name="flat.dng")
    assert np.array_equal(corrected.clipped, photo.clipped)
    r2 = 1 - vignetting(*photo.clipped.shape)[..., 1]  # 0 at the centre, 0.3 in the corners
    rings = [(r2 < 0.03), (r2 >= 0.12) & (r2 < 0.18), (r2 >= 0.24)]
    for channel in range(3):
        before, after = photo.rgb[..., channel], corrected.rgb[..., channel]
        centre_before, corner_before = before[rings[0]].mean(), before[rings[2]].mean()
        assert corner_before / centre_before < 0.8  # the falloff is there ...
        means = [after[ring].mean() for ring in rings]
        errors = [after[ring].std() / np.sqrt(ring.sum()) for ring in rings]
        for mean, error in zip(means[1:], errors[1:], strict=True):  # ... and gone, within noise
            assert abs(mean - means[0]) < 4 * np.hypot(error, errors[0]), (channel, means)
    with pytest.raises(ValueError, match=r"flat 'flat\.dng' is 64 x 48 pixels"):
        divide_by_flat(LinearImage(np.ones((10, 10, 3), np.float32), np.zeros((10, 10), bool)), flat.gain,
                       flat_name="flat.dng")  # fmt: skip


@pytest.mark.parametrize(
    ("level", "message"),
    [(1.4, "flat 'flat.dng' is clipped"), (0.02, "flat 'flat.dng' is too dark")],
)
def test_a_clipped_or_dark_flat_is_refused_by_name(tmp_path, level, message):
    image = decode(write(tmp_path / "flat.dng", vignetted_mosaic(level, 3)), "half")
    with pytest.raises(FlatFieldError, match=message):
        flat_field_from_image(image, (31.5, 23.5), name="flat.dng")


def test_a_noisy_flat_and_one_that_does_not_fill_the_frame_are_refused():
    rng = np.random.default_rng(0)
    truth = vignetting(48, 64)
    noisy = LinearImage((0.5 * truth + rng.normal(0, 0.05, truth.shape)).astype(np.float32), np.zeros((48, 64), bool))
    with pytest.raises(FlatFieldError, match=r"flat 'f\.dng' is too noisy"):
        flat_field_from_image(noisy, (31.5, 23.5), name="f.dng")
    # The lit part of the target stops short of the frame's left edge: 5 % of the light there.
    ramp = np.clip(np.arange(64) / 24.0, 0, 1)
    partial = 0.5 * truth * (0.05 + 0.95 * ramp * ramp * (3 - 2 * ramp))[None, :, None]
    with pytest.raises(FlatFieldError, match="its gain falls to"):
        flat_field_from_image(LinearImage(partial.astype(np.float32), np.zeros((48, 64), bool)), (31.5, 23.5),
                              name="f.dng")  # fmt: skip


def test_the_sample_centre_is_where_the_camera_sees_the_origin():
    from configuration import Camera

    centred = Camera(position=(0.0, -0.3, 0.3), target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0), fov_deg=20.0)
    assert sample_centre_pixel(centred, (64, 48)) == pytest.approx((31.5, 23.5))
    # Looking at a point 1 cm to the right of the sample's centre: the centre lies left of the image's middle.
    aside = Camera(position=(0.01, -0.3, 0.3), target=(0.01, 0.0, 0.0), up=(0.0, 0.0, 1.0), fov_deg=20.0)
    x, y = sample_centre_pixel(aside, (64, 48))
    focal = 64 / (2 * np.tan(np.radians(10.0)))
    assert x == pytest.approx(31.5 - focal * 0.01 / np.hypot(0.3, 0.3), rel=1e-6) and y == pytest.approx(23.5)
    away = Camera(position=(0.0, -0.3, 0.3), target=(0.0, -0.6, 0.0), up=(0.0, 0.0, 1.0), fov_deg=20.0)
    assert sample_centre_pixel(away, (64, 48)) == (31.5, 23.5)  # out of view: the image's centre


# -- at ingest -----------------------------------------------------------------------------------------------------


def flat_session(root, *, flat_level=0.6, dark=True, pedestal_dn=1500.0, flat_seed=1):
    """A session of a dark frame (a hot sensor: `pedestal_dn` above black), a flat and a vignetted uniform
    sample, all at the reference exposure, as DNGs in `root`."""
    shots = []
    if dark:
        write(root / "dark.dng", vignetted_mosaic(0.0, 9, pedestal_dn=pedestal_dn))
        shots.append({"file": "dark.dng", "role": "dark"})
    write(root / "flat.dng", vignetted_mosaic(flat_level, flat_seed, pedestal_dn=pedestal_dn))
    write(root / "sample.dng", vignetted_mosaic(0.4, 7, pedestal_dn=pedestal_dn))
    shots += [{"file": "flat.dng", "role": "flat"}, sample_shot("sample.dng")]
    (root / "session.toml").write_text(to_toml(base_manifest(shots=shots)))
    return root


def test_ingest_divides_by_the_flat_subtracts_the_flats_dark_and_records_both(tmp_path):
    root = tmp_path / "session"
    root.mkdir()
    session = load_session(flat_session(root))
    assert session.shots[2].flat == "flat.dng"  # the only flat of that camera applies without being named
    with Workspace(tmp_path / "ws") as workspace:
        report = ingest_session(session, workspace, IngestSettings(demosaic="half"))
        _, flat, sample = report.shots
        assert [s.status for s in report.shots] == ["ingested"] * 3, report.shots
        assert flat.dark == "dark.dng" and sample.dark == "dark.dng" and sample.flat == "flat.dng"
        gain = workspace.objects.get(flat.image)["RGB"]
        truth = vignetting(48, 64)
        # The dark's 1500 DN taken off the flat first: else its falloff would read (0.29 V + 0.1) / 0.39.
        assert np.abs(gain - truth).max() < 0.006
        image = workspace.objects.get(sample.image)["RGB"]
        rings = [(1 - truth[..., 1]) < 0.03, (1 - truth[..., 1]) >= 0.24]
        for channel in range(3):
            centre, corner = image[..., channel][rings[0]], image[..., channel][rings[1]]
            error = np.hypot(centre.std() / np.sqrt(centre.size), corner.std() / np.sqrt(corner.size))
            assert abs(corner.mean() - centre.mean()) < 4 * error
        rows = {row.file: row for row in workspace.images.of_session("test-session")}
        stored = workspace.images.get(rows["sample.dng"].image_id)
        assert stored.flat_image_id == rows["flat.dng"].image_id
        assert stored.recipe["flat"]["file"] == "flat.dng" and stored.recipe["flat"]["gain_sha256"] == flat.image
        assert workspace.images.get(rows["flat.dng"].image_id).recipe["flat_field"]["degree"] == 6
        assert workspace.verify(rehash=True).ok

        # Unchanged: nothing new. Another flat (a new exposure of the target): a new image of the sample.
        again = ingest_session(load_session(root), workspace, IngestSettings(demosaic="half"))
        assert [s.status for s in again.shots] == ["unchanged"] * 3
        flat_session(root, flat_seed=5)
        other = ingest_session(load_session(root), workspace, IngestSettings(demosaic="half"))
        assert [s.status for s in other.shots] == ["unchanged", "ingested", "ingested"]
        assert other.shots[2].image != sample.image
        session_id = workspace.database.one("SELECT id FROM sessions WHERE name = 'test-session'")[0]
        assert len(workspace.images.of_file(session_id, "sample.dng")) == 2  # the first kept


def test_without_its_dark_the_flat_would_be_wrong(tmp_path):
    """The control for the test above: the dark frame's subtraction is what makes the flat right."""
    root = tmp_path / "session"
    root.mkdir()
    flat_session(root, dark=False)  # the flat still holds the hot sensor's 1500 DN
    with Workspace(tmp_path / "ws") as workspace:
        report = ingest_session(load_session(root), workspace, IngestSettings(demosaic="half"))
        gain = workspace.objects.get(report.shots[0].image)["RGB"]
    assert np.abs(gain - vignetting(48, 64)).max() > 0.05


@pytest.mark.parametrize(("level", "message"), [(1.4, "is clipped"), (0.02, "is too dark")])
def test_ingest_refuses_a_clipped_or_dark_flat_and_the_shots_it_applies_to(tmp_path, level, message):
    root = tmp_path / "session"
    root.mkdir()
    with Workspace(tmp_path / "ws") as workspace:
        report = ingest_session(load_session(flat_session(root, flat_level=level)), workspace,
                                IngestSettings(demosaic="half"))  # fmt: skip
        dark, flat, sample = report.shots
        assert dark.status == "ingested"
        assert flat.status == "failed" and f"flat 'flat.dng' {message}" in flat.error
        assert sample.status == "failed" and "its flat 'flat.dng' was not ingested" in sample.error
        assert workspace.database.one("SELECT COUNT(*) FROM images")[0] == 1


def test_a_flat_at_another_aperture_is_refused_at_ingest(tmp_path):
    root = tmp_path / "session"
    root.mkdir()
    flat_session(root, dark=False, pedestal_dn=0.0)
    write(root / "sample.dng", vignetted_mosaic(0.4, 7), DngExposure(100, 0.0025, 4.0))
    with Workspace(tmp_path / "ws") as workspace:
        report = ingest_session(load_session(root), workspace, IngestSettings(demosaic="half"))
    assert report.shots[1].status == "failed"
    assert "flat 'flat.dng' was shot at f/8, 'sample.dng' at f/4" in report.shots[1].error


def test_manifest_flat_rules(tmp_path):
    def problems(shots):
        (tmp_path / "session.toml").write_text(to_toml(base_manifest(shots=shots)))
        with pytest.raises(ManifestError) as caught:
            load_session(tmp_path)
        return "\n".join(caught.value.problems)

    flat = {"file": "flat.dng", "role": "flat"}
    moved = {"file": "flat2.dng", "role": "flat", "camera": {"position": [0.0, -0.2, 0.3]}}
    assert "'dark.dng' is not a flat shot" in problems([{"file": "dark.dng", "role": "dark"},
                                                         sample_shot("a.dng", flat="dark.dng")])  # fmt: skip
    assert "'flat2.dng' was shot with another camera setting" in problems(
        [moved, sample_shot("a.dng", flat="flat2.dng")]
    )
    twin = {"file": "flat3.dng", "role": "flat"}
    assert "flats flat.dng, flat3.dng were all shot with this shot's camera" in problems(
        [flat, twin, sample_shot("a.dng")]
    )
    assert "a flat has a camera only" in problems([{**flat, "light": {"position": [0.0, 0.0, 1.0]}}])
    assert "only chart and sample shots have a flat" in problems(
        [{"file": "d.dng", "role": "dark", "flat": "flat.dng"}]
    )
    # Two flats of two cameras: each shot gets its own camera's; a shot of a third camera gets none.
    (tmp_path / "session.toml").write_text(to_toml(base_manifest(shots=[
        flat, moved, sample_shot("a.dng"), sample_shot("b.dng", camera={"position": [0.0, -0.2, 0.3]}),
        sample_shot("c.dng", camera={"position": [0.1, -0.2, 0.3]}), sample_shot("d.dng", flat="flat.dng")])))  # fmt: skip
    assert [shot.flat for shot in load_session(tmp_path).shots] == [None, None, "flat.dng", "flat2.dng", None,
                                                                    "flat.dng"]  # fmt: skip


def test_a_schema_7_catalogue_migrates_to_admit_flat_shots(tmp_path, monkeypatch):
    """Schema 8 widens the shots' role CHECK in place and adds images.flat_image_id: old rows stay, a flat shot
    can be written by the migrating connection and by one opened before the migration."""
    import sqlite3

    from catalog import database, schema

    root = tmp_path / "ws"
    with monkeypatch.context() as patch:
        patch.setattr(database, "MIGRATIONS", schema.MIGRATIONS[:7])
        patch.setattr(database, "SCHEMA_VERSION", 7)
        with Workspace(root) as workspace:
            _, manifest_id = workspace.images.add_manifest("s", "/x", "text", "sha")
            workspace.images.add_shot(manifest_id, 0, file="d.dng", role="dark", material=None, split=None,
                                      configuration=None)  # fmt: skip
            with pytest.raises(sqlite3.IntegrityError, match="CHECK"):
                workspace.database.execute("INSERT INTO shots(manifest_id, shot_index, file, role, configuration)"
                                           " VALUES (?, 1, 'f.dng', 'flat', 'null')", (manifest_id,))  # fmt: skip
    bystander = sqlite3.connect(root / "catalog.sqlite", isolation_level=None)
    bystander.execute("SELECT COUNT(*) FROM shots").fetchone()  # its schema read before the migration
    with Workspace(root) as workspace:
        assert workspace.schema_version == SCHEMA_VERSION  # through 8, and on to the newest
        assert workspace.images.add_shot(manifest_id, 1, file="f.dng", role="flat", material=None, split=None,
                                         configuration=None) > 0  # fmt: skip
        columns = {row["name"] for row in workspace.database.all("PRAGMA table_info(images)")}
        assert "flat_image_id" in columns
        assert workspace.database.one("PRAGMA integrity_check")[0] == "ok"
        assert workspace.verify().ok
    bystander.execute(
        "INSERT INTO shots(manifest_id, shot_index, file, role, configuration) VALUES (1, 2, 'g', 'flat', 'null')"
    )
    with pytest.raises(sqlite3.IntegrityError, match="CHECK"):
        bystander.execute(
            "INSERT INTO shots(manifest_id, shot_index, file, role, configuration) VALUES (1, 3, 'h', 'x', 'null')"
        )
    bystander.close()


@pytest.mark.slow
def test_flat_and_bracket_in_worker_processes(tmp_path):
    """`--jobs 2`: the flat's gain map and the bracket's files reach spawned workers; the result is the same
    image as in process."""
    root = tmp_path / "session"
    root.mkdir()
    flat_session(root)
    for file, exposure_s, seed in (("b0.dng", 0.01, 11), ("b1.dng", 0.02, 12)):
        scene = uniform(0.3) * vignetting()
        mosaic = capture(scene, DngExposure(100, exposure_s, 8.0), rng=np.random.default_rng(seed), **NOISE)
        write(root / file, mosaic, DngExposure(100, exposure_s, 8.0))
    shots = [{"file": "dark.dng", "role": "dark"}, {"file": "flat.dng", "role": "flat"}, sample_shot("sample.dng"),
             sample_shot("b0.dng", bracket=["b1.dng"])]  # fmt: skip
    (root / "session.toml").write_text(to_toml(base_manifest(shots=shots)))
    images = []
    for jobs in (1, 2):
        with Workspace(tmp_path / f"ws{jobs}") as workspace:
            report = ingest_session(load_session(root), workspace, IngestSettings(demosaic="half", jobs=jobs))
            assert [s.status for s in report.shots] == ["ingested"] * 4, report.shots
            assert report.shots[3].flat == "flat.dng" and report.shots[3].bracket == ["b1.dng"]
            images.append([s.image for s in report.shots])
    assert images[0] == images[1]
