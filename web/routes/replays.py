"""Match replays over HTTP: `GET /api/matches/{id}/replay.rrd` and the match page's viewer.

The .rrd is built from the stored trajectory on first request and cached under
`<data dir>/replays/` (rebuilt when the trajectory is newer) by the app's
`league.replays.ReplayCache`: one build per replay however many ask at once, two builds at a
time in all, and the directory kept under `VSSS_REPLAY_CACHE_MIB`, least recently used
first, never evicting a file while it is being sent. The viewer fragment embeds the Rerun web
viewer, pointed at that URL, with a download link and the command to open the file locally.

The viewer itself is served here too, under `/viewer/` (`web.viewer`: the files of the
installed rerun-sdk, no CDN), so that it and the replays share one origin: its fetch of the
.rrd needs no CORS, and one port (or one reverse proxy) serves everything. Only the viewer's
own few files are served; any other name is a 404.
"""

from __future__ import annotations

import functools
import weakref

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import FileResponse, RedirectResponse
from jinja2 import Environment, PackageLoader, Template, select_autoescape
from starlette.types import Receive, Scope, Send

from league.replays import ReplayBusy, ReplayError, ReplayLease
from web.deps import CachesDep, DatabaseDep, SettingsDep, app_state
from web.schemas import ErrorPublic, IdPath, errors
from web.viewer import VIEWER_FILES, VIEWER_PATH, ViewerUnavailable

router = APIRouter(tags=["matches"])
RRD_MEDIA_TYPE = "application/x-rerun"
MIB = 1024 * 1024
RETRY_AFTER_S = 5
VIEWER_MAX_AGE_S = 3600  # the files change only with the rerun-sdk; their ETag says when


class LeasedFileResponse(FileResponse):
    """A FileResponse that gives its replay's lease back once sent, or failed to send (and,
    should it never be sent at all, when it is dropped)."""

    def __init__(self, lease: ReplayLease, **kwargs) -> None:
        super().__init__(lease.path, **kwargs)
        self.lease = lease
        weakref.finalize(self, lease.release)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            await super().__call__(scope, receive, send)
        finally:
            self.lease.release()


@router.get(
    "/api/matches/{match_id}/replay.rrd",
    response_class=FileResponse,
    responses={
        200: {"content": {RRD_MEDIA_TYPE: {}}, "description": "the Rerun recording"},
        **errors(404, 422),
        404: {"model": ErrorPublic, "description": "no such match, or it has no replay"},
        503: {"model": ErrorPublic, "description": "replays are being built: try again"},
    },
)
def get_replay(
    match_id: IdPath,
    db: DatabaseDep,
    cfg: SettingsDep,
    caches: CachesDep,
) -> FileResponse:
    """The match's Rerun recording (open it with `rerun FILE` or the web viewer)."""
    try:
        lease = caches.replays.lease(
            db, match_id, data_dir=cfg.data_dir, cap_bytes=cfg.replay_cache_mib * MIB
        )
    except ReplayError as err:
        raise HTTPException(status_code=404, detail=str(err)) from None
    except ReplayBusy as err:
        raise HTTPException(
            status_code=503, detail=str(err), headers={"Retry-After": str(RETRY_AFTER_S)}
        ) from None
    return LeasedFileResponse(lease, media_type=RRD_MEDIA_TYPE, filename=f"match-{match_id}.rrd")


viewer_router = APIRouter(tags=["viewer"], include_in_schema=False)


@viewer_router.get(VIEWER_PATH.rstrip("/"))
def viewer_root() -> RedirectResponse:
    """`/viewer` -> `/viewer/` (the page loads its files by relative names)."""
    return RedirectResponse(VIEWER_PATH, status_code=308)


@viewer_router.get(VIEWER_PATH)
@viewer_router.get(VIEWER_PATH + "{name}")
def viewer_file(request: Request, name: str = "index.html") -> FileResponse:
    """One of the Rerun web viewer's files (`web.viewer.VIEWER_FILES`); open
    `/viewer/?url=<replay URL>` to watch a replay."""
    if name not in VIEWER_FILES:
        raise HTTPException(status_code=404, detail=f"the viewer has no file named {name!r}")
    try:
        path = app_state(request).viewer_assets.file(name)
    except (ViewerUnavailable, OSError) as err:
        reason = str(err) if isinstance(err, ViewerUnavailable) else "its files cannot be read"
        raise HTTPException(
            status_code=503, detail=f"the replay viewer is unavailable: {reason}"
        ) from None
    cache = "no-cache" if name == "index.html" else f"public, max-age={VIEWER_MAX_AGE_S}"
    return FileResponse(path, media_type=VIEWER_FILES[name], headers={"Cache-Control": cache})


@functools.cache
def _replay_template() -> Template:
    env = Environment(loader=PackageLoader("web", "templates"), autoescape=select_autoescape())
    return env.get_template("fragments/replay.html")


def viewer_fragment(request: Request, match_id: int, *, viewer_url: str | None) -> str:
    """The match page's replay section (HTML), for the web pages to include. The download
    link is relative; the viewer is given the replay's absolute URL, as this request reached
    the server (the pages put this into each response, never a cache): on the same origin
    when the viewer is the app's own (`VIEWER_PATH`). The viewer takes no relative URL (it
    reads one as a file path): behind a TLS proxy the scheme comes from its
    `X-Forwarded-Proto`, which uvicorn trusts from `FORWARDED_ALLOW_IPS` (default: loopback).
    """
    rrd_path = request.url_for("get_replay", match_id=match_id).path
    rrd_url = str(request.url_for("get_replay", match_id=match_id)) if viewer_url else None
    return _replay_template().render(
        match_id=match_id, rrd_path=rrd_path, rrd_url=rrd_url, viewer_url=viewer_url
    )
