"""The HTTP API's request and response models: what /openapi.json documents.

Responses are the dicts of `web.views`, validated against these models on the way out, so the
documentation cannot drift from what a route returns. Requests are bounded here (ids, lengths,
counts) so that nothing a client sends reaches the database out of range.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import Path, Query
from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictInt, field_validator

from league.models import MATCH_STATUSES, TOURNAMENT_STATUSES
from league.schedule import MAX_SEED, Format
from web.views import MAX_EVENTS_PER_PAGE, MAX_PAGE, MAX_PER_PAGE

MAX_ID = 2**31 - 1  # ids are INTEGER columns: 32 bits on PostgreSQL (SQLite has 64)
MAX_REF_CHARS = 200  # an agent name@version: names are 64 characters, versions 32

Mode = Literal["rsoccer", "match", "official"]  # arena.config.Mode's values
VariationProfile = Literal["deterministic", "standard", "noisy"]  # arena.variation.PROFILES
Side = Literal["blue", "yellow"]

# the parameters of paths and query strings, bounded like the bodies
IdPath = Annotated[int, Path(ge=1, le=MAX_ID)]
IdQuery = Annotated[int | None, Query(ge=1, le=MAX_ID)]
PageQuery = Annotated[int, Query(ge=1, le=MAX_PAGE, description="1 is the first page")]
PerPageQuery = Annotated[int, Query(ge=1, le=MAX_PER_PAGE)]
EventsPerPageQuery = Annotated[int, Query(ge=1, le=MAX_EVENTS_PER_PAGE)]
MatchStatus = Literal[MATCH_STATUSES]
TournamentStatus = Literal[TOURNAMENT_STATUSES]
MatchStatusQuery = Annotated[MatchStatus | None, Query()]
TournamentStatusQuery = Annotated[TournamentStatus | None, Query()]


class ErrorPublic(BaseModel):
    """Every error: `detail` says what is wrong; a 422 lists the invalid fields in `errors`."""

    detail: str
    errors: list[dict[str, Any]] | None = None


_ERRORS = {
    400: "the request is empty or malformed",
    401: "no API token, or one that is unknown or revoked",
    403: "the record or the name belongs to someone else, or is reserved",
    404: "no record with that id",
    409: "the request conflicts with the record's state",
    413: "the request body is over the size limit",
    422: "a parameter or the body is not valid; `detail` says which and why",
    429: "a quota of yours is used up for now; `detail` says which",
    503: "the service is busy (every validation slot taken): try again shortly",
}


def errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    """The `responses=` of a route that can answer these error statuses."""
    return {code: {"model": ErrorPublic, "description": _ERRORS[code]} for code in codes}


# --- agents -----------------------------------------------------------------------------------


class AgentRef(BaseModel):
    id: int
    label: str


class AgentPublic(BaseModel):
    """An agent; `label` is name@version (the name alone for a built-in)."""

    id: int
    name: str
    version: str
    label: str
    kind: str
    owner: str
    sha256: str | None = Field(description="the bundle's content hash (None for a built-in)")
    description: str | None
    manifest: dict[str, Any]
    created_at: str = Field(description="ISO 8601")
    retired_at: str | None
    retired: bool
    ladder: bool = Field(description="on the standing ladder (False: its owner kept it off)")


class AgentChange(BaseModel):
    """What an agent's owner (or an admin) may change: whether it is on the standing ladder."""

    model_config = ConfigDict(extra="forbid")

    ladder: StrictBool = Field(description="true: join the ladder; false: leave it")


class AgentDetail(AgentPublic):
    matches: int = Field(description="finished matches the agent played")


class AgentDeleted(BaseModel):
    id: int
    status: Literal["deleted", "retired"] = Field(
        description="retired (kept, barred from new tournaments) when results refer to it"
    )


# an agent name in a path: the manifest's pattern (league.registration.AGENT_NAME)
AgentNamePath = Annotated[str, Path(max_length=64, pattern=r"^[a-z0-9][a-z0-9._-]{0,63}$")]


class AgentNameTransfer(BaseModel):
    """Who an agent name goes to: a user's name, or None for the league's operator."""

    model_config = ConfigDict(extra="forbid")

    to: str | None = Field(
        max_length=64,
        pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$",  # league.users.USER_NAME
        description="a user's name; None: the operator",
    )


