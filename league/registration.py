"""Agents in the league: register built-ins and bundles, and resolve what users type.

An agent reference is a registered agent's name (`scripted-v1`) or `name@version`, a
built-in team's name (`scripted`, `random`, `still`), a shipped bundle's folder name, or the
path of a bundle directory or .zip. Anything not yet registered is registered on first use:
a bundle is fully validated first (archive, manifest, weights and a smoke test), and the same
bundle content is always the same agent (its sha256 is unique).

Names belong to someone (`AgentName`): the first to register a name owns it, and only its
owner registers more versions under it (the operator owns the names registered from the
command line). The built-in teams are registered whenever the league opens, and their names,
the names kept for built-ins to come (`FUTURE_BUILTIN_NAMES`, `RESERVED_PREFIXES`) and the
version `builtin` are no bundle's; the shipped bundles' names are the operator's.

Every agent joins the standing ladder (`league.ladder`) unless registered with
`ladder=False` (its owner's choice, at upload or on the command line); the built-in and
shipped teams join it. A bundle registered before is the same agent and keeps its setting.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from sqlalchemy import select
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from league.models import Agent, AgentName, User, utcnow

if TYPE_CHECKING:
    from agents.bundle import Bundle

log = logging.getLogger(__name__)

BUILTIN_VERSION = "builtin"
# a built-in team added later takes one of these names, or one starting with a reserved
# prefix, so that no user can own it before it exists (tests check every built-in's name is)
FUTURE_BUILTIN_NAMES = frozenset(
    {"attacker", "baseline", "default", "defender", "goalie", "idle", "keeper", "league",
     "mirror", "none", "noop", "null", "operator", "wall"}
)  # fmt: skip
RESERVED_PREFIXES = ("builtin", "vsss")
AGENT_NAME = re.compile(r"^[a-z0-9][a-z0-9._-]{0,63}$")  # agents.manifest.Manifest.name


class AgentRefError(ValueError):
    """An agent reference that names nothing, or a participant list that cannot be used."""


class NameNotAllowed(AgentRefError):
    """A registration under a name the user may not use: a built-in's or reserved name, or a
    name another user owns (the web service answers 403)."""


def is_builtin_name(name: str) -> bool:
    """Whether `name` is a built-in team's, or kept for one to come: no bundle may take it."""
    from agents.registry import BUILTINS

    return name in BUILTINS or name in FUTURE_BUILTIN_NAMES or name.startswith(RESERVED_PREFIXES)


def is_shipped_name(name: str) -> bool:
    """Whether `name` is a bundle shipped with the league (the operator's, registered or not:
    the command line resolves it to the shipped folder only while no agent has taken it)."""
    from agents.registry import SHIPPED_DIR

    return (SHIPPED_DIR / name / "agent.toml").is_file()


def register_builtin(session: Session, name: str) -> Agent:
    """The built-in team `name`'s agent (kept, retired or not), registered if it is not yet,
    with its name marked as a built-in's."""
    from agents.registry import BUILTINS

    if name not in BUILTINS:
        known = ", ".join(sorted(BUILTINS))
        raise AgentRefError(f"unknown built-in team {name!r}: expected one of {known}")
    agent = session.scalars(
        select(Agent).where(
            Agent.name == name, Agent.version == BUILTIN_VERSION, Agent.sha256.is_(None)
        )
    ).first()
    if agent is None:
        agent = Agent(
            name=name,
            version=BUILTIN_VERSION,
            kind="builtin",
            owner="vsss-league",
            source=name,
            sha256=None,
            manifest={"description": BUILTINS[name][1]},
            ladder=True,  # the built-in teams are the ladder's first players
        )
        session.add(agent)
        session.flush()
    _mark_builtin(session, name)
    return agent


def _mark_builtin(session: Session, name: str) -> None:
    row = session.get(AgentName, name)
    if row is None:
        _claim(session, name, owner_id=None, builtin=True)
    elif not row.builtin:
        # a built-in added under a name someone held (it should have been reserved first):
        # the built-in takes it; their agents keep their rows and name@version
        log.warning("the name %r of the built-in team is taken back from its owner", name)
        row.owner_id, row.builtin, row.transferred_at = None, True, utcnow()


def register_builtins(session: Session) -> list[Agent]:
    """Register every built-in team not registered yet (run each time the league opens, so a
    league has its built-ins and their names from its creation on)."""
    from agents.registry import BUILTINS

    return [register_builtin(session, name) for name in BUILTINS]


