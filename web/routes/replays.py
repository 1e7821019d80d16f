"""Match replays over HTTP: `GET /api/matches/{id}/replay.rrd` and the match page's viewer.

The .rrd is built from the stored trajectory on first request and cached under
`<data dir>/replays/` (rebuilt when the trajectory is newer). The viewer fragment embeds the
Rerun web viewer that `web.viewer.start_web_viewer` serves from the installed rerun-sdk (no
CDN), pointed at that URL, with a download link and the command to open the file locally.
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import FileResponse

from league.replays import ReplayError, replay_file
from web.deps import DatabaseDep, SettingsDep
from web.schemas import ErrorPublic, IdPath, errors

router = APIRouter(tags=["matches"])
RRD_MEDIA_TYPE = "application/x-rerun"


@router.get(
    "/api/matches/{match_id}/replay.rrd",
    response_class=FileResponse,
    responses={
        200: {"content": {RRD_MEDIA_TYPE: {}}, "description": "the Rerun recording"},
        **errors(404, 422),
        404: {"model": ErrorPublic, "description": "no such match, or it has no replay"},
    },
)
def get_replay(
    match_id: IdPath,
    db: DatabaseDep,
    cfg: SettingsDep,
) -> FileResponse:
    """The match's Rerun recording (open it with `rerun FILE` or the web viewer)."""
    try:
        path = replay_file(db, match_id, cfg.data_dir)
    except ReplayError as err:
        raise HTTPException(status_code=404, detail=str(err)) from None
    return FileResponse(path, media_type=RRD_MEDIA_TYPE, filename=f"match-{match_id}.rrd")


def viewer_fragment(request: Request, match_id: int, *, viewer_url: str | None) -> str:
    """The match page's replay section (HTML), for the web pages to include."""
    from jinja2 import Environment, PackageLoader, select_autoescape

    env = Environment(loader=PackageLoader("web", "templates"), autoescape=select_autoescape())
    rrd_url = str(request.url_for("get_replay", match_id=match_id))
    return env.get_template("fragments/replay.html").render(
        match_id=match_id, rrd_url=rrd_url, viewer_url=viewer_url
    )
