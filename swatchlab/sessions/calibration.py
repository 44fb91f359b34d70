"""`swatchlab calibrate`: calibrate a session's chart shot and catalogue the calibration (never overwriting one)."""

from __future__ import annotations

import json
import time
from pathlib import Path

from catalog import Workspace
from configuration import Configuration


class CalibrateJobError(ValueError):
    """The session cannot be calibrated as asked; the message says why and what to do."""


def calibrate_session(workspace: Workspace, session_name: str, *, shot: str | None = None, spp: int = 64,
                      seed: int = 0, report_png: Path | None = None) -> dict:  # fmt: skip
    """Calibrate the session's chart shot (`shot`, or its first); returns the stored JSON report."""
    from calib.calibrate import calibrate_chart
    from calib.report import write_report_png

    rows = workspace.images_of_session(session_name)
    if not rows:
        known = ", ".join(workspace.session_names()) or "none yet"
        raise CalibrateJobError(f"no ingested session {session_name!r} in {workspace.root} (sessions: {known})")
    charts = [row for row in rows if row["role"] == "chart" and (shot is None or row["file"] == shot)]
    if not charts:
        what = f"no chart shot {shot!r}" if shot else "no chart shot"
        raise CalibrateJobError(f'session {session_name!r} has {what} ingested (shots with role = "chart")')
    row = charts[0]
    image = workspace.objects.get(row["object_sha256"])["RGB"]
    clipped = workspace.objects.get(row["mask_sha256"])["Y"] > 0 if row["mask_sha256"] else None
    configuration = Configuration.from_dict(json.loads(row["configuration"]))
    started = time.perf_counter()
    result = calibrate_chart(image, clipped, configuration, spp=spp, seed=seed)
    report = result.to_dict(row["file"])
    if report_png is not None:
        write_report_png(report_png, image, result, title=f"{session_name} / {row['file']}")
        report["report_png"] = str(report_png)
    workspace.add_calibration(shot_id=row["shot_id"], image_id=row["id"], report=report, spp=spp,
                              seconds=time.perf_counter() - started)  # fmt: skip
    return report
