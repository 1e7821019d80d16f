"""The league's tables, as SQLAlchemy 2 typed models.

The schema itself is owned by the Alembic migrations in league/migrations (applied on start);
these models must stay in step with them, which tests/league/test_store.py checks by comparing
the migrated database with the models' metadata.

A match row keeps everything needed to re-simulate it: seed, arena config and both bundles'
sha256. Per-step frames never go into SQL: the trajectory is one compressed file per match,
referenced by a path relative to the data directory and its sha256.
"""

from __future__ import annotations

import datetime as dt
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Integer,
    MetaData,
    String,
    Text,
    UniqueConstraint,
    true,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

NAMING = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

MATCH_STATUSES = ("pending", "running", "finished", "failed")
# a tournament is "failed" when it cannot be run at all (a stored config that no longer reads)
TOURNAMENT_STATUSES = ("pending", "running", "finished", "cancelled", "failed")
FINAL_STATUSES = ("finished", "cancelled", "failed")


def utcnow() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING)
    type_annotation_map = {dict[str, Any]: JSON, list[Any]: JSON}


class User(Base):
    """Someone who may write through the HTTP API (upload agents, schedule tournaments)."""

    __tablename__ = "users"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    is_admin: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class ApiToken(Base):
    """A bearer token of a user. Only its sha256 is stored (tokens are 256 random bits, so a
    plain digest is as good as a slow hash); `prefix` is the first characters, for display."""

    __tablename__ = "api_tokens"

    id: Mapped[int] = mapped_column(primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"), index=True)
    token_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    prefix: Mapped[str] = mapped_column(String(16))
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    last_used_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True))
    revoked_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True))

    user: Mapped[User] = relationship()


class Agent(Base):
    """A team the league can play: a built-in (`source` is its name, no sha256) or a bundle
    (`source` is its path, `sha256` its content hash, unique: one agent per bundle).
    `owner_id` is the user who uploaded it over HTTP (None for built-ins and bundles
    registered from the command line); who may register more versions of its name is
    `AgentName`'s. `ladder` False: its owner keeps it off the standing ladder
    (`league.ladder`), which every other agent that is not retired joins."""

    __tablename__ = "agents"
    __table_args__ = (UniqueConstraint("name", "version"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64), index=True)
    version: Mapped[str] = mapped_column(String(32))
    kind: Mapped[str] = mapped_column(String(16))
    owner: Mapped[str] = mapped_column(String(200))
    source: Mapped[str] = mapped_column(Text)
    sha256: Mapped[str | None] = mapped_column(String(64), unique=True)
    manifest: Mapped[dict[str, Any]] = mapped_column(default=dict)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    retired_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True))
    owner_id: Mapped[int | None] = mapped_column(ForeignKey("users.id"), index=True)
    ladder: Mapped[bool] = mapped_column(Boolean, default=True, server_default=true())

    @property
    def label(self) -> str:
        """name@version, or the name alone for a built-in."""
        return self.name if self.sha256 is None else f"{self.name}@{self.version}"


class AgentName(Base):
    """Who may register agents under a name: its owner, the first user to register it (None:
    the league's operator, for names registered from the command line, by a migration or by
    an admin for the operator). A `builtin` name is a built-in team's: no bundle may take it.
    A name stays owned when its agents are retired or deleted; an admin may transfer it."""

    __tablename__ = "agent_names"

    name: Mapped[str] = mapped_column(String(64), primary_key=True)
    owner_id: Mapped[int | None] = mapped_column(ForeignKey("users.id"), index=True)
    builtin: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    transferred_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True))

    owner: Mapped[User | None] = relationship()