def _claim(session: Session, name: str, *, owner_id: int | None, builtin: bool = False) -> None:
    """Insert the name's row unless one exists: of two registrations at once, the first wins
    and the other finds its row (no unique-violation error)."""
    values = {"name": name, "owner_id": owner_id, "builtin": builtin, "created_at": utcnow()}
    dialect = session.get_bind().dialect.name
    if dialect in ("sqlite", "postgresql"):
        insert = sqlite.insert if dialect == "sqlite" else postgresql.insert
        session.execute(insert(AgentName).values(values).on_conflict_do_nothing())
    elif session.get(AgentName, name) is None:
        session.add(AgentName(**values))
        session.flush()


def check_name(session: Session, name: str, version: str, *, owner_id: int | None) -> None:
    """Raise `NameNotAllowed` unless user `owner_id` (None: the operator) may register a
    bundle as name@version, and claim the name for them if no one owns it yet."""
    if version == BUILTIN_VERSION:
        raise NameNotAllowed(
            f"the version {BUILTIN_VERSION!r} is the built-in teams': give the bundle another "
            "version"
        )
    if is_builtin_name(name):
        raise NameNotAllowed(
            f"the name {name!r} is reserved for the league's built-in teams: give the bundle "
            "another name"
        )
    user = None if owner_id is None else session.get(User, owner_id)
    operator = user is None or user.is_admin  # an admin may act for the operator
    row = session.get(AgentName, name)
    if row is None:
        shipped = is_shipped_name(name)
        if shipped and not operator:
            raise NameNotAllowed(
                f"the name {name!r} is a bundle's shipped with the league: give the bundle "
                "another name"
            )
        _claim(session, name, owner_id=None if shipped else owner_id)
        row = session.get(AgentName, name, populate_existing=True)
    if row is not None and row.builtin:  # a built-in's no longer in the code
        raise NameNotAllowed(
            f"the name {name!r} is a built-in team's: give the bundle another name"
        )
    if row is None or row.owner_id == owner_id or (row.owner_id is None and operator):
        return  # (None: a dialect without ON CONFLICT, where the insert is pending)
    holder = "the league's operator" if row.owner is None else f"user {row.owner.name!r}"
    raise NameNotAllowed(
        f"the name {name!r} belongs to {holder}: give the bundle another name (an admin can "
        "transfer a name)"
    )


def transfer_name(session: Session, name: str, to: User | None) -> AgentName:
    """Give the name `name` to user `to` (None: the operator), claimed or not yet; its agents
    keep their uploaders, who may still retire them; new versions are the new owner's."""
    if not AGENT_NAME.fullmatch(name):
        raise AgentRefError(
            f"bad agent name {name[:64]!r}: 1 to 64 lowercase letters, digits, '.', '_' or '-', "
            "starting with a letter or digit"
        )
    if is_builtin_name(name):
        raise NameNotAllowed(
            f"the name {name!r} is reserved for the built-in teams: it is no one's"
        )
    row = session.get(AgentName, name)
    if row is None:
        row = AgentName(name=name, created_at=utcnow())
        session.add(row)
    elif row.builtin:
        raise NameNotAllowed(f"the name {name!r} is a built-in team's: it is no one's")
    row.owner = to
    row.owner_id = None if to is None else to.id
    row.transferred_at = utcnow()
    session.flush()
    return row


def register_bundle(
    session: Session, path: str | Path, *, owner: str | None = None, ladder: bool = True
) -> Agent:
    """Validate the bundle at `path` and return its agent (existing or new; a new one on the
    standing ladder unless `ladder` is False)."""
    from agents.bundle import validate_bundle

    try:
        bundle = validate_bundle(path)
    except OSError as err:
        raise AgentRefError(f"cannot read bundle {path}: {err.strerror or err}") from None
    except ValueError as err:  # every BundleError
        # the bundle's messages begin with the path already
        message = str(err)
        said = message if message.startswith(str(path)) else f"{path}: {message}"
        raise AgentRefError(f"bundle rejected: {said}") from None
    return register_validated(session, bundle, owner=owner, ladder=ladder)


def find_by_sha256(session: Session, sha256: str) -> Agent | None:
    return session.scalars(select(Agent).where(Agent.sha256 == sha256)).first()


