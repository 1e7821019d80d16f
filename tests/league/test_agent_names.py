"""Agent names belong to someone: the built-ins' from the league's creation, a bundle's to the
first user who registers it (issue 17: "Built-in names can be taken", "Names belong to no
one"), transfers, and the migration that gives an existing league's names their owners."""

from __future__ import annotations

import datetime as dt
import shutil

import pytest
from sqlalchemy import select, text

from agents.bundle import load_bundle
from agents.registry import BUILTINS, SHIPPED_DIR, shipped_bundles
from league.db import make_engine, migrate, open_database
from league.models import Agent, AgentName, Match, User
from league.registration import (
    AgentRefError,
    NameNotAllowed,
    find_agent,
    is_builtin_name,
    register_validated,
    resolve_participants,
    resolve_registered,
    transfer_name,
)
from league.store import utcnow
from league.users import create_user


@pytest.fixture
def db(database_url):
    database = open_database(database_url)
    yield database
    database.dispose()


@pytest.fixture
def users(db) -> dict[str, int]:
    with db.session() as session:
        made = {
            n: create_user(session, n, admin=n == "admin")[0] for n in ("admin", "alice", "bob")
        }
        return {name: user.id for name, user in made.items()}


@pytest.fixture
def bundle(tmp_path):
    """bundle(name, version) -> the shipped scripted bundle under that name and version."""

    def make(name: str, version: str = "1.0.0"):
        src = tmp_path / f"{name}-{version}"
        if src.exists():
            return load_bundle(src)
        shutil.copytree(SHIPPED_DIR / "scripted-v1", src)
        toml = (src / "agent.toml").read_text()
        toml = toml.replace('name = "scripted-v1"', f'name = "{name}"')
        toml = toml.replace('version = "1.0.0"', f'version = "{version}"')
        (src / "agent.toml").write_text(toml.replace("a reference opponent", f"{name} {version}"))
        return load_bundle(src)

    return make


def register(db, bundle, owner_id: int | None) -> Agent:
    with db.session() as session:
        return register_validated(session, bundle, owner_id=owner_id)


# --- built-ins --------------------------------------------------------------------------------


def test_a_new_league_has_its_builtins_and_their_names_from_the_start(db, database_url):
    with db.session() as session:
        agents = session.scalars(select(Agent).order_by(Agent.id)).all()
        names = session.scalars(select(AgentName).order_by(AgentName.name)).all()
    assert [(a.name, a.version, a.sha256) for a in agents] == [
        (name, "builtin", None) for name in BUILTINS
    ]
    assert [(n.name, n.owner_id, n.builtin) for n in names] == [
        (name, None, True) for name in sorted(BUILTINS)
    ]
    again = open_database(database_url)  # reopening registers nothing twice
    with again.session() as session:
        assert len(session.scalars(select(Agent)).all()) == len(BUILTINS)
    again.dispose()


def test_every_builtin_name_is_reserved_and_no_shipped_bundle_name_is():
    # a built-in added under a name users may hold would take it from them: add one under a
    # name of FUTURE_BUILTIN_NAMES (or a reserved prefix) instead
    assert all(is_builtin_name(name) for name in BUILTINS)
    assert [p.name for p in shipped_bundles() if is_builtin_name(p.name)] == []
    assert is_builtin_name("keeper") and is_builtin_name("vsss-best")
    assert not is_builtin_name("team-a") and not is_builtin_name("scripted-v2")


@pytest.mark.parametrize(
    ("name", "version", "reason"),
    [
        ("scripted", "1.0.0", "reserved for the league's built-in teams"),
        ("scripted", "builtin", "the version 'builtin' is the built-in teams'"),
        ("random", "9.9.9", "reserved for the league's built-in teams"),
        ("team-a", "builtin", "the version 'builtin' is the built-in teams'"),
        ("keeper", "1.0.0", "reserved for the league's built-in teams"),  # a built-in to come
        ("builtin-x", "1.0.0", "reserved for the league's built-in teams"),
    ],
)
def test_no_bundle_takes_a_builtin_name_or_version(db, users, bundle, name, version, reason):
    made = bundle(name, version)
    for owner_id in (users["alice"], users["admin"], None):  # a user, an admin, the operator
        with pytest.raises(NameNotAllowed, match=reason):
            register(db, made, owner_id)
    with db.session() as session:
        scripted = resolve_registered(session, "scripted")
        assert (scripted.sha256, scripted.kind) == (None, "builtin")
        assert session.scalars(select(Agent).where(Agent.sha256.is_not(None))).all() == []


def test_a_shipped_bundle_s_name_is_the_operator_s(db, users, bundle):
    with pytest.raises(NameNotAllowed, match="'maddpg-v3' is a bundle's shipped with the league"):
        register(db, bundle("maddpg-v3", "9.9.9"), users["alice"])
    assert register(db, bundle("maddpg-v3", "9.9.9"), users["admin"]).owner_id == users["admin"]
    with db.session() as session:
        assert session.get(AgentName, "maddpg-v3").owner_id is None  # the operator's


# --- owners -----------------------------------------------------------------------------------


def test_a_name_belongs_to_the_first_user_who_registers_it(db, users, bundle):
    alices = register(db, bundle("team-a", "1.0.0"), users["alice"])
    with pytest.raises(NameNotAllowed, match="'team-a' belongs to user 'alice'"):
        register(db, bundle("team-a", "9.9.9"), users["bob"])
    with pytest.raises(NameNotAllowed, match="belongs to user 'alice'"):
        register(db, bundle("team-a", "9.9.9"), users["admin"])  # an admin transfers first
    newer = register(db, bundle("team-a", "1.1.0"), users["alice"])
    with db.session() as session:
        assert find_agent(session, "team-a").id == newer.id  # her newest, not bob's
        assert session.get(AgentName, "team-a").owner_id == users["alice"]
        (agent,) = resolve_participants(session, ["team-a@1.0.0"], allow_paths=False)
        assert agent.id == alices.id


