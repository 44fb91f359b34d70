"""`swatchlab calibrate`: calibrate a session's chart shot and catalogue the calibration (never overwriting one)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from catalog import Workspace
from render_backend.settings import MAX_SEED


class CalibrateJobError(ValueError):
    """The session cannot be calibrated as asked; the message says why and what to do."""


@dataclass(frozen=True)
class CalibrateSettings:
    """The dials of a calibration, the one source of their defaults: the chart shot (`shot`, its file; None:
    the session's first), the reference render's samples per pixel and Monte Carlo seed, and where to
    write the report PNG (None: no report)."""

    shot: str | None = None
    spp: int = 64
    seed: int = 0
    report: Path | None = None

    def __post_init__(self) -> None:
        if self.spp < 1:
            raise ValueError(f"spp {self.spp}: expected at least 1")
        if not 0 <= self.seed <= MAX_SEED:
            raise ValueError(f"seed {self.seed}: expected a whole number in [0, {MAX_SEED}]")


def calibrate_session(workspace: Workspace, session_name: str, settings: CalibrateSettings) -> dict:
    """Calibrate the session's chart shot as `settings` says; returns the stored JSON report."""
    from calib.calibrate import calibrate_chart
    from calib.report import write_report_png

    shot, spp, seed, report_png = settings.shot, settings.spp, settings.seed, settings.report

    rows = workspace.images.of_session(session_name)
    if not rows:
        known = ", ".join(workspace.images.sessions()) or "none yet"
        raise CalibrateJobError(f"no ingested session {session_name!r} in {workspace.root} (sessions: {known})")
    charts = [row for row in rows if row.role == "chart" and (shot is None or row.file == shot)]
    if not charts:
        what = f"no chart shot {shot!r}" if shot else "no chart shot"
        raise CalibrateJobError(f'session {session_name!r} has {what} ingested (shots with role = "chart")')
    row = charts[0]
    image = workspace.objects.get(row.object_sha256)["RGB"]
    clipped = workspace.objects.get(row.mask_sha256)["Y"] > 0 if row.mask_sha256 else None
    started = time.perf_counter()
    result = calibrate_chart(image, clipped, row.configuration, spp=spp, seed=seed)
    report = result.to_dict(row.file)
    if report_png is not None:
        write_report_png(report_png, image, result, title=f"{session_name} / {row.file}")
        report["report_png"] = str(report_png)
    workspace.calibrations.add(shot_id=row.shot_id, image_id=row.image_id, report=report, spp=spp,
                               seconds=time.perf_counter() - started)  # fmt: skip
    return report