def register_validated(
    session: Session,
    bundle: Bundle,
    *,
    owner: str | None = None,
    owner_id: int | None = None,
    ladder: bool = True,
) -> Agent:
    """The agent of an already validated bundle: the existing one with the same content
    hash (its ladder setting kept), else a new one, owned by user `owner_id` (None: the
    operator), on the standing ladder unless `ladder` is False. Raises
    `NameNotAllowed` for a name the owner may not use (`check_name`), `AgentRefError` if
    its name@version is taken by other contents."""
    existing = find_by_sha256(session, bundle.sha256)
    if existing is not None:
        return existing
    manifest = bundle.manifest
    check_name(session, manifest.name, manifest.version, owner_id=owner_id)
    clash = session.scalars(
        select(Agent).where(Agent.name == manifest.name, Agent.version == manifest.version)
    ).first()
    if clash is not None:
        raise AgentRefError(
            f"{manifest.name}@{manifest.version} is already registered with other contents "
            f"(sha256 {clash.sha256 and clash.sha256[:12]}): give the new bundle a new version"
        )
    agent = Agent(
        name=manifest.name,
        version=manifest.version,
        kind=manifest.kind,
        owner=owner or manifest.author,
        owner_id=owner_id,
        source=str(bundle.source),
        sha256=bundle.sha256,
        manifest=manifest.model_dump(mode="json"),
        ladder=ladder,
    )
    session.add(agent)
    session.flush()
    return agent


def find_agent(session: Session, ref: str) -> Agent | None:
    """A registered, non-retired agent by name or name@version (None if there is none)."""
    name, _, version = ref.partition("@")
    query = select(Agent).where(Agent.name == name, Agent.retired_at.is_(None))
    if version:
        query = query.where(Agent.version == version)
    found = list(session.scalars(query.order_by(Agent.created_at.desc(), Agent.id.desc())))
    if not found:
        return None
    builtins = [a for a in found if a.version == BUILTIN_VERSION and a.sha256 is None]
    return builtins[0] if builtins else found[0]  # the newest version of a bundle


def resolve_agent(session: Session, ref: str) -> Agent:
    """The agent `ref` names, registering a built-in or bundle on first use."""
    from agents.registry import BUILTINS, SHIPPED_DIR

    ref = ref.strip()
    if not ref:
        raise AgentRefError("empty agent reference")
    if ref in BUILTINS:
        return register_builtin(session, ref)
    agent = find_agent(session, ref)
    if agent is not None:
        return agent
    path = Path(ref)
    if not path.exists() and (SHIPPED_DIR / ref / "agent.toml").is_file():
        path = SHIPPED_DIR / ref
    if path.exists():
        return register_bundle(session, path)
    known = ", ".join(sorted(BUILTINS))
    raise AgentRefError(
        f"unknown agent {ref!r}: not a registered agent, a built-in ({known}), a shipped "
        "bundle or a bundle path"
    )


def resolve_registered(session: Session, ref: int | str) -> Agent:
    """The agent an id, a registered name or name@version, or a built-in name refers to;
    never a file path (what a web request may name: a client must not make the server read
    its files)."""
    from agents.registry import BUILTINS

    if isinstance(ref, int) or ref.strip().isdigit():
        agent = session.get(Agent, int(ref))
        if agent is None:
            raise AgentRefError(f"no agent with id {int(ref)}")
        return agent
    name = ref.strip()
    if name in BUILTINS:
        return register_builtin(session, name)
    agent = find_agent(session, name)
    if agent is None:
        raise AgentRefError(f"unknown agent {name!r}: give an agent id or a registered name")
    return agent


def resolve_participants(
    session: Session, refs: Sequence[int | str], *, allow_paths: bool = True
) -> list[Agent]:
    """The agents of a participant list, in order; empty or repeated entries are errors.

    With `allow_paths` (the command line) a reference is anything `resolve_agent` takes,
    bundles registered on first use; without it, only what `resolve_registered` takes.
    """
    refs = [r for r in refs if not isinstance(r, str) or r.strip()]
    if not refs:
        raise AgentRefError("the participant list is empty")
    if allow_paths:
        agents = [resolve_agent(session, str(r)) for r in refs]
    else:
        agents = [resolve_registered(session, r) for r in refs]
    seen: dict[int, int | str] = {}
    for ref, agent in zip(refs, agents, strict=True):
        if agent.id in seen:
            raise AgentRefError(
                f"{ref!r} and {seen[agent.id]!r} are the same agent: an agent appears twice in "
                "the participant list"
            )
        seen[agent.id] = ref
    return agents
