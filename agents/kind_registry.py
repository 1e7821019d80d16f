"""The bundle-kind registry: each kind's module registers the handler that checks and builds it.

A kind module (`agents.kinds` for mlp, onnx and scripted, `agents.phrl.bundle` for phrl) calls
`register_kind` when it is imported; `get_handler` looks a handler up. This module imports no
kind, so a kind may import the registry and any helper it shares without an import cycle;
`agents.bundle`, which loads bundles of every kind, imports every kind module, so that
loading a bundle always finds its handler.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol

from agents.base import Team
from agents.manifest import KINDS, Manifest, ManifestError, UnsupportedKindError


class KindHandler(Protocol):
    """Validates and loads the bundles of one kind."""

    kind: str

    def check(self, manifest: Manifest, files: Mapping[str, bytes]) -> None:
        """Raise a BundleError subclass unless the files hold a loadable team of this kind."""
        ...

    def build(self, manifest: Manifest, files: Mapping[str, bytes]) -> Team:
        """The team the files describe (checking them again on the way)."""
        ...


# one table for the process, like an entry-point table: filled as kind modules are imported
_HANDLERS: dict[str, KindHandler] = {}


def register_kind(kind: str, handler: KindHandler, *, replace: bool = False) -> None:
    """Make `handler` the one `get_handler(kind)` returns.

    Raises:
        ValueError: `kind` is not a manifest kind (`agents.manifest.KINDS`), the handler's own
            `kind` differs, or another handler has the kind and `replace` is False.
    """
    if kind not in KINDS:
        # a manifest naming any other kind fails its schema check before a handler is asked
        raise ValueError(f"cannot register kind {kind!r}: manifests allow {', '.join(KINDS)}")
    if handler.kind != kind:
        raise ValueError(f"a handler for kind {handler.kind!r} registered as {kind!r}")
    current = _HANDLERS.get(kind)
    if current is not None and current is not handler and not replace:
        raise ValueError(f"kind {kind!r} already has a handler, {type(current).__name__}")
    _HANDLERS[kind] = handler


def registered_kinds() -> tuple[str, ...]:
    """The kinds that have a handler, sorted."""
    return tuple(sorted(_HANDLERS))


def get_handler(kind: str) -> KindHandler:
    """The handler of a bundle kind.

    Raises:
        UnsupportedKindError: A manifest kind without a handler (its module was not imported;
            `agents.bundle` imports them all).
        ManifestError: Not a manifest kind at all.
    """
    try:
        return _HANDLERS[kind]
    except KeyError:
        if kind in KINDS:
            raise UnsupportedKindError(f"kind {kind!r} cannot be loaded by this version") from None
        raise ManifestError(
            f"unknown bundle kind {kind!r}: expected one of {', '.join(KINDS)}"
        ) from None
