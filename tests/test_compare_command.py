"""`swatchlab compare` end to end: renders of the photographs' own parameters score well, wrong parameters
score worse, fit and held-out shots aggregate apart, a re-run recomputes nothing, the store stays consistent."""

import json
import math
import sqlite3
from collections import Counter

import numpy as np
import pytest
from conftest import run_cli
from rendered_session import add_known_calibration, write_rendered_session
from test_fitting import TRUTH

from fit.synthetic_targets import apparatus_configuration

WRONG = {"c_r": [0.6, 0.6, 0.6], "beta_r_deg": 9.0, "c_tt": [0.1, 0.1, 0.9], "beta_tt_deg": 40.0, "gamma_tt_deg": 40.0}
SHOTS = (
    ("wool_front.dng", "wool", "fit", 60, 90, 60),
    ("wool_under.dng", "wool", "fit", 60, 90, -40),
    ("wool_side.dng", "wool", "holdout", 60, -90, 45),
    ("felt_front.dng", "felt", "fit", 60, 90, 60),
    ("felt_under.dng", "felt", "holdout", 60, 90, -40),
)

pytestmark = pytest.mark.slow  # builds a rendered workspace (minutes on 2 cores); `make test` runs it


def cli(workspace, *args):
    return run_cli(*args, "--workspace", str(workspace))


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    materials = {
        "wool": {
            "preset": "cotton",
            "parameters": {k: list(v) if isinstance(v, tuple) else v for k, v in TRUTH.items()},
        },
        "felt": {"preset": "cotton", "parameters": WRONG},
    }
    workspace = write_rendered_session(tmp_path_factory.mktemp("compare") / "session", SHOTS, materials, TRUTH)
    rendered = cli(workspace, "render", "test-session", "--quality", "preview", "--spp", "256")
    assert rendered.returncode == 0, rendered.stderr
    uncalibrated = cli(workspace, "compare", "test-session")
    add_known_calibration(workspace)
    first = cli(workspace, "compare", "test-session", "--json")
    second = cli(workspace, "compare", "test-session", "--json")
    return workspace, uncalibrated, first, second


def test_compare_needs_a_calibration(compared):
    _, uncalibrated, _, _ = compared
    assert uncalibrated.returncode == 1 and "swatchlab calibrate test-session" in uncalibrated.stderr


def test_right_parameters_score_better_than_wrong_ones_on_every_metric(compared):
    _, _, first, _ = compared
    assert first.returncode == 0, first.stderr
    report = json.loads(first.stdout)
    by_file = {c["file"]: c for c in report["comparisons"]}
    assert set(by_file) == {s[0] for s in SHOTS} and all(c["status"] == "compared" for c in by_file.values())
    for right, wrong in (("wool_front.dng", "felt_front.dng"), ("wool_under.dng", "felt_under.dng")):
        a, b = by_file[right], by_file[wrong]
        print(f"{right}: {a}\n{wrong}: {b}")
        assert a["rmse"] < b["rmse"] and a["flip"] < b["flip"] and a["ssim"] > b["ssim"] and a["delta_e"] < b["delta_e"]
        # The cotton weave's period is two raw rows here, so the Bayer mosaic samples R on bright rows and B on
        # dark ones (colour moire, measured front-lit: R +12%, B -12% against the render's channel means):
        # the right parameters are not exact, and in the dark back-lit shot the per-pixel relative MSE,
        # dominated by the moire on near-black pixels, does not tell them apart (11.2 against 9.0).
        assert a["delta_e"] < 8.0 and a["pixels"] == 32 * 24 and a["shift"] == [0.0, 0.0]
    assert by_file["wool_front.dng"]["relative_mse"] < by_file["felt_front.dng"]["relative_mse"]
    # The metrics at the yarn scale: one 0.3 mm cotton yarn is 1.1 pixels here (8 cm away, 6 degrees over 32
    # pixels), so the spectrum has no band above it (missing); the low-passed error and the histogram rank them.
    camera = apparatus_configuration(60, 90, 60).camera  # every shot's camera
    footprint = math.dist(camera.position, (0, 0, 0)) * 2 * math.tan(math.radians(camera.fov_deg / 2)) / 32
    for right, wrong in (("wool_front.dng", "felt_front.dng"), ("wool_under.dng", "felt_under.dng")):
        a, b = by_file[right], by_file[wrong]
        assert a["yarn_scale_px"] == pytest.approx(0.3e-3 / footprint) and b["yarn_scale_px"] == a["yarn_scale_px"]
        assert a["yarn_scale_error"] < b["yarn_scale_error"] and a["histogram_distance"] < b["histogram_distance"]
        assert a["spectrum_distance"] is None and b["spectrum_distance"] is None
        assert a["photo_period_px"] is None and a["render_period_px"] is None  # no band: no period either
        assert a["spectrum_noise_removed"] is True and b["spectrum_noise_removed"] is True  # renders keep noise
    groups = {(a["material"], a["split"]): a for a in report["aggregates"]}
    assert set(groups) == {("wool", "fit"), ("wool", "holdout"), ("felt", "fit"), ("felt", "holdout")}
    assert groups[("wool", "fit")]["shots"] == 2
    assert groups[("wool", "fit")]["rmse"] == pytest.approx((by_file["wool_front.dng"]["rmse"] +
                                                             by_file["wool_under.dng"]["rmse"]) / 2)  # fmt: skip


