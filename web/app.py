"""The gallery: a Starlette app made from a workspace folder, read-only, no module-level state.

Pages: sessions -> a session's materials (mean errors per model, fit against
held-out) -> a material's configurations (thumbnails, sortable, filterable,
paginated) -> one configuration (the viewer), and a session's calibration.
`/api/...` serves the same data as JSON. Images are served only by content
hash, only when the catalogue knows the object and the file is a plain file
inside the object store (no symlink); anything else is 404. A calibration's
two pictures go by its id: its chart photograph with its matrix applied, and
its report PNG, only the one the catalogue names and only when that is a plain
file inside the workspace's reports/. Every route is GET.

Structure: the handlers are module-level plain `def` functions, so Starlette
runs each in its thread pool and a slow SQLite query or thumbnail never blocks
the event loop. What belongs to one app lives on `app.state`: the workspace
root (opened read-only on every request), the Jinja2 environment and the
thumbnail cache (an `lru_cache` made per app). `create_app` validates the
workspace, builds that state and lists the routes.

Images are immutable and content-addressed: `/objects/{sha}.f16` and
`/thumbs/{sha}.png` send an ETag (the thumbnail's names its width and display
flag) and answer a matching If-None-Match (RFC 9110 weak comparison, `*`
included) with 304 and no body, once the object is known to exist.
"""

from __future__ import annotations

import base64
import functools
import os
import re
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

from jinja2 import Environment, FileSystemLoader, select_autoescape
from starlette.applications import Starlette
from starlette.convertors import Convertor, register_url_convertor
from starlette.datastructures import MutableHeaders
from starlette.exceptions import HTTPException
from starlette.middleware import Middleware
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, Response
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from catalog import ObjectStore, Workspace
from configuration.vocabulary import DISPLAY_REFERRED_IMAGES, ERROR_IMAGE_SCALES, ERROR_IMAGES
from web import gallery_data
from web.images import (
    CHART_MAX_WIDTH,
    THUMBNAIL_MAX_WIDTH,
    calibrated_chart_png,
    half_float_buffer,
    legend_colours,
    rgb_of,
    thumbnail_png,
)

HERE = Path(__file__).parent
THUMBNAIL_CACHE_SIZE = 2048
_SHA256 = re.compile(r"[0-9a-f]{64}")
_IMMUTABLE = {"Cache-Control": "public, max-age=31536000, immutable"}
_SECURITY = {"X-Content-Type-Options": "nosniff", "Content-Security-Policy": "default-src 'self'; img-src 'self' data:"}


class RowId(Convertor):
    """A catalogue row id in a path (`{shot_id:row_id}`): 1 to 18 digits, so that it fits SQLite's 64-bit
    integers; a longer or signed one matches no route (404, not a 500 from int() or from SQLite)."""

    regex = "[0-9]{1,18}"

    def convert(self, value: str) -> int:
        return int(value)

    def to_string(self, value: int) -> str:
        return str(value)


register_url_convertor("row_id", RowId())  # Starlette's registry of path types, by name: idempotent


class SecurityHeaders:
    """ASGI middleware: `_SECURITY`'s headers on every HTTP response (pages, JSON, images, static files,
    304s, every 4xx), unless the handler set its own."""

    def __init__(self, app) -> None:
        self.app = app

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_with_headers(message) -> None:
            if message["type"] == "http.response.start":
                headers = MutableHeaders(scope=message)
                for name, value in _SECURITY.items():
                    headers.setdefault(name, value)
            await send(message)

        await self.app(scope, receive, send_with_headers)


def create_app(workspace_root: str | os.PathLike) -> Starlette:
    """The gallery of the workspace at `workspace_root` (opened read-only on every request)."""
    root = Path(workspace_root)
    Workspace(root, read_only=True).close()  # fail now, with the reason, rather than on every request
    app = Starlette(routes=_routes(), middleware=[Middleware(SecurityHeaders)])
    app.state.workspace_root = root
    app.state.templates = _templates()
    app.state.thumbnail = functools.lru_cache(maxsize=THUMBNAIL_CACHE_SIZE)(functools.partial(_render_thumbnail, root))
    return app


