"""The FastAPI application: the JSON API under /api, the HTML pages, static files.

`create_app()` builds it; `vsss serve` runs it with uvicorn beside the tournament worker.
Every error a client can cause comes back as JSON `{"detail": "<what is wrong>"}` from /api
routes and as an HTML page elsewhere; an unexpected exception is logged and answered as a
JSON or HTML 500 that names no internals (the tests and schemathesis check none happens).
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import AsyncIterator

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.formparsers import MultiPartParser
from starlette.routing import Match, Mount

from league.settings import get_settings
from web.conditional import ConditionalGet
from web.deps import AppState
from web.middleware import (
    UPLOAD_OVERHEAD_BYTES,
    BodyLimit,
    HeadAsGet,
    SecurityHeaders,
    content_security_policy,
    set_security_headers,
    viewer_origin,
)
from web.services import ServiceError

log = logging.getLogger("vsss.web")

API_PREFIX = "/api"
DOCS_PATHS = ("/docs", "/redoc")  # Swagger UI and ReDoc
PROBED_METHODS = ("GET", "POST", "PUT", "PATCH", "DELETE")


def _allowed_methods(request: Request) -> list[str]:
    """Every method some route serves at the request's path, HEAD wherever GET is (the
    HeadAsGet middleware answers it). Each method is asked of the router's own matching
    (FastAPI nests included routers, so a flat walk of the routes sees none of theirs); a
    mount matches any method, and ours serve static files: GET only."""
    methods: set[str] = set()
    # inside a mount the scope's root_path is the mount's; match from the app's root
    root = request.scope.get("app_root_path", request.scope.get("root_path", ""))
    for method in PROBED_METHODS:
        scope = {**request.scope, "method": method, "root_path": root}
        for route in request.app.router.routes:
            match, _ = route.matches(scope)
            if match is Match.FULL:
                methods.add("GET" if isinstance(route, Mount) else method)
    if "GET" in methods:
        methods.add("HEAD")
    return sorted(methods)


def _wants_json(request: Request) -> bool:
    return request.url.path.startswith(API_PREFIX) or request.url.path in ("/openapi.json",)


def error_response(request: Request, status: int, message: str, **extra) -> Response:
    """JSON for the API, an HTML page for everything else."""
    if _wants_json(request):
        return JSONResponse({"detail": message, **extra}, status_code=status)
    from web.routes.pages import error_page

    return error_page(request, status, message)


def _validation_message(err: RequestValidationError) -> str:
    parts = []
    for e in err.errors():
        where = ".".join(str(p) for p in e.get("loc", ()) if p not in ("body", "query", "path"))
        parts.append(f"{where or 'request'}: {e.get('msg', 'invalid')}")
    return "; ".join(parts) or "the request is not valid"


# an upload file older than this at start-up is no running upload's (several server processes
# may share the data directory, and another one may be writing its file now)
ORPHANED_UPLOAD_AGE_S = 300.0


@contextlib.asynccontextmanager
async def _lifespan(app: FastAPI) -> AsyncIterator[None]:
    """At start-up, remove the upload files a killed server left in the bundle directory and
    extract the viewer's files (in the background) if this app serves the viewer."""
    from web.services import remove_orphaned_uploads

    removed = remove_orphaned_uploads(get_settings(), older_than_s=ORPHANED_UPLOAD_AGE_S)
    if removed:
        log.warning("removed %d upload file(s) an interrupted upload left behind", removed)
    if app.state.web.viewer_assets is not None:
        from web.viewer import prepare_in_background

        prepare_in_background(app.state.web.viewer_assets)
    yield