class AgentNamePublic(BaseModel):
    """An agent name and who may upload agents under it (None: the league's operator, who
    registers from the command line; admins act for the operator)."""

    name: str
    owner: str | None
    builtin: bool = Field(description="a built-in team's name: no bundle may take it")
    transferred_at: str | None = Field(description="ISO 8601")


# --- tournaments ------------------------------------------------------------------------------


def _agent_ref(value: int | str) -> int | str:
    """An id, or a name / name@version / built-in; a string of digits is read as an id."""
    if isinstance(value, int):
        if not 1 <= value <= MAX_ID:
            raise ValueError(f"an agent id must be between 1 and {MAX_ID}")
        return value
    text = value.strip()
    if not text:
        raise ValueError("an agent name must not be empty")
    if text.isdigit():
        if not text.isascii() or not 1 <= int(text) <= MAX_ID:
            raise ValueError(f"an agent id must be between 1 and {MAX_ID}")
        return int(text)
    return text


class TournamentCreate(BaseModel):
    """A tournament to schedule; the worker plays it, the request only stores it."""

    model_config = ConfigDict(extra="forbid")

    agents: list[StrictInt | Annotated[str, Field(max_length=MAX_REF_CHARS)]] = Field(
        min_length=2,
        max_length=64,
        description="agent ids or names (name@version, or a built-in: scripted, random, still)",
    )
    format: Format = "round-robin"
    matches_per_pair: int = Field(10, ge=1, le=1000)
    mode: Mode = "match"
    steps: int | None = Field(None, ge=1, le=100_000, description="None: the mode's length")
    seed: int = Field(1, ge=0, le=MAX_SEED)
    name: str | None = Field(None, max_length=200, pattern=r"^[^\x00]*$")
    variation: VariationProfile | None = Field(
        None,
        description="seeded opening perturbations and noise: deterministic, standard (opening "
        "variation) or noisy (variation, wheel and vision noise); None: standard, or "
        "deterministic in rsoccer mode",
    )

    @field_validator("agents")
    @classmethod
    def _refs(cls, value: list[int | str]) -> list[int | str]:
        return [_agent_ref(v) for v in value]


class Progress(BaseModel):
    planned: int
    finished: int = Field(description="matches played or failed")
    failed: int
    fraction: float
    eta_s: float | None = Field(description="seconds to go, while running")
    playing: int | None = Field(
        default=None, description="matches being played now (one tournament's view only)"
    )


class PairingPublic(BaseModel):
    agent_a: str
    agent_b: str
    games: int = Field(description="finished games between the two, both colours")
    distinct: int = Field(description="distinct games among them (by trajectory)")
    repeated: int = Field(description="games that replayed an earlier one")


class TournamentPublic(BaseModel):
    id: int
    name: str
    format: Format
    status: TournamentStatus
    seed: int
    config: dict[str, Any] = Field(description="the tournament config, as created")
    created_by: str | None
    created_at: str = Field(description="ISO 8601")
    started_at: str | None
    finished_at: str | None
    result: dict[str, Any] | None = Field(description="e.g. the SPRT decision")
    progress: Progress
    entries: list[AgentRef] = Field(description="the participants in seat order")
    pairings: list[PairingPublic] | None = Field(
        None, description="distinct games per pairing (one tournament's view only)"
    )


class TournamentPage(BaseModel):
    items: list[TournamentPublic]
    total: int
    page: int
    per_page: int


# --- ratings ----------------------------------------------------------------------------------


class LeaderboardRow(BaseModel):
    """One agent's results and ratings; intervals are 95%, None where not defined."""

    agent_id: int | None
    agent: str = Field(description="the agent's label")
    elo: float | None = Field(description="Bradley-Terry-Davidson Elo (mean 0)")
    elo_low: float | None
    elo_high: float | None
    openskill: float | None = Field(description="OpenSkill ordinal (mu - 3 sigma)")
    games: int
    wins: int
    draws: int
    losses: int
    score: float | None = Field(description="points per game (win 1, draw 0.5)")
    win_low: float | None
    win_high: float | None
    goals_for: int
    goals_against: int
    possession: float | None
    possession_low: float | None
    possession_high: float | None
    passes: float | None
    passes_low: float | None
    passes_high: float | None
    interceptions: float | None
    interceptions_low: float | None
    interceptions_high: float | None
    shots: float | None
    shots_low: float | None
    shots_high: float | None