def _routes() -> list:
    return [
        Route("/", index),
        Route("/s/{session}", session_page),
        Route("/s/{session}/m/{material}", material_page),
        Route("/s/{session}/shot/{shot_id:row_id}", shot_page),
        Route("/s/{session}/calibration", calibration_page),
        Route("/s/{session}/calibration/{calibration_id:row_id}/chart.png", calibration_chart),
        Route("/s/{session}/calibration/{calibration_id:row_id}/report.png", calibration_report),
        Route("/api/sessions", api_sessions),
        Route("/api/s/{session}", api_materials),
        Route("/api/s/{session}/m/{material}", api_configurations),
        Route("/api/s/{session}/shot/{shot_id:row_id}", api_shot),
        Route("/api/s/{session}/calibration", api_calibration),
        Route("/objects/{sha}.f16", linear_image),
        Route("/thumbs/{sha}.png", thumbnail),
        Mount("/static", app=StaticFiles(directory=HERE / "static"), name="static"),
    ]


def _templates() -> Environment:
    templates = Environment(loader=FileSystemLoader(HERE / "templates"), autoescape=select_autoescape(["html"]))
    templates.filters["q"] = url_segment
    templates.filters["num"] = _number
    templates.filters["error_label"] = lambda name: ERROR_IMAGE_SCALES[name].label
    templates.filters["shutter"] = _shutter
    templates.filters["placement"] = _placement
    templates.globals["error_images"] = list(ERROR_IMAGES)
    templates.globals["display_referred_images"] = list(DISPLAY_REFERRED_IMAGES)
    templates.globals["legends"] = _legends()
    return templates


def _legends() -> dict[str, dict]:
    """Each error image's legend as the viewer draws it: its scale (the vocabulary's) and its colour bar."""
    return {name: {**asdict(scale), "linear": scale.colormap is None, "colours": legend_colours(name)}
            for name, scale in ERROR_IMAGE_SCALES.items()}  # fmt: skip


def _render_thumbnail(root: Path, sha: str, width: int, display: bool) -> bytes:
    """The PNG thumbnail of object `sha` (which the caller has checked with `_object_file`): read from the
    store alone, no second catalogue connection."""
    store = ObjectStore(root / "objects", create=False)
    return thumbnail_png(rgb_of(store.get(sha)), width, display_referred=display)


# -- helpers --------------------------------------------------------------------------------


def _open_workspace(request: Request) -> Workspace:
    return Workspace(request.app.state.workspace_root, read_only=True)


def _object_file(workspace: Workspace, sha: str) -> Path:
    """The store file of a catalogued object, or 404: only a 64-hex name, known to the catalogue,
    a regular file (not a symlink) whose real path lies inside the object store."""
    if not _SHA256.fullmatch(sha) or not workspace.database.knows_object(sha):
        raise HTTPException(404, "no such image")
    path = workspace.objects.path(sha)
    store = workspace.objects.root.resolve()
    if path.is_symlink() or path.parent.is_symlink() or not path.is_file():
        raise HTTPException(404, "no such image")
    if store not in path.resolve().parents:
        raise HTTPException(404, "no such image")
    return path


def _page(request: Request, name: str, **context) -> HTMLResponse:
    html = request.app.state.templates.get_template(name).render(request=request, **context)
    return HTMLResponse(html, headers=_SECURITY)


def _data(request: Request, function: Callable, *args, **kwargs):
    """`function(workspace, *args, **kwargs)`; its NotFound is 404, its ValueError 400 (their messages with
    what they echo of the request shortened, `_shortened`)."""
    with _open_workspace(request) as workspace:
        try:
            return function(workspace, *args, **kwargs)
        except gallery_data.NotFound as error:
            raise HTTPException(404, _shortened(request, str(error))) from None
        except ValueError as error:
            raise HTTPException(400, _shortened(request, str(error))) from None


_ECHO_LIMIT = 64  # characters of one request parameter that an error's body repeats
_MESSAGE_LIMIT = 480  # characters of an error's body in all


def _shortened(request: Request, message: str) -> str:
    """`message` with each long request parameter it repeats cut to `_ECHO_LIMIT` characters (and its
    length said), then cut in the middle to `_MESSAGE_LIMIT`: a 100 kB `sort` is not sent back."""
    values = {*request.query_params.values(), *(str(v) for v in request.path_params.values())}
    for value in sorted(values, key=len, reverse=True):
        if len(value) > _ECHO_LIMIT and value in message:
            message = message.replace(value, f"{value[:_ECHO_LIMIT]}… ({len(value)} characters)")
    if len(message) > _MESSAGE_LIMIT:
        half = _MESSAGE_LIMIT // 2
        message = f"{message[:half]} … {message[-half:]}"
    return message


