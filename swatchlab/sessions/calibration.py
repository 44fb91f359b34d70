"""`swatchlab calibrate`: calibrate a session's chart shot and catalogue the calibration (never overwriting one),
with its geometry check; `--solve-pose`: the camera pose its chart gives."""

from __future__ import annotations

import time
import uuid
from dataclasses import dataclass
from pathlib import Path

from calib.calibrate import DEFAULT_OBJECTIVE
from calib.constrained_solve import OBJECTIVES
from catalog import Workspace
from render_backend.settings import MAX_SEED


class CalibrateJobError(ValueError):
    """The session cannot be calibrated as asked; the message says why and what to do."""


@dataclass(frozen=True)
class CalibrateSettings:
    """The dials of a calibration, the one source of their defaults: the chart shot (`shot`, its file; None:
    the session's first), the reference render's samples per pixel and Monte Carlo seed, what the white-exact
    matrix minimises (`objective`: "ciede2000", the mean ΔE00, measured better than "lsq", the squared error in
    linear RGB, on every case of benchmarks/calibration_vs_peers.py), and the report PNG: written unless
    `write_report` is False, to `report` (None: the workspace's reports/calibration-SESSION-ID.png)."""

    shot: str | None = None
    spp: int = 64
    seed: int = 0
    objective: str = DEFAULT_OBJECTIVE
    report: Path | None = None
    write_report: bool = True

    def __post_init__(self) -> None:
        if self.spp < 1:
            raise ValueError(f"spp {self.spp}: expected at least 1")
        if not 0 <= self.seed <= MAX_SEED:
            raise ValueError(f"seed {self.seed}: expected a whole number in [0, {MAX_SEED}]")
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective {self.objective!r}: expected one of {', '.join(OBJECTIVES)}")
        if self.report is not None and not self.write_report:
            raise ValueError(f"report {self.report}: a report path and no report at once; choose one")


def report_path(workspace: Workspace, session_name: str, settings: CalibrateSettings) -> Path | None:
    """Where the calibration's report PNG goes (absolute): `settings.report`, else a new name in the
    workspace's reports/ (as the fit's plots); None when `settings.write_report` is False."""
    if not settings.write_report:
        return None
    if settings.report is not None:
        return Path(settings.report).absolute()
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in session_name)[:40]
    return (workspace.root / "reports" / f"calibration-{safe}-{uuid.uuid4().hex[:8]}.png").absolute()


def geometry_report(image, clipped, detection, configuration) -> dict:
    """The chart shot's geometry check (`calib.geometry_check`) as the calibration stores it: the measured and
    projected patch centres, RMS and max in pixels, the warning above 2 px; or `{"error": why}`."""
    from calib.geometry_check import PoseError, check_geometry

    try:
        return check_geometry(image, clipped, detection, configuration).to_dict()
    except PoseError as error:
        return {"error": str(error), "rms_px": None, "max_px": None, "warning": None}


def _chart_row(workspace: Workspace, session_name: str, shot: str | None):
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
    return row, image, clipped


def solve_session_pose(workspace: Workspace, session_name: str, settings: CalibrateSettings) -> dict:
    """`calibrate --solve-pose`: the camera pose the session's chart shot gives (`calib.geometry_check`), the
    manifest lines that would fix the camera, and the reprojection error before and after. Stores nothing.
    Raises CalibrateJobError, or ChartNotFound / PoseError (calib) when the chart gives no pose."""
    from calib.chart_detection import detect_chart
    from calib.geometry_check import solve_camera_pose

    row, image, clipped = _chart_row(workspace, session_name, settings.shot)
    detection = detect_chart(image, corners_px=row.configuration.chart.corners_px)
    solution = solve_camera_pose(image, clipped, detection, row.configuration)
    return {"shot": row.file, "detection": detection.source, **solution.to_dict()}


def calibrate_session(workspace: Workspace, session_name: str, settings: CalibrateSettings) -> dict:
    """Calibrate the session's chart shot as `settings` says; returns the stored JSON report (with
    `report_png`, the report PNG's absolute path, or None)."""
    from calib.calibrate import calibrate_chart
    from calib.report import write_report_png

    row, image, clipped = _chart_row(workspace, session_name, settings.shot)
    started = time.perf_counter()
    result = calibrate_chart(image, clipped, row.configuration, spp=settings.spp, seed=settings.seed,
                             objective=settings.objective)  # fmt: skip
    report = result.to_dict(row.file)
    report["geometry"] = geometry_report(image, clipped, result.detection, row.configuration)
    report_png = report_path(workspace, session_name, settings)
    if report_png is not None:
        try:
            write_report_png(report_png, image, result, title=f"{session_name} / {row.file}")
        except OSError as error:
            raise CalibrateJobError(f"cannot write the report PNG {report_png}: {error.strerror or error}; give"
                                    " another --report path, or --no-report") from None  # fmt: skip
    report["report_png"] = None if report_png is None else str(report_png)
    workspace.calibrations.add(shot_id=row.shot_id, image_id=row.image_id, report=report, spp=settings.spp,
                               seconds=time.perf_counter() - started)  # fmt: skip
    return report


def geometry_line(geometry: dict) -> str:
    """The calibrate table's geometry line, from a stored report's `geometry`."""
    if geometry.get("rms_px") is None:
        return f"geometry check: not measured ({geometry.get('error', 'no geometry check in this report')})"
    verdict = "off: see the warning" if geometry["warning"] else "agrees with the manifest"
    return (
        f"geometry check: the chart's patch centres lie {geometry['rms_px']:.2f} px RMS (max"
        f" {geometry['max_px']:.2f}, {geometry['patches_used']} patches) from the manifest's projection: {verdict}"
    )
