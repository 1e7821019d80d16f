"""Input features an actor may compute from its robot's observation row before its first layer.

`rsoccer` is the 40-float row itself (arena.observe). `egocentric` appends 23 floats seen
from the robot: where the ball, the two teammates, the three opponents and the two goal
centres are in the robot's own frame (forward along its heading, left across it), the ball's
velocity relative to the robot in that frame, the robot's own velocity in it, and the ball's
distance and bearing (a unit vector). Every rule-based VSSS controller starts from these
(`agents.scripted.control` turns by the bearing and reverses when the point is behind), and
a network given only the field frame has to learn that rotation from data: in a DAgger run,
an MLP on the 40 floats fitted the scripted team's commands on the matches it trained on and
explained under a tenth of them on a held-out match (agents/bundles/README.md).

The same function runs on numpy arrays (the bundle's `MlpTeam`) and torch tensors (the
trainers' actors), on any leading shape; units stay the observation's (positions over
0.9 m, speeds over the top wheel speed).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from arena.observe import OBS_SIZE, POS_NORM_M

FEATURES = ("rsoccer", "egocentric")
EGO_SIZE = 23
GOAL_X = 0.75 / POS_NORM_M  # the goal lines, in the observation's units (spec: 1.5 m field)

# column offsets in an observation row
_BALL, _SELF, _MATES, _OPPS = 0, 4, (11, 18), (25, 30, 35)


def input_size(features: str) -> int:
    """How many floats an actor's first layer takes under `features`."""
    check(features)
    return OBS_SIZE + (EGO_SIZE if features == "egocentric" else 0)


def check(features: Any) -> str:
    if features not in FEATURES:
        raise ValueError(f"features must be one of {', '.join(FEATURES)}, got {features!r}")
    return features


def transform(obs: Any, features: str) -> Any:
    """(..., 40) observation rows -> (..., input_size(features)), numpy or torch alike."""
    if check(features) == "rsoccer":
        return obs
    if _is_torch(obs):
        import torch

        stack, cat = (lambda xs: torch.stack(xs, dim=-1)), (lambda xs: torch.cat(xs, dim=-1))
    else:
        stack, cat = (lambda xs: np.stack(xs, axis=-1)), (lambda xs: np.concatenate(xs, axis=-1))
    x, y = obs[..., _SELF], obs[..., _SELF + 1]
    sin, cos = obs[..., _SELF + 2], obs[..., _SELF + 3]
    vx, vy = obs[..., _SELF + 4], obs[..., _SELF + 5]

    def local(dx: Any, dy: Any) -> tuple[Any, Any]:
        return dx * cos + dy * sin, dy * cos - dx * sin

    cols: list[Any] = []
    points = [(obs[..., _BALL], obs[..., _BALL + 1])]
    points += [(obs[..., c], obs[..., c + 1]) for c in (*_MATES, *_OPPS)]
    for px, py in points:
        cols += local(px - x, py - y)
    for gx in (GOAL_X, -GOAL_X):  # the opponent's goal, then the own
        cols += local(gx - x, 0.0 * x - y)
    cols += local(obs[..., _BALL + 2] - vx, obs[..., _BALL + 3] - vy)
    cols += local(vx, vy)
    fx, fy = cols[0], cols[1]
    dist = (fx * fx + fy * fy + 1e-8) ** 0.5
    cols += [dist, fx / dist, fy / dist]
    return cat([obs, stack(cols)])


def _is_torch(value: Any) -> bool:
    return type(value).__module__.startswith("torch")