def _configuration_query(request: Request) -> dict:
    query = request.query_params
    try:
        number = int(query.get("page", "1"))
    except ValueError:
        raise HTTPException(400, "page: expected a whole number") from None
    return {"sort": query.get("sort", "shot"), "model": query.get("model") or None,
            "descending": query.get("order", "asc") == "desc", "split": query.get("split") or None,
            "page": number}  # fmt: skip


_ENTITY_TAG = re.compile(r'(?:W/)?("[^"]*")')


def _not_modified(request: Request, etag: str) -> bool:
    """Whether If-None-Match matches `etag` by RFC 9110's weak comparison (`*` matches anything
    that exists: the caller has checked)."""
    fields = request.headers.getlist("if-none-match")
    if not fields:
        return False
    value = ", ".join(fields)
    if value.strip() == "*":
        return True
    opaque = etag.removeprefix("W/")
    return any(tag == opaque for tag in _ENTITY_TAG.findall(value))


def _unchanged(etag: str) -> Response:
    return Response(status_code=304, headers={**_IMMUTABLE, "ETag": etag})


# -- pages ----------------------------------------------------------------------------------


def index(request: Request) -> Response:
    return _page(request, "index.html", sessions=_data(request, gallery_data.sessions))


def session_page(request: Request) -> Response:
    return _page(request, "session.html", **_data(request, gallery_data.materials, _name(request, "session")))


def material_page(request: Request) -> Response:
    data = _data(request, gallery_data.configurations, _name(request, "session"), _name(request, "material"),
                 **_configuration_query(request))  # fmt: skip
    return _page(request, "material.html", **data)


def shot_page(request: Request) -> Response:
    data = _data(request, gallery_data.shot, _name(request, "session"), request.path_params["shot_id"])
    return _page(request, "shot.html", shot=data)


def calibration_page(request: Request) -> Response:
    return _page(request, "calibration.html", calibration=_data(request, gallery_data.calibration,
                                                                _name(request, "session")))  # fmt: skip


# -- JSON -----------------------------------------------------------------------------------


def api_sessions(request: Request) -> Response:
    return JSONResponse({"sessions": _data(request, gallery_data.sessions)})


def api_materials(request: Request) -> Response:
    return JSONResponse(_data(request, gallery_data.materials, _name(request, "session")))


def api_configurations(request: Request) -> Response:
    return JSONResponse(_data(request, gallery_data.configurations, _name(request, "session"),
                              _name(request, "material"), **_configuration_query(request)))  # fmt: skip


def api_shot(request: Request) -> Response:
    return JSONResponse(_data(request, gallery_data.shot, _name(request, "session"), request.path_params["shot_id"]))


def api_calibration(request: Request) -> Response:
    return JSONResponse(_data(request, gallery_data.calibration, _name(request, "session")))


# -- a calibration's pictures ---------------------------------------------------------------


def _calibration_of(request: Request, workspace: Workspace):
    """The calibration the path names, if it is the path's session's; else 404."""
    try:
        return gallery_data.calibration_record(workspace, _name(request, "session"),
                                               request.path_params["calibration_id"])  # fmt: skip
    except gallery_data.NotFound as error:
        raise HTTPException(404, str(error)) from None


def calibration_chart(request: Request) -> Response:
    """The calibration's chart photograph with its matrix applied, tone-mapped, `w` pixels wide (default and
    most CHART_MAX_WIDTH; never upscaled). Immutable: a calibration's matrix and image never change."""
    try:
        width = int(request.query_params.get("w", str(CHART_MAX_WIDTH)))
    except ValueError:
        raise HTTPException(400, "w: expected a whole number of pixels") from None
    if not 8 <= width <= CHART_MAX_WIDTH:
        raise HTTPException(400, f"w: expected 8 .. {CHART_MAX_WIDTH}")
    with _open_workspace(request) as workspace:
        stored = _calibration_of(request, workspace)
        sha = workspace.images.get(stored.image_id).object_sha256
        _object_file(workspace, sha)
        etag = f'"calibration-{stored.id}-{sha}-w{width}"'
        if _not_modified(request, etag):
            return _unchanged(etag)
        rgb = rgb_of(workspace.objects.get(sha))
    png = calibrated_chart_png(rgb, stored.matrix, width, gallery_data.display_white(stored.report))
    headers = {**_IMMUTABLE, "ETag": etag, "X-Content-Type-Options": "nosniff"}
    return Response(png, media_type="image/png", headers=headers)


