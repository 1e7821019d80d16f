"""The bundle manifest (`agent.toml`) and the errors bundle loading raises.

A manifest is validated with pydantic at the edge; the kind-specific `architecture` table is
checked by the kind's handler (`agents.kind_registry`). Every failure is a `BundleError` subclass
whose message says what to fix.
"""

from __future__ import annotations

import tomllib
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

MANIFEST_NAME = "agent.toml"
MANIFEST_MAX_BYTES = 64 * 1024
OBS_SPEC = "vsss_3v3_v0"  # the observation/action contract a bundle was trained on
KINDS = ("mlp", "phrl", "onnx", "scripted")
Kind = Literal["mlp", "phrl", "onnx", "scripted"]


class BundleError(ValueError):
    """A bundle was rejected; the message says why and what to fix."""


class ManifestError(BundleError):
    """agent.toml is missing, too large, not TOML, or does not match the schema."""


class ArchiveError(BundleError):
    """The bundle's files are unsafe: traversal, absolute paths, links, too many or too big."""


class WeightsError(BundleError):
    """Weights are unreadable or disagree with the declared architecture (names, shapes,
    dtypes), or hold NaN or infinite values."""


class OnnxModelError(BundleError):
    """An ONNX model is unreadable, has the wrong input/output signature, custom operators or
    external data."""


class UnsupportedKindError(BundleError):
    """The kind is known but cannot be loaded by this version."""


class SmokeTestError(BundleError):
    """The team failed its 50-step smoke run in the arena."""


class Manifest(BaseModel):
    """agent.toml: who made the team, what it is, and how it was trained."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(pattern=r"^[a-z0-9][a-z0-9._-]{0,63}$")
    version: str = Field(pattern=r"^[0-9A-Za-z][0-9A-Za-z.+-]{0,31}$")
    author: str = Field(min_length=1, max_length=200)
    description: str = Field(default="", max_length=4000)
    kind: Kind
    obs_spec: Literal["vsss_3v3_v0"] = OBS_SPEC
    architecture: dict[str, Any] = Field(default_factory=dict)
    training: dict[str, Any] = Field(default_factory=dict)


def parse_manifest(data: bytes) -> Manifest:
    """Parse and validate agent.toml's bytes."""
    if len(data) > MANIFEST_MAX_BYTES:
        raise ManifestError(
            f"{MANIFEST_NAME} is {len(data):,} bytes; the limit is {MANIFEST_MAX_BYTES:,}"
        )
    try:
        raw = tomllib.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise ManifestError(f"{MANIFEST_NAME} is not valid UTF-8 TOML: {err}") from None
    try:
        return Manifest.model_validate(raw)
    except ValidationError as err:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or '(top level)'}: {e['msg']}"
            for e in err.errors()
        )
        raise ManifestError(f"{MANIFEST_NAME} does not match the schema: {problems}") from None
