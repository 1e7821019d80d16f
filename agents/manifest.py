"""The bundle manifest (`agent.toml`) and the errors bundle loading raises.

A manifest is validated with pydantic at the edge; the kind-specific `architecture` table is
checked by the kind's handler (`agents.kind_registry`). Every failure is a `BundleError` subclass
whose message says what to fix.
"""

from __future__ import annotations

import math
import tomllib
import unicodedata
from datetime import date, datetime, time
from typing import Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
)

MANIFEST_NAME = "agent.toml"
MANIFEST_MAX_BYTES = 64 * 1024
MAX_NESTING = 8  # tables and arrays inside the [architecture] and [training] tables
MAX_KEY_CHARS = 100
MAX_TEXT_CHARS = 4000  # any one string (the description's own limit)
INT64 = (-(2**63), 2**63 - 1)  # TOML's integers; tomllib itself takes any size
# Unicode categories refused in manifest text: controls (NUL included), format characters
# (zero-width spaces and joiners, bidi overrides and isolates, the BOM), private use,
# surrogates and the line/paragraph separators; free text may hold newlines and tabs
_BAD_CATEGORIES = ("Cc", "Cf", "Co", "Cs", "Zl", "Zp")
_FREE_TEXT_OK = "\n\t"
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


class SandboxLimitError(BundleError):
    """The bundle's validation went over the sandbox's CPU, memory or wall-clock limit."""


def text_problem(text: str, *, free_text: bool = False) -> str | None:
    """What makes `text` unfit for manifest text, or None: a control, format (zero-width,
    bidi override), private-use or separator character, or too many characters. `free_text`
    (descriptions, training notes) may hold newlines and tabs."""
    if len(text) > MAX_TEXT_CHARS:
        return f"{len(text):,} characters; the limit is {MAX_TEXT_CHARS:,}"
    for i, ch in enumerate(text):
        if free_text and ch in _FREE_TEXT_OK:
            continue
        category = unicodedata.category(ch)
        if category in _BAD_CATEGORIES:
            name = unicodedata.name(ch, "a control character")
            return (
                f"character U+{ord(ch):04X} ({name}) at position {i} is not allowed "
                "(control, zero-width, bidi and other invisible characters are refused)"
            )
    return None


def _value_problem(value: Any, where: str, depth: int) -> str | None:
    """The first problem in a manifest value, as "where: what", or None."""
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        if not INT64[0] <= value <= INT64[1]:
            digits = len(str(abs(value)))
            return f"{where}: a {digits}-digit integer is out of range (64-bit integers only)"
        return None
    if isinstance(value, float):
        return None if math.isfinite(value) else f"{where}: {value} is not allowed (finite only)"
    if isinstance(value, str):
        problem = text_problem(value, free_text=True)
        return None if problem is None else f"{where}: {problem}"
    if isinstance(value, datetime | date | time):
        return None
    if isinstance(value, dict | list):
        if depth >= MAX_NESTING:
            return f"{where}: tables and arrays nest more than {MAX_NESTING} levels deep"
        items = value.items() if isinstance(value, dict) else enumerate(value)
        for key, item in items:
            if isinstance(key, str):
                problem = text_problem(key) or (
                    f"{len(key):,} characters; the limit is {MAX_KEY_CHARS}"
                    if len(key) > MAX_KEY_CHARS
                    else None
                )
                if problem is not None:
                    return f"{where}: key {key[:40]!r}: {problem}"
            found = _value_problem(item, f"{where}.{key}" if where else str(key), depth + 1)
            if found is not None:
                return found
        return None
    return f"{where}: {type(value).__name__} is not a TOML value"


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

    @field_validator("author", "description")
    @classmethod
    def _plain_text(cls, value: str, info: ValidationInfo) -> str:
        problem = text_problem(value, free_text=info.field_name == "description")
        if problem is not None:
            raise ValueError(problem)
        return value

    @field_validator("architecture", "training")
    @classmethod
    def _plain_values(cls, value: dict[str, Any]) -> dict[str, Any]:
        problem = _value_problem(value, "", 0)
        if problem is not None:
            raise ValueError(problem.lstrip(": "))
        return value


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
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise ManifestError(
            f"{MANIFEST_NAME} nests arrays or inline tables too deeply to parse (the limit for "
            f"any table or array is {MAX_NESTING} levels)"
        ) from None
    # every value checked here, before pydantic, so that each problem is named by its key
    for key, value in raw.items():
        problem = text_problem(key) if len(key) <= MAX_KEY_CHARS else "too long"
        if problem is not None:
            raise ManifestError(f"{MANIFEST_NAME}: top-level key {key[:40]!r}: {problem}")
        free_text = key != "author"  # name, version and kind have patterns of their own
        if isinstance(value, str) and (problem := text_problem(value, free_text=free_text)):
            raise ManifestError(f"{MANIFEST_NAME}: {key}: {problem}")
        if problem := _value_problem(value, key, 0):
            raise ManifestError(f"{MANIFEST_NAME}: {problem}")
    try:
        return Manifest.model_validate(raw)
    except ValidationError as err:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or '(top level)'}: {e['msg']}"
            for e in err.errors()
        )
        raise ManifestError(f"{MANIFEST_NAME} does not match the schema: {problems}") from None
