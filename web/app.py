"""The FastAPI application: the JSON API under /api, the HTML pages, static files.

`create_app()` builds it; `vsss serve` runs it with uvicorn beside the tournament worker.
Every error a client can cause comes back as JSON `{"detail": "<what is wrong>"}` from /api
routes and as an HTML page elsewhere; an unexpected exception is logged and answered as a
JSON or HTML 500 that names no internals (the tests and schemathesis check none happens).
"""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline
from starlette.exceptions import HTTPException as StarletteHTTPException

from web.deps import AppState
from web.services import ServiceError

log = logging.getLogger("vsss.web")

API_PREFIX = "/api"
UPLOAD_PATHS = ("/api/agents", "/agents/upload")
UPLOAD_OVERHEAD_BYTES = 64 * 1024  # multipart boundaries, headers and the token field


def _allowed_methods(request: Request) -> list[str]:
    """Every method some route serves at the request's path."""
    methods: set[str] = set()
    for route in request.app.router.routes:
        regex, route_methods = getattr(route, "path_regex", None), getattr(route, "methods", None)
        if regex is not None and route_methods and regex.match(request.url.path):
            methods |= set(route_methods)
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


def create_app(*, viewer_url: str | None = None) -> FastAPI:
    """The whole service. `viewer_url` is the Rerun web viewer the match pages embed."""
    from web.routes import agents, league, pages, replays, tournaments

    # FastAPIOffline: the /docs and /redoc pages load Swagger UI and ReDoc from files in the
    # package, not from a CDN
    app = FastAPIOffline(
        title="vsss-league",
        summary="Tournaments and ratings for IEEE VSSS 3v3 reinforcement-learning teams.",
        version="0.1.0",
    )
    # all of this app's process state: the database, caches, the viewer (web.deps reads it)
    app.state.web = AppState(viewer_url=viewer_url)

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

    @app.middleware("http")
    async def _refuse_oversized_uploads(request: Request, call_next):
        # FastAPI parses a multipart body (to disk) before any dependency runs, the token
        # check included: refuse a body that announces itself too large before reading it
        if request.method == "POST" and request.url.path in UPLOAD_PATHS:
            from league.settings import get_settings

            limit = get_settings().max_upload_bytes + UPLOAD_OVERHEAD_BYTES
            length = request.headers.get("content-length", "")
            if length.isdigit() and int(length) > limit:
                return error_response(
                    request, 413, f"the upload is {int(length):,} bytes, over the limit of "
                    f"{get_settings().max_upload_bytes:,}"
                )  # fmt: skip
        return await call_next(request)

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
        return error_response(request, 500, "internal error: the server logged the details")

    app.include_router(agents.router)
    app.include_router(tournaments.router)
    app.include_router(league.router)
    app.include_router(replays.router)
    app.include_router(pages.router)
    app.mount("/static", StaticFiles(packages=[("web", "static")]), name="static")
    return app
