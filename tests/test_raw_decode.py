"""Linear decoding of real DNG files through rawpy: levels, CFA orders, clipping, demosaic modes, darks."""

import os

import numpy as np
import pytest
import rawpy
from conftest import BLACK, WHITE

from ingest.dng_writer import CFA_PATTERNS, DngExposure, cfa_channel_map, write_dng
from ingest.raw_decode import CLIP_FRACTION, RawDecodeError, RawFile

H, W = 64, 96


def flat_mosaic(pattern: str, signal=(3000, 6000, 2000), black=BLACK) -> np.ndarray:
    """Every pixel at black_c + signal[colour]: the exact expected output is known."""
    colour = np.tile(cfa_channel_map(pattern), (H // 2, W // 2))
    black_map = np.tile(np.array(black).reshape(2, 2), (H // 2, W // 2))
    return (black_map + np.array(signal)[colour]).astype(np.uint16)


def test_dng_metadata_reads_back_through_rawpy(tmp_path):
    path = write_dng(
        tmp_path / "a.dng",
        flat_mosaic("GRBG"),
        cfa_pattern="GRBG",
        black_levels=BLACK,
        white_level=WHITE,
        exposure=DngExposure(iso=400, exposure_s=1 / 250, f_number=5.6),
    )
    with rawpy.imread(str(path)) as raw:
        assert raw.white_level == WHITE
        # LibRaw lists black per colour index (R, G, B, G2); GRBG puts G,R on row 0 and B,G2 on row 1.
        colours = raw.raw_pattern
        per_position = np.array(BLACK).reshape(2, 2)
        for dy in range(2):
            for dx in range(2):
                assert raw.black_level_per_channel[colours[dy, dx]] == per_position[dy, dx]
        assert raw.other.iso_speed == 400
        assert raw.other.shutter_speed == pytest.approx(1 / 250, rel=1e-6)
        assert raw.other.aperture == pytest.approx(5.6, rel=1e-6)
        assert raw.color_desc == b"RGBG"


@pytest.mark.parametrize("pattern", CFA_PATTERNS)
@pytest.mark.parametrize("demosaic", ["half", "full"])
def test_per_channel_black_subtraction_is_exact(tmp_path, pattern, demosaic):
    signal = (3000, 6000, 2000)
    path = write_dng(
        tmp_path / "flat.dng", flat_mosaic(pattern, signal), cfa_pattern=pattern, black_levels=BLACK, white_level=WHITE
    )
    with RawFile.open(path) as raw:
        image = raw.decode(demosaic)
    expected = np.array(signal) / (WHITE - min(BLACK))
    # Half binning is exact in float32; full goes through LibRaw's 16-bit output (one step in 65535).
    tolerance = 1e-6 if demosaic == "half" else 1.0 / 65535
    np.testing.assert_allclose(
        image.rgb.reshape(-1, 3), np.broadcast_to(expected, (image.rgb.size // 3, 3)), atol=tolerance, rtol=0
    )
    assert not image.clipped.any()
    assert image.rgb.shape == ((H // 2, W // 2, 3) if demosaic == "half" else (H, W, 3))


@pytest.mark.parametrize("pattern", ["RGGB", "BGGR"])
def test_half_and_full_demosaic_agree_on_flat_fields(tmp_path, pattern):
    rng = np.random.default_rng(1)
    for trial in range(3):
        signal = tuple(int(v) for v in rng.integers(500, 12000, size=3))
        path = write_dng(
            tmp_path / f"flat{trial}.dng",
            flat_mosaic(pattern, signal),
            cfa_pattern=pattern,
            black_levels=BLACK,
            white_level=WHITE,
        )
        with RawFile.open(path) as raw:
            half = raw.decode("half").rgb.reshape(-1, 3).mean(axis=0)
            full = raw.decode("full").rgb.reshape(-1, 3).mean(axis=0)
        np.testing.assert_allclose(full, half, rtol=0.01)


def test_clipped_pixels_are_masked_in_both_modes(tmp_path):
    mosaic = flat_mosaic("RGGB")
    threshold_r = BLACK[0] + CLIP_FRACTION * (WHITE - BLACK[0])
    mosaic[20, 30] = WHITE  # an R site (even row, even column) at saturation
    mosaic[40, 60] = int(np.ceil(threshold_r))  # an R site exactly at the 98% threshold
    mosaic[10, 10] = int(np.floor(threshold_r)) - 1  # an R site just below it: not clipped
    path = write_dng(tmp_path / "clip.dng", mosaic, black_levels=BLACK, white_level=WHITE)
    with RawFile.open(path) as raw:
        half = raw.decode("half")
        full = raw.decode("full")
    assert half.clipped[10, 15] and half.clipped[20, 30]
    assert half.clipped.sum() == 2
    assert not half.clipped[5, 5]
    # Full demosaic spreads a raw value over its neighbourhood: the mask covers the 5x5 around it.
    assert full.clipped[18:23, 28:33].all() and full.clipped[38:43, 58:63].all()
    assert full.clipped.sum() == 50
    assert not full.clipped[10, 10]


def test_clipping_uses_each_channels_own_black(tmp_path):
    # A G2 site (odd row, odd column in RGGB, black 530) at 98% of (white - 530) is clipped.
    mosaic = flat_mosaic("RGGB")
    mosaic[1, 1] = int(np.ceil(BLACK[3] + CLIP_FRACTION * (WHITE - BLACK[3])))
    path = write_dng(tmp_path / "g2.dng", mosaic, black_levels=BLACK, white_level=WHITE)
    with RawFile.open(path) as raw:
        assert raw.decode("half").clipped[0, 0]


def test_dark_frame_subtraction(tmp_path):
    rng = np.random.default_rng(2)
    hot = flat_mosaic("RGGB", signal=(0, 0, 0)) + rng.integers(0, 200, size=(H, W)).astype(np.uint16)
    lit = flat_mosaic("RGGB") + (hot - flat_mosaic("RGGB", signal=(0, 0, 0)))
    write_dng(tmp_path / "dark.dng", hot, black_levels=BLACK, white_level=WHITE)
    write_dng(tmp_path / "lit.dng", lit, black_levels=BLACK, white_level=WHITE)
    with RawFile.open(tmp_path / "lit.dng") as raw, RawFile.open(tmp_path / "dark.dng") as dark:
        raw.subtract_dark(dark)
        image = raw.decode("half")
    np.testing.assert_allclose(image.rgb[..., 0], 3000 / (WHITE - min(BLACK)), atol=1e-6)


def test_dark_frame_of_another_sensor_is_refused(tmp_path):
    write_dng(tmp_path / "dark.dng", np.full((32, 32), 600, np.uint16))
    write_dng(tmp_path / "lit.dng", flat_mosaic("RGGB"))
    with (
        RawFile.open(tmp_path / "lit.dng") as raw,
        RawFile.open(tmp_path / "dark.dng") as dark,
        pytest.raises(RawDecodeError, match="does not match"),
    ):
        raw.subtract_dark(dark)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", "empty file"),
        (b"\x89PNG\r\n\x1a\n" + b"\0" * 4000, "not a raw file"),
        ("truncated-ifd", "not a raw file|truncated"),
        ("truncated-tail", "truncated|not a raw file"),
    ],
)
def test_bad_files_give_one_line_errors(tmp_path, content, message):
    good = write_dng(tmp_path / "good.dng", flat_mosaic("RGGB")).read_bytes()
    if content == "truncated-ifd":
        content = good[: len(good) // 2]
    elif content == "truncated-tail":
        content = good[:-40]
    path = tmp_path / "bad.dng"
    path.write_bytes(content)
    with pytest.raises(RawDecodeError, match=message) as caught:
        RawFile.open(path)
    assert "\n" not in str(caught.value)


def test_unreadable_path_is_a_clear_error(tmp_path):
    (tmp_path / "folder.dng").mkdir()
    with pytest.raises(RawDecodeError, match=r"not a regular file \(a directory\)"):
        RawFile.open(tmp_path / "folder.dng")
    os.mkfifo(tmp_path / "pipe.dng")  # refused before it is opened for reading: that would wait forever
    with pytest.raises(RawDecodeError, match=r"not a regular file \(a FIFO\)"):
        RawFile.open(tmp_path / "pipe.dng")
    with pytest.raises(RawDecodeError, match="cannot read: No such file"):
        RawFile.open(tmp_path / "absent.dng")


def test_exposure_tags_are_checked_as_the_file_writes_them(tmp_path):
    """LibRaw reads ExposureTime 1/0 as 1 s and passes a negative SRATIONAL on; the file's own tags tell."""
    from ingest.dng_writer import TagRational

    cases = {
        DngExposure(400, 1 / 250, 5.6): {},
        DngExposure(400, TagRational(1, 0), 5.6): {"exposure_s": "ExposureTime 1/0 has a zero denominator"},
        DngExposure(400, TagRational(-1, 100, signed=True), TagRational(8, 0)): {
            "exposure_s": "ExposureTime -1/100 is not > 0", "f_number": "FNumber 8/0 has a zero denominator"},
        DngExposure(None, TagRational(0, 1), 5.6): {},  # 0 is "not given", as LibRaw has it
    }  # fmt: skip
    for exposure, invalid in cases.items():
        path = write_dng(tmp_path / "e.dng", flat_mosaic("RGGB"), exposure=exposure)
        with RawFile.open(path) as raw:
            assert dict(raw.exposure.invalid) == invalid, exposure
            for key in invalid:
                assert getattr(raw.exposure, key) is None
            if not invalid and exposure.iso:
                assert raw.exposure.exposure_s == pytest.approx(1 / 250, rel=1e-6) and raw.exposure.iso == 400


def test_exposure_tags_of_a_big_endian_tiff_and_of_no_tiff():
    import struct

    from ingest.exif import exposure_tags

    # Header | IFD0 (one entry: the EXIF pointer) | EXIF IFD (ExposureTime 1/0, FNumber 4/1, ISO 800) | values.
    exif_at = 8 + 2 + 12 + 4
    values_at = exif_at + 2 + 3 * 12 + 4
    blob = b"MM\0*" + struct.pack(">I", 8)
    blob += struct.pack(">H", 1) + struct.pack(">HHII", 34665, 4, 1, exif_at) + struct.pack(">I", 0)
    blob += struct.pack(">H", 3)
    blob += struct.pack(">HHII", 33434, 5, 1, values_at) + struct.pack(">HHII", 33437, 5, 1, values_at + 8)
    blob += struct.pack(">HHIHH", 34855, 3, 1, 800, 0) + struct.pack(">I", 0)
    blob += struct.pack(">IIII", 1, 0, 4, 1)
    tags = exposure_tags(blob)
    assert (tags["ExposureTime"].text, tags["ExposureTime"].value) == ("1/0", None)
    assert tags["FNumber"].value == 4.0 and tags["ISO"].value == 800.0
    assert exposure_tags(b"\x89PNG\r\n\x1a\n" + bytes(100)) == {}
    assert exposure_tags(blob[:40]) == {}  # cut short: nothing, and LibRaw's reading stands alone


@pytest.mark.parametrize("white", [min(BLACK), min(BLACK) - 100, max(BLACK)])
def test_a_white_level_at_or_below_a_black_level_is_refused(tmp_path, white):
    path = write_dng(tmp_path / "w.dng", np.minimum(flat_mosaic("RGGB"), white).astype(np.uint16),
                     black_levels=BLACK, white_level=white)  # fmt: skip
    with pytest.raises(RawDecodeError, match=f"white level {white} is at or below its black level") as caught:
        RawFile.open(path)
    assert "530" in str(caught.value) and "\n" not in str(caught.value)
