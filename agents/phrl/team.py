"""A P-HRL team at play time: the coach (possession, subtasks, a zone predictor) and the three
subtask-conditioned robot controllers, run in numpy from a bundle's weights.

Each step the coach decides from the team's observation (`agents.phrl.coach.Coach`), and
robot k's controller maps (o_k, g_k) to its two wheel commands. The last decision is kept in
`coach_state` (subtask per robot, the predicted zone distribution, the targets), so that a
match loop or a replay can show what the coach decided.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from agents.base import BaseTeam, TeamObservation
from agents.nets import mlp_forward
from agents.phrl.coach import EPSILON_M, T_P, Coach, CoachState, Predictor
from agents.phrl.predict import RandomNearest, numpy_probs
from arena.config import ArenaConfig

COACHES = ("sppn", "nn", "rn", "sppn-decel")


def make_predictor(
    coach: str, state: dict[str, np.ndarray] | None, rng: np.random.Generator, *, t_p: int = T_P
) -> Predictor:
    """The zone predictor of a coach kind: a trained SPPN, NN or SPPN over deceleration
    (numpy weights; the last predicts `t_p` steps ahead), or RN."""
    if coach == "rn":
        rn = RandomNearest(ArenaConfig())
        return lambda row: rn.probs(row, rng)
    if coach not in COACHES:
        raise ValueError(f"unknown coach {coach!r}: expected one of {', '.join(COACHES)}")
    if state is None:
        raise ValueError(f"a {coach} coach needs its predictor weights")
    return lambda row: numpy_probs(state, row, coach, t_p=t_p)


class PhrlTeam(BaseTeam):
    """P-HRL's coach and controllers (see the module docstring)."""

    def __init__(
        self,
        name: str,
        layers: Sequence[tuple[np.ndarray, np.ndarray]],
        *,
        coach: str = "sppn",
        predictor_state: dict[str, np.ndarray] | None = None,
        activation: str = "relu",
        epsilon_m: float = EPSILON_M,
        t_p: int = T_P,
    ) -> None:
        self.name = name
        self.coach_kind = coach
        self.activation = activation
        self._layers = [(np.asarray(w, np.float64), np.asarray(b, np.float64)) for w, b in layers]
        self._predictor_state = predictor_state
        self._epsilon_m, self._t_p = epsilon_m, t_p
        self._batch: list[Coach] = []
        self.coach = self._new_coach(None)

    @property
    def layers(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The controllers' batched (W^T, b) layers, float64."""
        return self._layers

    @property
    def predictor_state(self) -> dict[str, np.ndarray] | None:
        """The zone predictor's weights (None for RN)."""
        return self._predictor_state

    @property
    def coach_state(self) -> CoachState | None:
        """The coach's decision at the last step (None before the first); in lockstep play,
        that of the batch's first match (`coach_states` has them all)."""
        if self._batch:
            return self._batch[0].state
        return self.coach.state

    @property
    def coach_states(self) -> list[CoachState | None]:
        """Each lockstep match's last decision (one entry, `coach_state`, outside a batch)."""
        return [c.state for c in self._batch] if self._batch else [self.coach.state]

    def _new_coach(self, seed: int | None) -> Coach:
        rng = np.random.default_rng(seed)
        predictor = make_predictor(self.coach_kind, self._predictor_state, rng, t_p=self._t_p)
        return Coach(predictor, epsilon_m=self._epsilon_m, t_p=self._t_p)

    def reset(self, seed: int | None = None) -> None:
        """A new match: the coach forgets its subtask; RN's choices follow `seed`."""
        self.coach = self._new_coach(seed)
        self._batch = []

    def act(self, observation: TeamObservation) -> np.ndarray:
        obs = np.asarray(observation.obs, dtype=np.float64)
        decision = self.coach.step(obs)
        return controller_actions(self._layers, obs, decision.cond, self.activation)

    def reset_batch(self, seeds: Sequence[int | None]) -> None:
        """One coach per lockstep match; the controllers run once for the whole batch."""
        self._batch = [self._new_coach(seed) for seed in seeds]

    def act_batch(self, observations: Sequence[TeamObservation]) -> np.ndarray:
        if len(observations) != len(self._batch):
            raise RuntimeError(
                f"act_batch got {len(observations)} observations: call reset_batch with one "
                "seed per match first"
            )
        if not observations:
            return np.zeros((0, 3, 2), dtype=np.float32)
        obs = np.stack([np.asarray(o.obs, dtype=np.float64) for o in observations])  # (n, 3, 40)
        cond = np.stack([c.step(o).cond for c, o in zip(self._batch, obs, strict=True)])
        x = np.concatenate([obs, cond], axis=-1).transpose(1, 0, 2)  # (3, n, 45)
        out = mlp_forward(x, self._layers, self.activation)
        return np.ascontiguousarray(out.transpose(1, 0, 2), dtype=np.float32)


def controller_actions(
    layers: Sequence[tuple[np.ndarray, np.ndarray]],
    obs: np.ndarray,
    cond: np.ndarray,
    activation: str = "relu",
) -> np.ndarray:
    """(3, 2) float32 wheel actions of the three controllers on (o_k, g_k)."""
    x = np.concatenate([obs, cond], axis=-1).astype(np.float64)[:, None, :]  # (3, 1, in)
    return mlp_forward(x, layers, activation)[:, 0, :].astype(np.float32)