def calibration_report(request: Request) -> Response:
    """The report PNG the calibration names, only when it is a regular file in the workspace's reports/
    (`gallery_data.calibration_report_file`); else 404. Revalidated by its size and modification time."""
    with _open_workspace(request) as workspace:
        stored = _calibration_of(request, workspace)
        path = gallery_data.calibration_report_file(workspace, stored.report)
    if path is None:
        raise HTTPException(404, "this calibration's report PNG is not in the workspace's reports/")
    status = path.stat()
    etag = f'"calibration-{stored.id}-report-{status.st_size}-{status.st_mtime_ns}"'
    headers = {"Cache-Control": "no-cache", "ETag": etag, "X-Content-Type-Options": "nosniff"}
    if _not_modified(request, etag):
        return Response(status_code=304, headers=headers)
    return Response(path.read_bytes(), media_type="image/png", headers=headers)


# -- images ---------------------------------------------------------------------------------


def linear_image(request: Request) -> Response:
    """The object's linear RGB as half floats; its size in X-Width / X-Height."""
    sha = request.path_params["sha"]
    etag = f'"{sha}"'
    with _open_workspace(request) as workspace:
        _object_file(workspace, sha)
        if _not_modified(request, etag):
            return _unchanged(etag)
        rgb = rgb_of(workspace.objects.get(sha))
    headers = {**_IMMUTABLE, "X-Width": str(rgb.shape[1]), "X-Height": str(rgb.shape[0]), "ETag": etag}
    return Response(half_float_buffer(rgb), media_type="application/octet-stream", headers=headers)


def thumbnail(request: Request) -> Response:
    """A tone-mapped PNG `w` pixels wide (`display=1`: a display-referred image, shown as it is)."""
    sha = request.path_params["sha"]
    try:
        width = int(request.query_params.get("w", "160"))
    except ValueError:
        raise HTTPException(400, "w: expected a whole number of pixels") from None
    if not 8 <= width <= THUMBNAIL_MAX_WIDTH:
        raise HTTPException(400, f"w: expected 8 .. {THUMBNAIL_MAX_WIDTH}")
    display = request.query_params.get("display") == "1"
    etag = f'"{sha}-w{width}-{"display" if display else "scene"}"'
    with _open_workspace(request) as workspace:
        _object_file(workspace, sha)
    if _not_modified(request, etag):
        return _unchanged(etag)
    png = request.app.state.thumbnail(sha, width, display)
    return Response(png, media_type="image/png", headers={**_IMMUTABLE, "ETag": etag})


# -- names in URLs --------------------------------------------------------------------------

_PLAIN_NAME = re.compile(r"[A-Za-z0-9._-]+")


def url_segment(name) -> str:
    """A session or material name as one URL path segment: itself when it is plain (letters, digits,
    . _ -), else "~" and its UTF-8 in URL-safe base64. Percent-encoding would not do: servers and
    clients decode a path a different number of times before routing, and a decoded "/" splits it."""
    name = str(name)
    if _PLAIN_NAME.fullmatch(name) and name not in (".", ".."):
        return name
    return "~" + base64.urlsafe_b64encode(name.encode()).decode().rstrip("=")


def _name(request: Request, key: str) -> str:
    segment = request.path_params[key]
    if not segment.startswith("~"):
        return segment
    try:
        return base64.urlsafe_b64decode(segment[1:] + "=" * (-len(segment[1:]) % 4)).decode()
    except (ValueError, UnicodeDecodeError):
        raise HTTPException(404, "no such name") from None


def _shutter(exposure_s) -> str:
    """An exposure time as a camera says it: 1/125 s below a second, else seconds."""
    if not isinstance(exposure_s, int | float) or not exposure_s > 0:
        return "–"
    return f"1/{1 / exposure_s:.4g} s" if exposure_s < 1 else f"{exposure_s:.4g} s"


_UNITS = {"_m": ("mm", 1000.0), "_mm": ("mm", 1.0), "_deg": ("°", 1.0)}  # a field's name suffix: shown unit, factor


def _placement(fields: dict | None) -> str:
    """A placement's fields in words, each in the unit its name carries (metres as mm): "size 50 × 50 mm; rotation
    0°"."""
    if not fields:
        return "–"
    said = []
    for key, value in fields.items():
        suffix = next((s for s in _UNITS if key.endswith(s)), "")
        unit, factor = _UNITS.get(suffix, ("", 1.0))
        values = value if isinstance(value, list | tuple) else [value]
        numbers = " × ".join(_number(v * factor if isinstance(v, int | float) else v) for v in values)
        said.append(f"{key.removesuffix(suffix).replace('_', ' ')} {numbers}{' ' if unit == 'mm' else ''}{unit}")
    return "; ".join(said)


def _number(value, digits: int = 4) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)