def test_a_rerun_recomputes_nothing_and_the_store_stays_consistent(compared):
    workspace, _, first, second = compared
    again = json.loads(second.stdout)
    assert {c["status"] for c in again["comparisons"]} == {"unchanged"}
    assert [c["rmse"] for c in again["comparisons"]] == [c["rmse"] for c in json.loads(first.stdout)["comparisons"]]
    db = sqlite3.connect(workspace / "catalog.sqlite")
    assert db.execute("SELECT COUNT(*) FROM comparisons").fetchone()[0] == len(SHOTS)
    assert cli(workspace, "check", "--rehash").returncode == 0  # photo and error images are referenced objects
    assert all(c["spectrum_noise_removed"] is True for c in again["comparisons"])  # as stored


def test_each_render_object_keeps_its_noise_image(compared):
    """Beside the image ("RGB"), half the difference of the render's two independent halves ("noise"): its RMS
    over the lit pixels, relative to their mean, is the noise the render recorded (`relative_noise`)."""
    from catalog.object_store import ObjectStore

    workspace = compared[0]
    store = ObjectStore(workspace / "objects", create=False)
    db = sqlite3.connect(workspace / "catalog.sqlite")
    rows = db.execute("SELECT object_sha256, noise FROM renders").fetchall()
    assert len(rows) == len(SHOTS)
    for sha, recorded in rows:
        channels = store.get(sha)
        image, noise = channels["RGB"].astype(np.float64), channels["noise"].astype(np.float64)
        assert set(channels) == {"RGB", "noise"} and noise.shape == image.shape
        lit = image.mean(axis=2) > 0
        assert math.sqrt(np.mean(noise[lit] ** 2)) / image[lit].mean() == pytest.approx(recorded, rel=1e-4)


def test_alignment_finds_no_shift_where_there_is_none(compared):
    workspace = compared[0]
    aligned = cli(workspace, "compare", "test-session", "--align", "--json")
    assert aligned.returncode == 0, aligned.stderr
    for comparison in json.loads(aligned.stdout)["comparisons"]:
        assert comparison["status"] == "compared"
        shift = (comparison["file"], comparison["model"], comparison["shift"])
        if comparison["material"] == "wool":  # the right parameters on the photograph's own fibers: no shift
            assert all(abs(s) <= 0.5 for s in comparison["shift"]), shift
        else:  # felt's wrong parameters back-lit: since every preset keeps every fiber it aligns 1.8 px off
            assert all(abs(s) <= 2.0 for s in comparison["shift"]), shift  # (measured 17 Dec; issue 12)


def test_comparisons_made_before_the_yarn_scale_metrics_are_made_again_and_the_tables_show_them(compared):
    """A comparison without a yarn scale (catalogued before the metrics that need one) is not `unchanged`: the next
    compare makes it again, with them; the tables head the metrics with the vocabulary's labels."""
    from configuration.vocabulary import METRICS

    workspace = compared[0]
    db = sqlite3.connect(workspace / "catalog.sqlite")
    with db:
        # as a comparison stored before them (before schema 8) reads
        db.execute("UPDATE comparisons SET yarn_scale_px = NULL, yarn_scale_error = NULL, histogram_distance = NULL,"
                   " spectrum_distance = NULL, spectrum_noise_removed = NULL, metrics_version = NULL"
                   " WHERE aligned = 0")  # fmt: skip
    again = cli(workspace, "compare", "test-session", "--json")
    assert again.returncode == 0, again.stderr
    comparisons = json.loads(again.stdout)["comparisons"]
    assert {c["status"] for c in comparisons} == {"compared"}
    assert all(c["yarn_scale_px"] > 0 and c["histogram_distance"] is not None for c in comparisons)
    assert all(c["spectrum_noise_removed"] is True for c in comparisons)
    tables = cli(workspace, "compare", "test-session")
    assert tables.returncode == 0, tables.stderr
    header = tables.stdout.splitlines()[0]
    assert "yarn px" in header and all(metric.label in header for metric in METRICS.values())


def test_a_comparison_is_made_again_when_it_predates_the_metrics_this_code_computes(compared):
    """A comparison stored by older definitions of the metrics (`METRICS_VERSION`; none recorded before
    catalogue schema 11, when the weave periods were each image's radially averaged spectrum's peak) is made
    again by the next compare, at this version; one at this version is kept."""
    from compare.metrics import METRICS_VERSION

    workspace = compared[0]
    db = sqlite3.connect(workspace / "catalog.sqlite")
    # Each render's newest unaligned comparison (the earlier tests made some again: the older rows stay, history)
    newest = "SELECT MAX(id) FROM comparisons WHERE aligned = 0 GROUP BY render_id"
    versions = {row[0] for row in db.execute(f"SELECT metrics_version FROM comparisons WHERE id IN ({newest})")}
    assert versions == {METRICS_VERSION}
    with db:
        db.execute(f"UPDATE comparisons SET metrics_version = NULL, weave_direction_deg = NULL WHERE id IN ({newest})"
                   " AND shot_id = (SELECT MIN(shot_id) FROM comparisons)")  # fmt: skip
        older = db.execute(f"SELECT COUNT(*) FROM comparisons WHERE id IN ({newest}) AND metrics_version IS NULL"
                           ).fetchone()[0]  # fmt: skip
    assert older > 0
    again = cli(workspace, "compare", "test-session", "--json")
    assert again.returncode == 0, again.stderr
    statuses = Counter(c["status"] for c in json.loads(again.stdout)["comparisons"])
    assert statuses == Counter(compared=older, unchanged=len(SHOTS) - older) and older < len(SHOTS)
    assert cli(workspace, "compare", "test-session", "--json").stdout.count('"unchanged"') == len(SHOTS)
