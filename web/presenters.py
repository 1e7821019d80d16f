"""What the HTML pages show, shaped from `web.views`' dicts: pure functions, no database.

The leaderboard's sorting by header links, the schedule form as it was typed (and its
parsing into `services.schedule_tournament` arguments, with messages a person can act on),
manifests flattened into tables, and the template filters for numbers, times and durations.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from typing import Any
from urllib.parse import urlencode

from markupsafe import Markup

from arena.variation import PROFILES
from league.schedule import MAX_SEED
from web.services import ServiceError

MAX_STEPS = 2**31 - 1  # a match length that fits the INTEGER columns it ends up in
MAX_MATCHES_PER_PAIR = 10_000
MAX_NAME = 200  # Tournament.name is a String(200)
MODES = ("match", "rsoccer", "official")
_WHOLE = re.compile(r"[+-]?\d+")

# the leaderboard's columns: (sort key, header); any leaderboard column sorts (see SORT_KEYS)
BOARD_HEADERS = (
    ("rank", "#"),
    ("agent", "Agent"),
    ("elo", "Elo (95 % interval)"),
    ("games", "Games"),
    ("score", "W/D/L"),
    ("goals_for", "Goals for"),
    ("goals_against", "Goals against"),
    ("possession", "Possession"),
    ("passes", "Passes / match"),
    ("interceptions", "Interceptions / match"),
)
SORT_KEYS = frozenset(
    {"rank", "agent", "elo", "openskill", "games", "wins", "draws", "losses", "score"}
    | {"goals_for", "goals_against", "possession", "passes", "interceptions", "shots"}
)
_ASCENDING_FIRST = frozenset({"rank", "agent", "goals_against", "losses"})


# --- leaderboard ------------------------------------------------------------------------------


def sort_leaderboard(
    rows: Sequence[dict[str, Any]], *, sort: str | None, order: str | None
) -> dict[str, Any]:
    """The rows sorted by `sort` (`order` asc or desc), and the headers' links.

    An unknown column is ignored (Elo, best first); an unknown order takes the column's
    natural one (`normalise_sort`). Missing values sort last either way; ties keep the Elo
    order.
    """
    sort, order = normalise_sort(sort, order)

    def key(row: dict[str, Any]) -> Any:
        value = row.get(sort)
        return value.casefold() if isinstance(value, str) else value

    known = [r for r in rows if r.get(sort) is not None]
    known.sort(key=key, reverse=order == "desc")
    ordered = known + [r for r in rows if r.get(sort) is None]
    headers = []
    for column, label in BOARD_HEADERS:
        active = column == sort
        next_order = ("asc" if order == "desc" else "desc") if active else _natural_order(column)
        headers.append(
            {
                "key": column,
                "label": label,
                "href": "?" + urlencode({"sort": column, "order": next_order}),
                "aria_sort": ("ascending" if order == "asc" else "descending") if active else None,
            }
        )
    return {"rows": ordered, "headers": headers, "sort": sort, "order": order}


def normalise_sort(sort: str | None, order: str | None) -> tuple[str, str]:
    """(column, "asc" | "desc") as the leaderboard will sort: an unknown column is Elo, best
    first; an unknown order the column's natural one. Only these pairs can key a cached
    page, whatever a query string says."""
    if sort not in SORT_KEYS:
        return "elo", "desc"
    return sort, order if order in ("asc", "desc") else _natural_order(sort)


def _natural_order(column: str) -> str:
    return "asc" if column in _ASCENDING_FIRST else "desc"


# --- forms ------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, slots=True)
class ScheduleForm:
    """The schedule form as typed (strings), so a refused form comes back as it was."""

    agents: tuple[str, ...] = ()
    matches_per_pair: str = "10"
    steps: str = ""
    seed: str = "1"
    mode: str = "match"
    format: str = "round-robin"
    name: str = ""
    variation: str = ""  # "": the mode's default

    def arguments(self, *, max_id: int) -> dict[str, Any]:
        """Keyword arguments for `services.schedule_tournament`; ServiceError(422) with a
        message naming the field for anything that is not a usable number or choice."""
        if self.mode not in MODES:
            raise ServiceError(422, f"unknown mode {self.mode!r}: choose one of {', '.join(MODES)}")
        if self.variation and self.variation not in PROFILES:
            raise ServiceError(
                422, f"unknown variation {self.variation!r}: choose one of {', '.join(PROFILES)}"
            )
        if len(self.name.strip()) > MAX_NAME:
            raise ServiceError(422, f"the name is over {MAX_NAME} characters")
        return {
            "agents": [_agent_ref(ref, max_id=max_id) for ref in self.agents],
            "format": self.format,
            "matches_per_pair": _whole(
                self.matches_per_pair, "matches per pair", low=1, high=MAX_MATCHES_PER_PAIR
            ),
            "mode": self.mode,
            "steps": _whole(self.steps, "steps", low=1, high=MAX_STEPS, optional=True),
            "seed": _whole(self.seed, "seed", low=0, high=MAX_SEED),
            "name": self.name.strip() or None,
            "variation": self.variation or None,
        }


def _whole(text: str, field: str, *, low: int, high: int, optional: bool = False) -> int | None:
    text = text.strip()
    if not text:
        if optional:
            return None
        raise ServiceError(422, f"{field} is required: enter a whole number from {low} to {high}")
    if not _WHOLE.fullmatch(text):
        shown = text if len(text) <= 20 else text[:20] + "…"
        raise ServiceError(422, f"{field} must be a whole number, not {shown!r}")
    value = int(text) if len(text) <= 30 else None  # longer is out of range anyway
    if value is None or not low <= value <= high:
        shown = f", not {value:,}" if value is not None else ""
        raise ServiceError(422, f"{field} must be between {low:,} and {high:,}{shown}")
    return value


def _agent_ref(ref: str, *, max_id: int) -> int | str:
    """An agent id from a checkbox (or a built-in's name, for built-ins not yet registered)."""
    ref = ref.strip()
    if ref.isdigit():
        if len(ref) > 20 or not 1 <= int(ref) <= max_id:
            raise ServiceError(422, f"no agent with id {ref[:20]}")
        return int(ref)
    return ref


def builtin_choices(registered: Iterable[str]) -> list[tuple[str, str]]:
    """(value, label) checkboxes for the built-in teams not registered yet: the service
    registers a built-in the first time it is scheduled."""
    from agents.registry import BUILTINS

    known = set(registered)
    return [(name, f"{name} (built-in)") for name in sorted(BUILTINS) if name not in known]


# --- records ----------------------------------------------------------------------------------


def manifest_rows(manifest: Mapping[str, Any]) -> dict[str, list[tuple[str, str]]]:
    """The manifest as two tables of (key, value): `training` (its training metadata) and
    `other` (architecture, obs_spec, ...); nested keys are dotted."""
    shown = {"name", "version", "description", "author", "kind", "training"}
    training = manifest.get("training")
    return {
        "training": _flatten(training) if isinstance(training, Mapping) else [],
        "other": _flatten({k: v for k, v in manifest.items() if k not in shown}),
    }


def _flatten(data: Mapping[str, Any], prefix: str = "") -> list[tuple[str, str]]:
    rows: list[tuple[str, str]] = []
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            rows += _flatten(value, f"{name}.")
        else:
            rows.append((name, _plain_text(value)))
    return rows


def _plain_text(value: Any) -> str:
    if isinstance(value, list) and all(isinstance(v, str | int | float) for v in value):
        return ", ".join(str(v) for v in value)
    if isinstance(value, list | dict):
        return json.dumps(value, sort_keys=True)
    if value is None:
        return "–"
    return str(value)


def result_for(match: Mapping[str, Any], agent_id: int) -> str | None:
    """W, D or L for the agent in a finished match (None while it is not finished)."""
    if match["status"] != "finished":
        return None
    if match["winner"] is None:
        return "D"
    return "W" if match[match["winner"]]["id"] == agent_id else "L"


# --- template filters -------------------------------------------------------------------------


def num(value: float | None, digits: int = 0) -> str:
    """A number with thousands separators and `digits` decimals; a dash when unknown."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    if round(value, digits) == 0:
        value = 0  # no "-0.000"
    return f"{value:,.{digits}f}" if digits else f"{round(value):,}"


def pct(value: float | None, digits: int = 0) -> str:
    """A fraction as a percentage."""
    if value is None or not math.isfinite(value):
        return "–"
    return f"{100 * value:.{digits}f} %"


def when(value: str | None) -> Markup:
    """An ISO timestamp as a `<time>` element, shown in UTC to the minute."""
    if not value:
        return Markup("–")
    try:
        moment = dt.datetime.fromisoformat(value)
    except ValueError:
        return Markup("{}").format(value)
    if moment.tzinfo is not None:
        moment = moment.astimezone(dt.UTC)
    text = moment.strftime("%Y-%m-%d %H:%M UTC")
    return Markup('<time datetime="{}">{}</time>').format(value, text)


def duration(seconds: float | None) -> str:
    """Seconds as a rough human duration (an ETA)."""
    if seconds is None or not math.isfinite(seconds):
        return "unknown"
    seconds = max(round(seconds), 0)
    if seconds < 90:
        return f"{seconds} s"
    if seconds < 90 * 60:
        return f"{round(seconds / 60)} min"
    return f"{seconds / 3600:.1f} h"


def format_details(details: Mapping[str, Any] | None) -> str:
    """An event's details as `key=value` pairs, numbers to 3 decimals."""
    if not details:
        return ""
    parts = []
    for key, value in details.items():
        if value is None:
            continue  # e.g. the first possession has no previous holder
        if isinstance(value, float):
            value = f"{value:.3f}".rstrip("0").rstrip(".") if math.isfinite(value) else value
        parts.append(f"{key}={value}")
    return ", ".join(parts)