def create_app(*, viewer_url: str | None = None) -> FastAPI:
    """The whole service. `viewer_url` is the Rerun web viewer the match pages embed: the
    app's own under `/viewer/` when it is that path (`web.viewer.VIEWER_PATH`, what
    `vsss serve` passes), which this app then serves, on the replays' origin."""
    from web.routes import agents, ladder, league, pages, replays, tournaments
    from web.viewer import VIEWER_PATH, ViewerAssets

    # FastAPIOffline: the /docs and /redoc pages load Swagger UI and ReDoc from files in the
    # package, not from a CDN
    app = FastAPIOffline(
        title="vsss-league",
        summary="Tournaments and ratings for IEEE VSSS 3v3 reinforcement-learning teams.",
        version="0.1.0",
        docs_url=DOCS_PATHS[0],
        redoc_url=DOCS_PATHS[1],
        lifespan=_lifespan,
    )
    # all of this app's process state: the database, caches, the viewer (web.deps reads it)
    app.state.web = AppState(viewer_url=viewer_url)
    no_script_policy = content_security_policy(frame_origin=viewer_origin(viewer_url))

    @app.exception_handler(ServiceError)
    async def _service_error(request: Request, err: ServiceError) -> Response:
        return error_response(request, err.status, err.message)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, err: StarletteHTTPException) -> Response:
        response = error_response(request, err.status_code, str(err.detail))
        for key, value in (err.headers or {}).items():
            response.headers[key] = value
        if err.status_code == 405:  # Starlette names only the first route's methods on a path
            response.headers["Allow"] = ", ".join(_allowed_methods(request))
        return response

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, err: RequestValidationError) -> Response:
        errors = [{k: v for k, v in e.items() if k in ("loc", "msg", "type")} for e in err.errors()]
        if _wants_json(request):
            return JSONResponse(
                {"detail": _validation_message(err), "errors": errors}, status_code=422
            )
        return error_response(request, 422, _validation_message(err))

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, err: Exception) -> Response:
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        response = error_response(request, 500, "internal error: the server logged the details")
        # Starlette answers this outside every middleware, SecurityHeaders included
        set_security_headers(response.headers, policy=no_script_policy)
        return response

    app.include_router(agents.router)
    app.include_router(tournaments.router)
    app.include_router(league.router)
    app.include_router(ladder.router)
    app.include_router(replays.router)
    viewer_pages: list[str] = []
    if viewer_url == VIEWER_PATH:
        app.state.web.viewer_assets = ViewerAssets(get_settings().data_dir / "viewer")
        app.include_router(replays.viewer_router)
        viewer_pages = [VIEWER_PATH, VIEWER_PATH + "index.html"]
    app.include_router(ladder.pages)
    app.include_router(pages.router)
    app.mount("/static", StaticFiles(packages=[("web", "static")]), name="static")

    # the last added runs first: HeadAsGet, SecurityHeaders, ConditionalGet, BodyLimit, then
    # the routes. The
    # body limit sees the bytes as they stream in, before FastAPI parses a form or a dependency
    # checks a token
    app.add_middleware(BodyLimit, error=error_response)
    app.add_middleware(ConditionalGet)  # ETags and 304s for what the routes did not tag
    # (FastAPIOffline serves the docs pages itself: app.docs_url and app.redoc_url are None)
    script_pages = [*DOCS_PATHS, app.swagger_ui_oauth2_redirect_url]
    app.add_middleware(
        SecurityHeaders,
        viewer_url=viewer_url,
        script_pages=script_pages,
        viewer_pages=viewer_pages,
    )
    app.add_middleware(HeadAsGet)
    # Starlette spools an uploaded file over 1 MB to the system's temporary directory, outside
    # the data directory, before the token is checked. BodyLimit caps an upload's whole body
    # at this size, so keep every upload in memory up to it: no file is ever written, none is
    # left behind. (A class attribute: the one knob Starlette gives; the largest app wins.)
    spool = get_settings().max_upload_bytes + UPLOAD_OVERHEAD_BYTES
    MultiPartParser.spool_max_size = max(MultiPartParser.spool_max_size, spool)
    return app


# `vsss serve --web-processes N` sets this for its web processes: the `viewer_url` that
# `create_served_app` passes on (empty: no viewer)
VIEWER_URL_ENV = "VSSS_VIEWER_URL"


def create_served_app() -> FastAPI:
    """`create_app` for uvicorn's worker processes, as an import string with factory=True
    (`web.app:create_served_app`): the viewer URL from `VSSS_VIEWER_URL`, which `vsss serve`
    sets for them. An app that cannot be built exits with uvicorn's start-up failure code (3),
    on which its supervisor stops instead of restarting the process again and again."""
    try:
        return create_app(viewer_url=os.environ.get(VIEWER_URL_ENV) or None)
    except Exception:
        log.exception("cannot build the app")
        raise SystemExit(3) from None
