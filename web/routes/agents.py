"""Agents over HTTP: upload a bundle, list and read agents, delete (or retire) one; an admin
transfers an agent name to another owner."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, File, Form, Response, UploadFile

from web import services, views
from web.deps import CurrentUser, DatabaseDep, SessionDep, SettingsDep
from web.schemas import (
    AgentChange,
    AgentDeleted,
    AgentDetail,
    AgentNamePath,
    AgentNamePublic,
    AgentNameTransfer,
    AgentPublic,
    IdPath,
    errors,
)

router = APIRouter(prefix="/api/agents", tags=["agents"])


@router.post(
    "",
    status_code=201,
    response_model=AgentPublic,
    response_description="the new agent",
    responses={
        200: {"model": AgentPublic, "description": "the same bundle was uploaded before"},
        **errors(400, 401, 403, 409, 413, 422, 429, 503),
    },
)
def upload_agent(
    bundle: Annotated[UploadFile, File(description="the agent bundle, a .zip")],
    response: Response,
    user: CurrentUser,
    db: DatabaseDep,
    cfg: SettingsDep,
    ladder: Annotated[
        bool, Form(description="join the standing ladder (rated automatically); false: stay off")
    ] = True,
) -> dict:
    """Register an uploaded bundle (201), or return the agent it already is (200).

    The bundle is validated in full (manifest, weights, a smoke test) before it is kept; a
    422 says what to fix. A new agent joins the ladder unless `ladder` is false (an agent
    uploaded before keeps its own setting).
    """
    limit = cfg.max_upload_bytes
    data = bundle.file.read(limit + 1)  # one byte over is enough to know it is too big
    if len(data) > limit:
        size = f"{bundle.size:,} bytes" if bundle.size else "over the limit"
        raise services.ServiceError(413, f"the upload is {size}; the limit is {limit:,} bytes")
    agent, created = services.upload_agent(db, cfg, user, data, ladder=ladder)
    if not created:
        response.status_code = 200
    return views.agent_view(agent)  # loaded before its session closed (no expire on commit)


@router.get("", response_model=list[AgentPublic], responses=errors(422))
def list_agents(session: SessionDep, include_retired: bool = False) -> list[dict]:
    """Every agent, by name and version; retired ones when `include_retired` is set."""
    return views.list_agents(session, include_retired=include_retired)


@router.get("/{agent_id}", response_model=AgentDetail, responses=errors(404, 422))
def get_agent(agent_id: IdPath, session: SessionDep) -> dict:
    """One agent, with the number of finished matches it played."""
    return views.get_agent(session, agent_id)


@router.delete("/{agent_id}", response_model=AgentDeleted, responses=errors(401, 403, 404, 422))
def delete_agent(
    agent_id: IdPath,
    user: CurrentUser,
    db: DatabaseDep,
    cfg: SettingsDep,
) -> dict:
    """Delete an agent you uploaded (an admin: any agent). One that results refer to is
    retired instead: kept with its matches, barred from new tournaments."""
    status = services.delete_agent(db, cfg, user, agent_id)
    return {"id": agent_id, "status": status}


@router.patch(
    "/{agent_id}", response_model=AgentPublic, responses=errors(400, 401, 403, 404, 409, 413, 422)
)
def change_agent(agent_id: IdPath, change: AgentChange, user: CurrentUser, db: DatabaseDep) -> dict:
    """Put an agent you uploaded (an admin: any agent) on the standing ladder, or take it
    off (`{"ladder": false}`): the ladder stops scheduling it, and its games stay on the
    board. A retired agent cannot join it (409)."""
    return views.agent_view(services.set_ladder(db, user, agent_id, change.ladder))


@router.post(
    "/names/{name}/transfer",
    response_model=AgentNamePublic,
    responses=errors(400, 401, 403, 404, 413, 422),
)
def transfer_name(
    name: AgentNamePath, body: AgentNameTransfer, user: CurrentUser, db: DatabaseDep
) -> dict:
    """Give an agent name to another user (admins only), claimed yet or not: from then on
    only they upload new versions under it. The name's agents keep their uploaders. A
    built-in team's name is no one's and cannot be transferred."""
    return services.transfer_name(db, user, name, body.to)