class HeadToHead(BaseModel):
    """Square matrices over `agents` (Elo order): row agent against column agent."""

    agents: list[str]
    points: list[list[float | None]] = Field(description="points taken; None: never met")
    score: list[list[float | None]] = Field(description="points per game; None: never met")
    goal_diff: list[list[float | None]] = Field(description="goals for minus against")
    games: list[list[int]]


# --- the ladder -------------------------------------------------------------------------------

LadderModeQuery = Annotated[Mode, Query(description="the ladder's mode")]
LadderVariationQuery = Annotated[
    VariationProfile, Query(description="the ladder's variation profile")
]


class LadderRow(BaseModel):
    """One agent on the ladder's board; an agent on the roster with no game yet has no
    rating (None) and 0 games."""

    id: int | None = Field(description="the agent's id")
    label: str
    rating: float | None = Field(description="Bradley-Terry-Davidson Elo (mean 0)")
    low: float | None = Field(description="the 95 % interval's lower end")
    high: float | None = Field(description="the 95 % interval's upper end")
    games: int
    last_game_at: str | None = Field(description="ISO 8601: its last finished ladder match")


class LadderPublic(BaseModel):
    """A ladder (a standing tournament of format "ladder") and its stored board."""

    id: int = Field(description="the ladder's tournament id")
    name: str
    mode: str
    variation: str
    status: str
    intervals: Literal["bootstrap", "analytic"] | None = Field(
        description="how the board's intervals were computed (None: no board fitted yet)"
    )
    fitted_at: str | None = Field(description="ISO 8601: when the board was fitted")
    matches: int = Field(description="the recorded ladder matches the board reflects")
    recorded: int = Field(description="the ladder matches recorded now")
    rows: list[LadderRow]


class RatingPoint(BaseModel):
    """An agent's ladder rating as it was computed at one moment."""

    at: str = Field(description="ISO 8601")
    matches_seen: int = Field(description="the ladder's recorded matches at that moment")
    rating: float
    low: float | None
    high: float | None
    games: int


# --- matches ----------------------------------------------------------------------------------


class MatchPublic(BaseModel):
    id: int
    tournament_id: int | None
    ordinal: int = Field(description="order within the tournament")
    blue: AgentRef
    yellow: AgentRef
    score: tuple[int | None, int | None] = Field(description="[blue, yellow]; None until played")
    winner: Side | None
    status: MatchStatus
    ended: str | None = Field(description="full_time, forfeit or failed")
    steps: int | None
    seed: int
    finished_at: str | None


class MatchPage(BaseModel):
    items: list[MatchPublic]
    total: int
    page: int
    per_page: int


class TeamKpiPublic(BaseModel):
    agent_id: int
    side: Side
    goals: int
    goals_against: int
    possession: float | None
    passes: int
    interceptions: int
    shots: int
    touches: int
    faults: int
    ball_defensive: float | None
    ball_middle: float | None
    ball_attacking: float | None
    zones: list[float | None] = Field(description="36 fractions of time, arena.zones numbering")


class RobotKpiPublic(BaseModel):
    agent_id: int
    side: Side
    robot: int
    touches: int
    passes: int
    receptions: int
    interceptions: int
    distance_m: float | None


class EventPublic(BaseModel):
    seq: int
    step: int
    sim_time_s: float | None
    kind: str
    team: str | None
    robot: int | None
    x: float | None
    y: float | None
    details: dict[str, Any]


class EventPage(BaseModel):
    items: list[EventPublic]
    total: int
    page: int
    per_page: int


class MatchDetail(MatchPublic):
    arena: dict[str, Any] = Field(description="the ArenaConfig it was played with")
    error: str | None
    forfeited: str | None
    faults: tuple[int | None, int | None]
    wall_s: float | None
    created_at: str
    has_replay: bool = Field(description="whether /api/matches/{id}/replay.rrd can be built")
    team_kpis: list[TeamKpiPublic]
    robot_kpis: list[RobotKpiPublic]
    events: EventPage