def test_a_retired_agent_s_name_stays_owned(db, users, bundle):
    agent = register(db, bundle("team-a", "1.0.0"), users["alice"])
    with db.session() as session:
        session.get(Agent, agent.id).retired_at = utcnow()
    with pytest.raises(NameNotAllowed, match="belongs to user 'alice'"):
        register(db, bundle("team-a", "2.0.0"), users["bob"])
    with db.session() as session:
        assert find_agent(session, "team-a") is None


def test_operator_names_are_refused_to_users_and_open_to_admins(db, users, bundle):
    register(db, bundle("house", "1.0.0"), None)  # from the command line
    with pytest.raises(NameNotAllowed, match="'house' belongs to the league's operator"):
        register(db, bundle("house", "2.0.0"), users["alice"])
    assert register(db, bundle("house", "2.0.0"), users["admin"]).version == "2.0.0"
    with db.session() as session:
        assert session.get(AgentName, "house").owner_id is None


def test_a_transferred_name_is_the_new_owner_s_to_upload(db, users, bundle):
    register(db, bundle("team-a", "1.0.0"), users["alice"])
    with db.session() as session:
        row = transfer_name(session, "team-a", session.get(User, users["bob"]))
        assert (row.owner_id, row.transferred_at is not None) == (users["bob"], True)
    assert register(db, bundle("team-a", "2.0.0"), users["bob"]).owner_id == users["bob"]
    with pytest.raises(NameNotAllowed, match="belongs to user 'bob'"):
        register(db, bundle("team-a", "3.0.0"), users["alice"])
    with db.session() as session:
        transfer_name(session, "fresh", session.get(User, users["alice"]))  # given before use
        with pytest.raises(NameNotAllowed, match="reserved for the built-in teams"):
            transfer_name(session, "scripted", session.get(User, users["alice"]))
        with pytest.raises(AgentRefError, match="bad agent name 'Team A'"):
            transfer_name(session, "Team A", None)
    with pytest.raises(NameNotAllowed, match="belongs to user 'alice'"):
        register(db, bundle("fresh", "1.0.0"), users["bob"])


# --- migration --------------------------------------------------------------------------------

T0 = dt.datetime(2026, 1, 1, tzinfo=dt.UTC)
AGENT_ROWS = [  # (id, name, version, kind, sha256, owner_id, days after T0)
    (1, "team-a", "9.9.9", "scripted", "b" * 64, 3, 5),  # bob's, a lower id but later
    (2, "team-a", "1.0.0", "scripted", "a" * 64, 2, 1),  # alice's, the first of the name
    (3, "scripted", "builtin", "scripted", "c" * 64, 3, 2),  # bob's bundle posing as built-in
    (4, "random", "builtin", "builtin", None, None, 0),  # the real built-in
    (5, "house", "1.0.0", "scripted", "d" * 64, None, 3),  # registered from the command line
]


def test_the_migration_gives_an_existing_league_s_names_their_owners(database_url):
    engine = make_engine(database_url)
    migrate(engine, "0003")
    with engine.begin() as conn:
        for uid, name in ((1, "admin"), (2, "alice"), (3, "bob")):
            conn.execute(
                text("INSERT INTO users (id, name, is_admin, created_at) VALUES (:i, :n, :a, :t)"),
                {"i": uid, "n": name, "a": uid == 1, "t": T0},
            )
        for aid, name, version, kind, sha, owner_id, days in AGENT_ROWS:
            conn.execute(
                text(
                    "INSERT INTO agents (id, name, version, kind, owner, source, sha256, manifest,"
                    " created_at, owner_id) VALUES (:i, :n, :v, :k, 'x', 'x', :s, '{}', :t, :o)"
                ),
                {"i": aid, "n": name, "v": version, "k": kind, "s": sha, "o": owner_id,
                 "t": T0 + dt.timedelta(days=days)},
            )  # fmt: skip
        conn.execute(
            text(
                "INSERT INTO matches (id, ordinal, blue_id, yellow_id, seed, arena, step_budget_s,"
                " max_faults, status, created_at) VALUES (1, 0, 3, 4, 7, '{}', 0.025, 20,"
                " 'finished', :t)"
            ),
            {"t": T0},
        )
        if engine.dialect.name == "postgresql":  # explicit ids: move the sequences past them
            conn.execute(text("SELECT setval('users_id_seq', 3)"))
            conn.execute(text("SELECT setval('agents_id_seq', 5)"))
    engine.dispose()
    db = open_database(database_url)
    with db.session() as session:
        owners = {n.name: (n.owner_id, n.builtin) for n in session.scalars(select(AgentName))}
        assert owners == {
            "team-a": (2, False), "house": (None, False), "scripted": (None, True),
            "random": (None, True), "still": (None, True), "chase": (None, True),
        }  # fmt: skip
        impostor = session.get(Agent, 3)  # kept, with its match, under a version of its own
        assert (impostor.name, impostor.version, impostor.sha256) == ("scripted", "was_builtin_3",
                                                                       "c" * 64)  # fmt: skip
        assert session.get(Match, 1).blue_id == 3
        # the real built-ins, registered at open in BUILTINS' order: still 6, scripted 7, chase 8
        scripted = resolve_registered(session, "scripted")
        assert (scripted.id, scripted.sha256, scripted.version) == (7, None, "builtin")
        assert resolve_registered(session, "random").id == 4
        assert [a.id for a in session.scalars(select(Agent).order_by(Agent.id))] == list(
            range(1, 9)
        )
    db.dispose()