class Upload(Base):
    """One bundle a user uploaded and the league registered, kept when its agent is deleted:
    the uploads-per-day quota (`league.quotas`) counts these, so deleting an agent does not
    give an upload back."""

    __tablename__ = "uploads"

    id: Mapped[int] = mapped_column(primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"), index=True)
    sha256: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[dt.datetime] = mapped_column(
        DateTime(timezone=True), default=utcnow, index=True
    )


class Tournament(Base):
    """A tournament; a ladder (format "ladder", `league.ladder`) is one too, the only one of
    its mode and variation profile: `ladder_key` ("match/standard") is unique, None for
    every other tournament."""

    __tablename__ = "tournaments"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    format: Mapped[str] = mapped_column(String(16))  # round-robin | gauntlet | sprt | ladder
    config: Mapped[dict[str, Any]] = mapped_column()  # the TournamentConfig, as created
    seed: Mapped[int] = mapped_column(Integer)
    status: Mapped[str] = mapped_column(String(16), default="pending", index=True)
    planned: Mapped[int] = mapped_column(Integer, default=0)  # matches scheduled so far
    finished: Mapped[int] = mapped_column(Integer, default=0)  # played or failed
    failed: Mapped[int] = mapped_column(Integer, default=0)
    matches_per_s: Mapped[float | None] = mapped_column(Float)  # recent rate of this run
    result: Mapped[dict[str, Any] | None] = mapped_column(JSON)  # e.g. the SPRT decision
    created_by: Mapped[str | None] = mapped_column(String(200))
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    started_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True))
    updated_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True))
    finished_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True))
    ladder_key: Mapped[str | None] = mapped_column(String(64), index=True, unique=True)

    entries: Mapped[list[TournamentEntry]] = relationship(
        order_by="TournamentEntry.seat", cascade="all, delete-orphan"
    )


class TournamentEntry(Base):
    __tablename__ = "tournament_entries"
    __table_args__ = (UniqueConstraint("tournament_id", "agent_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    tournament_id: Mapped[int] = mapped_column(ForeignKey("tournaments.id", ondelete="CASCADE"))
    agent_id: Mapped[int] = mapped_column(ForeignKey("agents.id"))
    seat: Mapped[int] = mapped_column(Integer)  # position in the participant list

    agent: Mapped[Agent] = relationship()


class Match(Base):
    __tablename__ = "matches"
    __table_args__ = (UniqueConstraint("tournament_id", "ordinal"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    tournament_id: Mapped[int | None] = mapped_column(
        ForeignKey("tournaments.id", ondelete="CASCADE"), index=True
    )
    ordinal: Mapped[int] = mapped_column(Integer)  # order within the tournament
    pair: Mapped[int | None] = mapped_column(Integer)  # colour-swapped pair number
    blue_id: Mapped[int] = mapped_column(ForeignKey("agents.id"), index=True)
    yellow_id: Mapped[int] = mapped_column(ForeignKey("agents.id"), index=True)
    blue_sha256: Mapped[str | None] = mapped_column(String(64))
    yellow_sha256: Mapped[str | None] = mapped_column(String(64))
    seed: Mapped[int] = mapped_column(Integer)
    arena: Mapped[dict[str, Any]] = mapped_column()  # ArenaConfig.to_dict()
    step_budget_s: Mapped[float] = mapped_column(Float, default=0.025)
    max_faults: Mapped[int] = mapped_column(Integer, default=20)
    status: Mapped[str] = mapped_column(String(16), default="pending", index=True)
    claimed_by: Mapped[str | None] = mapped_column(String(200))
    claimed_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True))
    score_blue: Mapped[int | None] = mapped_column(Integer)
    score_yellow: Mapped[int | None] = mapped_column(Integer)
    ended: Mapped[str | None] = mapped_column(String(16))  # full_time | forfeit | failed
    forfeited: Mapped[str | None] = mapped_column(String(8))
    winner: Mapped[str | None] = mapped_column(String(8))  # blue | yellow | None (draw)
    steps: Mapped[int | None] = mapped_column(Integer)
    faults_blue: Mapped[int | None] = mapped_column(Integer)
    faults_yellow: Mapped[int | None] = mapped_column(Integer)
    wall_s: Mapped[float | None] = mapped_column(Float)
    cpu_s: Mapped[float | None] = mapped_column(Float)
    error: Mapped[str | None] = mapped_column(Text)
    trajectory_path: Mapped[str | None] = mapped_column(Text)
    trajectory_sha256: Mapped[str | None] = mapped_column(String(64))
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    finished_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True))

    blue: Mapped[Agent] = relationship(foreign_keys=[blue_id])
    yellow: Mapped[Agent] = relationship(foreign_keys=[yellow_id])


