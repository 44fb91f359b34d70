"""The gallery: a Starlette app made from a workspace folder, no module-level state, read-only.

Pages: sessions -> a session's materials (mean errors per model, fit against
held-out) -> a material's configurations (thumbnails, sortable, filterable,
paginated) -> one configuration (the viewer), and a session's calibration.
`/api/...` serves the same data as JSON. Images are served only by content
hash, only when the catalogue knows the object and the file is a plain file
inside the object store (no symlink); anything else is 404. Every route is GET.
"""

from __future__ import annotations

import base64
import functools
import os
import re
from pathlib import Path

from jinja2 import Environment, FileSystemLoader, select_autoescape
from starlette.applications import Starlette
from starlette.exceptions import HTTPException
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, Response
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from catalog import Workspace
from configuration.vocabulary import DISPLAY_REFERRED_IMAGES
from web import gallery_data
from web.images import THUMBNAIL_MAX_WIDTH, half_float_buffer, rgb_of, thumbnail_png

HERE = Path(__file__).parent
_SHA256 = re.compile(r"[0-9a-f]{64}")
_IMMUTABLE = {"Cache-Control": "public, max-age=31536000, immutable"}
_SECURITY = {"X-Content-Type-Options": "nosniff", "Content-Security-Policy": "default-src 'self'; img-src 'self' data:"}


def create_app(workspace_root: str | os.PathLike) -> Starlette:
    """The gallery of the workspace at `workspace_root` (opened read-only on every request)."""
    root = Path(workspace_root)
    Workspace(root, read_only=True).close()  # fail now, with the reason, rather than on every request
    templates = Environment(loader=FileSystemLoader(HERE / "templates"), autoescape=select_autoescape(["html"]))
    templates.filters["q"] = url_segment
    templates.filters["num"] = _number
    templates.globals["display_referred"] = DISPLAY_REFERRED_IMAGES

    def open_workspace() -> Workspace:
        return Workspace(root, read_only=True)

    def object_file(workspace: Workspace, sha: str) -> Path:
        """The store file of a catalogued object, or 404: only a 64-hex name, known to the catalogue,
        a regular file (not a symlink) whose real path lies inside the object store."""
        if not _SHA256.fullmatch(sha) or not workspace.has_object(sha):
            raise HTTPException(404, "no such image")
        path = workspace.objects.path(sha)
        store = workspace.objects.root.resolve()
        if path.is_symlink() or path.parent.is_symlink() or not path.is_file():
            raise HTTPException(404, "no such image")
        if store not in path.resolve().parents:
            raise HTTPException(404, "no such image")
        return path

    @functools.lru_cache(maxsize=2048)
    def cached_thumbnail(sha: str, width: int, display: bool) -> bytes:
        with open_workspace() as workspace:
            object_file(workspace, sha)
            return thumbnail_png(rgb_of(workspace.objects.get(sha)), width, display_referred=display)

    def page(name: str, request: Request, **context) -> HTMLResponse:
        html = templates.get_template(name).render(request=request, **context)
        return HTMLResponse(html, headers=_SECURITY)

    def data_or_404(function, *args, **kwargs):
        with open_workspace() as workspace:
            try:
                return function(workspace, *args, **kwargs)
            except gallery_data.NotFound as error:
                raise HTTPException(404, str(error)) from None
            except ValueError as error:
                raise HTTPException(400, str(error)) from None

    def configuration_query(request: Request) -> dict:
        query = request.query_params
        try:
            number = int(query.get("page", "1"))
        except ValueError:
            raise HTTPException(400, "page: expected a whole number") from None
        return {"sort": query.get("sort", "shot"), "model": query.get("model") or None,
                "descending": query.get("order", "asc") == "desc", "split": query.get("split") or None,
                "page": number}  # fmt: skip

    # -- pages ------------------------------------------------------------------------

    async def index(request: Request):
        return page("index.html", request, sessions=data_or_404(gallery_data.sessions))

    async def session_page(request: Request):
        data = data_or_404(gallery_data.materials, _name(request, "session"))
        return page("session.html", request, **data)

    async def material_page(request: Request):
        data = data_or_404(gallery_data.configurations, _name(request, "session"), _name(request, "material"),
                           **configuration_query(request))  # fmt: skip
        return page("material.html", request, **data)

    async def shot_page(request: Request):
        data = data_or_404(gallery_data.shot, _name(request, "session"), request.path_params["shot_id"])
        return page("shot.html", request, shot=data)

    async def calibration_page(request: Request):
        data = data_or_404(gallery_data.calibration, _name(request, "session"))
        return page("calibration.html", request, calibration=data)

    # -- JSON ---------------------------------------------------------------------------

    async def api_sessions(request: Request):
        return JSONResponse({"sessions": data_or_404(gallery_data.sessions)})

    async def api_materials(request: Request):
        return JSONResponse(data_or_404(gallery_data.materials, _name(request, "session")))

    async def api_configurations(request: Request):
        return JSONResponse(data_or_404(gallery_data.configurations, _name(request, "session"),
                                        _name(request, "material"), **configuration_query(request)))  # fmt: skip

    async def api_shot(request: Request):
        return JSONResponse(data_or_404(gallery_data.shot, _name(request, "session"), request.path_params["shot_id"]))

    async def api_calibration(request: Request):
        return JSONResponse(data_or_404(gallery_data.calibration, _name(request, "session")))

    # -- images -------------------------------------------------------------------------

    async def linear_image(request: Request):
        """The object's linear RGB as half floats; its size in X-Width / X-Height."""
        sha = request.path_params["sha"]
        with open_workspace() as workspace:
            object_file(workspace, sha)
            rgb = rgb_of(workspace.objects.get(sha))
        headers = {**_IMMUTABLE, "X-Width": str(rgb.shape[1]), "X-Height": str(rgb.shape[0]), "ETag": f'"{sha}"'}
        return Response(half_float_buffer(rgb), media_type="application/octet-stream", headers=headers)

    async def thumbnail(request: Request):
        sha = request.path_params["sha"]
        try:
            width = int(request.query_params.get("w", "160"))
        except ValueError:
            raise HTTPException(400, "w: expected a whole number of pixels") from None
        if not 8 <= width <= THUMBNAIL_MAX_WIDTH:
            raise HTTPException(400, f"w: expected 8 .. {THUMBNAIL_MAX_WIDTH}")
        display = request.query_params.get("display") == "1"
        return Response(cached_thumbnail(sha, width, display), media_type="image/png", headers=_IMMUTABLE)

    routes = [
        Route("/", index),
        Route("/s/{session}", session_page),
        Route("/s/{session}/m/{material}", material_page),
        Route("/s/{session}/shot/{shot_id:int}", shot_page),
        Route("/s/{session}/calibration", calibration_page),
        Route("/api/sessions", api_sessions),
        Route("/api/s/{session}", api_materials),
        Route("/api/s/{session}/m/{material}", api_configurations),
        Route("/api/s/{session}/shot/{shot_id:int}", api_shot),
        Route("/api/s/{session}/calibration", api_calibration),
        Route("/objects/{sha}.f16", linear_image),
        Route("/thumbs/{sha}.png", thumbnail),
        Mount("/static", app=StaticFiles(directory=HERE / "static"), name="static"),
    ]
    return Starlette(routes=routes)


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


def _number(value, digits: int = 4) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)
