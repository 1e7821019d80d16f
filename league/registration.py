"""Agents in the league: register built-ins and bundles, and resolve what users type.

An agent reference is a registered agent's name (`scripted-v1`) or `name@version`, a
built-in team's name (`scripted`, `random`, `still`), a shipped bundle's folder name, or the
path of a bundle directory or .zip. Anything not yet registered is registered on first use:
a bundle is fully validated first (archive, manifest, weights and a smoke test), and the same
bundle content is always the same agent (its sha256 is unique).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from sqlalchemy import select
from sqlalchemy.orm import Session

from league.models import Agent

if TYPE_CHECKING:
    from agents.bundle import Bundle

BUILTIN_VERSION = "builtin"


class AgentRefError(ValueError):
    """An agent reference that names nothing, or a participant list that cannot be used."""


def register_builtin(session: Session, name: str) -> Agent:
    from agents.registry import BUILTINS

    if name not in BUILTINS:
        known = ", ".join(sorted(BUILTINS))
        raise AgentRefError(f"unknown built-in team {name!r}: expected one of {known}")
    agent = session.scalars(
        select(Agent).where(Agent.name == name, Agent.version == BUILTIN_VERSION)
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
        )
        session.add(agent)
        session.flush()
    return agent


def register_bundle(session: Session, path: str | Path, *, owner: str | None = None) -> Agent:
    """Validate the bundle at `path` and return its agent (existing or new)."""
    from agents.bundle import validate_bundle

    try:
        bundle = validate_bundle(path)
    except OSError as err:
        raise AgentRefError(f"cannot read bundle {path}: {err.strerror or err}") from None
    except ValueError as err:  # every BundleError
        raise AgentRefError(f"bundle {path} was rejected: {err}") from None
    return register_validated(session, bundle, owner=owner)


def find_by_sha256(session: Session, sha256: str) -> Agent | None:
    return session.scalars(select(Agent).where(Agent.sha256 == sha256)).first()


def register_validated(
    session: Session, bundle: Bundle, *, owner: str | None = None, owner_id: int | None = None
) -> Agent:
    """The agent of an already validated bundle: the existing one with the same content
    hash, else a new one (an error if its name@version is taken by other contents)."""
    existing = find_by_sha256(session, bundle.sha256)
    if existing is not None:
        return existing
    manifest = bundle.manifest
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
    builtins = [a for a in found if a.version == BUILTIN_VERSION]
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