class Event(Base):
    __tablename__ = "events"
    __table_args__ = (UniqueConstraint("match_id", "seq"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    match_id: Mapped[int] = mapped_column(ForeignKey("matches.id", ondelete="CASCADE"), index=True)
    seq: Mapped[int] = mapped_column(Integer)  # order within the match
    step: Mapped[int] = mapped_column(Integer)
    sim_time_s: Mapped[float] = mapped_column(Float)
    kind: Mapped[str] = mapped_column(String(24))
    team: Mapped[str | None] = mapped_column(String(8))
    robot: Mapped[int | None] = mapped_column(Integer)
    x: Mapped[float] = mapped_column(Float)
    y: Mapped[float] = mapped_column(Float)
    details: Mapped[dict[str, Any]] = mapped_column(default=dict)


class TeamKpi(Base):
    """One team's KPIs in one match (analytics.kpis.team_kpis)."""

    __tablename__ = "team_kpis"
    __table_args__ = (UniqueConstraint("match_id", "side"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    match_id: Mapped[int] = mapped_column(ForeignKey("matches.id", ondelete="CASCADE"), index=True)
    agent_id: Mapped[int] = mapped_column(ForeignKey("agents.id"), index=True)
    side: Mapped[str] = mapped_column(String(8))
    goals: Mapped[int] = mapped_column(Integer)
    goals_against: Mapped[int] = mapped_column(Integer)
    possession: Mapped[float] = mapped_column(Float)
    passes: Mapped[int] = mapped_column(Integer)
    interceptions: Mapped[int] = mapped_column(Integer)
    shots: Mapped[int] = mapped_column(Integer)
    touches: Mapped[int] = mapped_column(Integer)
    faults: Mapped[int] = mapped_column(Integer)
    ball_defensive: Mapped[float] = mapped_column(Float)
    ball_middle: Mapped[float] = mapped_column(Float)
    ball_attacking: Mapped[float] = mapped_column(Float)
    zones: Mapped[list[Any]] = mapped_column()  # 36 fractions, arena.zones numbering


class RobotKpi(Base):
    __tablename__ = "robot_kpis"
    __table_args__ = (UniqueConstraint("match_id", "side", "robot"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    match_id: Mapped[int] = mapped_column(ForeignKey("matches.id", ondelete="CASCADE"), index=True)
    agent_id: Mapped[int] = mapped_column(ForeignKey("agents.id"), index=True)
    side: Mapped[str] = mapped_column(String(8))
    robot: Mapped[int] = mapped_column(Integer)
    touches: Mapped[int] = mapped_column(Integer)
    passes: Mapped[int] = mapped_column(Integer)
    receptions: Mapped[int] = mapped_column(Integer)
    interceptions: Mapped[int] = mapped_column(Integer)
    distance_m: Mapped[float] = mapped_column(Float)


class RatingSnapshot(Base):
    """Ratings as computed at some moment (per tournament, or over all matches when
    `tournament_id` is None), so the history of a leaderboard is kept."""

    __tablename__ = "rating_snapshots"

    id: Mapped[int] = mapped_column(primary_key=True)
    tournament_id: Mapped[int | None] = mapped_column(
        ForeignKey("tournaments.id", ondelete="CASCADE"), index=True
    )
    method: Mapped[str] = mapped_column(String(16))  # davidson | openskill
    agent_id: Mapped[int] = mapped_column(ForeignKey("agents.id"), index=True)
    rating: Mapped[float] = mapped_column(Float)
    low: Mapped[float | None] = mapped_column(Float)
    high: Mapped[float | None] = mapped_column(Float)
    games: Mapped[int] = mapped_column(Integer)
    matches_seen: Mapped[int] = mapped_column(Integer)  # finished matches when computed
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class StoredBoard(Base):
    """A leaderboard as the tournament worker last fitted it (`league.boards`): over every
    finished match (`scope` "league") or one tournament's ("tournament:<id>"). Requests read
    it and never fit; `version` is the finished matches' fingerprint it reflects."""

    __tablename__ = "boards"

    scope: Mapped[str] = mapped_column(String(32), primary_key=True)
    tournament_id: Mapped[int | None] = mapped_column(
        ForeignKey("tournaments.id", ondelete="CASCADE"), index=True
    )
    version: Mapped[str] = mapped_column(String(200))
    matches: Mapped[int] = mapped_column(Integer)  # finished or failed matches it reflects
    intervals: Mapped[str] = mapped_column(String(16))  # analytic | bootstrap
    rows: Mapped[list[Any]] = mapped_column()  # league.leaderboard.COLUMNS per row, by Elo
    head_to_head: Mapped[dict[str, Any]] = mapped_column()  # league.boards.head_to_head_board
    pairings: Mapped[list[Any]] = mapped_column()  # league.leaderboard.distinct_games rows
    fitted_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    fit_s: Mapped[float] = mapped_column(Float, default=0.0)  # what the fit cost the worker
    # when a bootstrap board was last stored for this scope (the current one or an earlier)
    bootstrap_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True))
