"""The P-HRL coach's ball-position predictors (SPPN and its NN and RN ablations) and their data.

The coach predicts which of the 36 zones (`arena.zones`, team frame) the ball will be in T_p
steps later (paper II.C, Eq. 2): pos_z = h(sum_k g(o)_k f_k(o^k)), g = softmax, with o^1, o^2,
o^3 the home, away and ball parts. Each expert f_k and the fusion net h have three fully
connected layers of 128 (section III). Ours, as the paper leaves them open: ReLU after every
expert layer (the gate mixes hidden features); the gate is 40 -> 128 -> 3, ReLU between; h is
128 -> 128 -> 128 -> 36, ReLU between, ending in logits; nn.Linear's default init, drawn from
an explicit generator. Bundles run without torch: `numpy_probs` and `numpy_gates` repeat the
forward pass in float64 on weights read from safetensors.

`DecelSPPN` (coach kind "sppn-decel", ours) mixes the SPPN with a physics prior: the paper's
SPPN alone predicts worse than extrapolating the ball's roll (docs/results.md, RQ3), so the
mixture starts from that extrapolation and learns where, and how far, to leave it.
"""

from __future__ import annotations

import collections
import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from agents.phrl.predict import (
    EXPERTS,
    MIX_LOGIT_INIT,
    SPREAD_INIT_M,
    decel_point,
    layer_specs,
    zone_label,
    zone_log_masses,
)
from arena.config import ArenaConfig
from arena.observe import OBS_SIZE
from arena.zones import N_ZONES


class _MLP(nn.Module):
    """Linear layers with ReLU between them (and after the last one when `relu_out`)."""

    def __init__(
        self, sizes: tuple[int, ...], *, relu_out: bool, generator: torch.Generator
    ) -> None:
        super().__init__()
        self.relu_out = relu_out
        self.layers = nn.ModuleList()
        for n_in, n_out in zip(sizes[:-1], sizes[1:], strict=True):
            # skip_init leaves the global RNG alone; the values are drawn below
            layer = nn.utils.skip_init(nn.Linear, n_in, n_out)
            bound = 1.0 / math.sqrt(n_in)  # nn.Linear's default range for weight and bias
            with torch.no_grad():
                layer.weight.uniform_(-bound, bound, generator=generator)
                layer.bias.uniform_(-bound, bound, generator=generator)
            self.layers.append(layer)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        last = len(self.layers) - 1
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < last or self.relu_out:
                x = torch.relu(x)
        return x


class _Predictor(nn.Module):
    """What both networks share: sub-networks built from `layer_specs`, checks, `probs`."""

    kind: str
    fusion: _MLP

    def __init__(self, seed: int | torch.Generator = 0) -> None:
        """Initialise deterministically from a seed or an explicit torch.Generator."""
        super().__init__()
        gen = seed if isinstance(seed, torch.Generator) else torch.Generator().manual_seed(seed)
        for name, (sizes, relu_out) in layer_specs(self.kind).items():
            self.add_module(name, _MLP(sizes, relu_out=relu_out, generator=gen))

    @staticmethod
    def _check(obs: torch.Tensor) -> None:
        if obs.shape[-1:] != (OBS_SIZE,):
            raise ValueError(f"observations must be (..., {OBS_SIZE}), got {tuple(obs.shape)}")

    def probs(self, obs: torch.Tensor) -> torch.Tensor:
        """Zone probabilities, (..., 40) -> (..., 36)."""
        return torch.softmax(self(obs), dim=-1)


class SPPN(_Predictor):
    """Soccer position prediction network: three experts (home, away, ball), a softmax gate
    over them, and a fusion net giving logits over the 36 zones."""

    kind = "sppn"
    gate: _MLP

    def gates(self, obs: torch.Tensor) -> torch.Tensor:
        """Gating weights g(o), shape (..., 3), in the order home, away, ball."""
        self._check(obs)
        return torch.softmax(self.gate(obs), dim=-1)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Zone logits, (..., 40) -> (..., 36)."""
        g = self.gates(obs)
        feats = [self.get_submodule(name)(obs[..., part]) for name, part in EXPERTS.items()]
        return self.fusion(sum(g[..., k : k + 1] * f for k, f in enumerate(feats)))


class NNPredictor(_Predictor):
    """The paper's NN ablation: one expert over the whole, unsplit observation, no gate
    (its weight is fixed at 1), the same fusion net as SPPN."""

    kind = "nn"
    expert: _MLP

    def gates(self, obs: torch.Tensor) -> torch.Tensor:
        """The single expert's weight, always 1: shape (..., 1)."""
        self._check(obs)
        return obs.new_ones((*obs.shape[:-1], 1))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Zone logits, (..., 40) -> (..., 36)."""
        self._check(obs)
        return self.fusion(self.expert(obs))


class _Spread(nn.Module):
    """The deceleration prior's spread, (log a, log b) of s = a + b d (`decel_prior`)."""

    def __init__(self) -> None:
        super().__init__()
        self.spread = nn.Parameter(torch.tensor(SPREAD_INIT_M, dtype=torch.float32).log())


class DecelSPPN(SPPN):
    """The SPPN mixed with constant deceleration (ours; kind "sppn-decel"):
    p(z | o) = (1 - w(o)) prior(z | o) + w(o) SPPN(z | o), w = sigmoid(mix(o)), where the
    prior is `decel_prior`, a distribution around the point the rolling ball would reach in
    T_p steps whose spread is learned. The mix net (40 -> 64 -> 1) starts at w = 0.12, so the
    untrained predictor ranks zones as the deceleration baseline does; training moves weight
    to the SPPN where the ball will not roll freely (a robot about to strike it, a wall). The
    forward pass returns log p, which cross-entropy and `probs` take as logits."""

    kind = "sppn-decel"
    mix: _MLP

    def __init__(
        self, seed: int | torch.Generator = 0, *, t_p: int = 30, cfg: ArenaConfig | None = None
    ) -> None:
        super().__init__(seed)
        self.t_p, self.cfg = t_p, cfg or ArenaConfig()
        self.prior = _Spread()
        with torch.no_grad():
            self.mix.layers[-1].bias.fill_(MIX_LOGIT_INIT)

    def prior_logp(self, obs: torch.Tensor) -> torch.Tensor:
        """`decel_prior` with gradients for the spread: the point depends on the observation
        alone (data, no gradient), so it comes from numpy; the masses from torch."""
        self._check(obs)
        point, travel = decel_point(obs.detach().cpu().numpy(), self.cfg, t_p=self.t_p)
        a, b = self.prior.spread.double().exp()
        scale = a + b * torch.from_numpy(travel)
        logp = zone_log_masses(torch.from_numpy(point), scale, self.cfg, tanh=torch.tanh,
                               log=torch.log, asarray=torch.as_tensor)  # fmt: skip
        return torch.log_softmax(logp, dim=-1).to(obs.dtype)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Log zone probabilities, (..., 40) -> (..., 36)."""
        lw = self.mix(obs)
        sppn = torch.log_softmax(super().forward(obs), dim=-1)
        return torch.logaddexp(F.logsigmoid(-lw) + self.prior_logp(obs), F.logsigmoid(lw) + sppn)


PREDICTOR_CLASSES: dict[str, type[SPPN] | type[NNPredictor]] = {
    "sppn": SPPN, "nn": NNPredictor, "sppn-decel": DecelSPPN}  # fmt: skip


def new_predictor(kind: str, seed: int = 0, *, t_p: int = 30) -> SPPN | NNPredictor:
    """A freshly initialised predictor of a learned kind ("sppn", "nn", "sppn-decel")."""
    if kind not in PREDICTOR_CLASSES:
        raise ValueError(f"unknown predictor kind {kind!r}: expected one of "
                         f"{', '.join(PREDICTOR_CLASSES)}")  # fmt: skip
    if kind == "sppn-decel":
        return DecelSPPN(seed, t_p=t_p)
    return PREDICTOR_CLASSES[kind](seed)


class PredictionBuffer:
    """Replay buffer D2 of (observation, zone label) pairs, with a held-out split by episode.

    Pairs from one episode are correlated (each one's label is the next one's ball), so the
    split is by whole episodes: episode e is held out when (e + 1) % `holdout_every` == 0
    (the 10th, 20th, ... episode by default) and the rest train. A caller names a pair's
    episode with `add(..., episode=e)` (when episodes interleave, as matches played in
    lockstep do) or starts one with `new_episode()`, which the pairs added after it without
    `episode=` belong to. A pair added before the first `new_episode()` and without
    `episode=` counts as an episode of its own, numbered by its order of addition: a caller
    that never marks episodes gets a split by pairs, which is optimistic (see above).

    The training part holds `capacity` pairs and the held-out part `held_capacity` (default
    `max(1, capacity // holdout_every)`); each overwrites its oldest pair when full.
    """

    def __init__(
        self, capacity: int, *, holdout_every: int = 10, held_capacity: int | None = None
    ) -> None:
        if capacity < 1 or holdout_every < 2 or (held_capacity is not None and held_capacity < 1):
            raise ValueError("capacity and held_capacity must be >= 1 and holdout_every >= 2")
        self.holdout_every = holdout_every
        self.n_added = 0
        self.current_episode: int | None = None  # the one `new_episode` started last
        self._train = _Ring(capacity)
        self._held = _Ring(held_capacity or max(1, capacity // holdout_every))

    def __len__(self) -> int:
        """Training pairs stored."""
        return self._train.size

    @property
    def n_held_out(self) -> int:
        return self._held.size

    def new_episode(self) -> int:
        """Start the next episode (0, 1, ...): the pairs added from now on without `episode=`
        belong to it. Returns its id."""
        last = self.current_episode
        self.current_episode = 0 if last is None else last + 1
        return self.current_episode

    def holds_out(self, episode: int) -> bool:
        """Whether the pairs of `episode` go to the held-out part."""
        return (episode + 1) % self.holdout_every == 0

    def add(self, obs: np.ndarray, label: int | np.ndarray, *, episode: int | None = None) -> None:
        """Store one pair (obs (40,), label) or a batch (obs (B, 40), labels (B,)), all of
        episode `episode` (default: the current one, see the class docstring)."""
        obs = np.asarray(obs, dtype=np.float32)
        labels = np.asarray(label)
        if obs.ndim == 1:
            obs, labels = obs[None], labels.reshape(1)
        if obs.ndim != 2 or obs.shape[1] != OBS_SIZE or labels.shape != (len(obs),):
            raise ValueError(
                f"expected obs (B, {OBS_SIZE}) and labels (B,), got {obs.shape} and {labels.shape}"
            )
        if labels.dtype.kind not in "iu" or np.any((labels < 0) | (labels >= N_ZONES)):
            raise ValueError(f"labels must be integer zone indices 0..{N_ZONES - 1}")
        if episode is not None and (not isinstance(episode, int | np.integer) or episode < 0):
            raise ValueError(f"episode must be an integer >= 0, got {episode!r}")
        episode = self.current_episode if episode is None else int(episode)
        if episode is None:  # unmarked pairs: each its own episode, by order of addition
            split_ids = self.n_added + np.arange(len(obs))
            ids = np.full(len(obs), -1)
        else:
            split_ids = ids = np.full(len(obs), episode)
        held = (split_ids + 1) % self.holdout_every == 0  # `holds_out`, for each pair
        self._train.extend(obs[~held], labels[~held], ids[~held])
        self._held.extend(obs[held], labels[held], ids[held])
        self.n_added += len(obs)

    def sample(self, batch: int, rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """`batch` training pairs drawn uniformly with replacement: (obs float32, labels
        int64) tensors."""
        if self._train.size == 0:
            raise ValueError("the buffer holds no training pairs yet")
        idx = rng.integers(0, self._train.size, size=batch)
        return torch.from_numpy(self._train.obs[idx]), torch.from_numpy(self._train.labels[idx])

    def held_out(self) -> tuple[torch.Tensor, torch.Tensor]:
        """All held-out pairs (copies, in slot order)."""
        n = self._held.size
        return torch.tensor(self._held.obs[:n]), torch.tensor(self._held.labels[:n])

    def training(self) -> tuple[torch.Tensor, torch.Tensor]:
        """All training pairs (copies, in slot order)."""
        n = self._train.size
        return torch.tensor(self._train.obs[:n]), torch.tensor(self._train.labels[:n])

    def episodes(self, *, held_out: bool = False) -> np.ndarray:
        """The episode id of each training (or held-out) pair, in the slot order of
        `training()` (or `held_out()`); -1 for a pair added outside any episode."""
        part = self._held if held_out else self._train
        return part.episodes[: part.size].copy()

    def all_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """Every pair stored, training and held-out together, as numpy arrays."""
        obs, labels = zip(self.training(), self.held_out(), strict=True)
        return torch.cat(obs).numpy(), torch.cat(labels).numpy()

    def all_episodes(self) -> np.ndarray:
        """The episode id of each pair of `all_pairs()`, in its order."""
        return np.concatenate([self.episodes(), self.episodes(held_out=True)])


class _Ring:
    """Preallocated (obs, label, episode id) arrays written round-robin."""

    def __init__(self, capacity: int) -> None:
        self.obs = np.zeros((capacity, OBS_SIZE), dtype=np.float32)
        self.labels = np.zeros(capacity, dtype=np.int64)
        self.episodes = np.zeros(capacity, dtype=np.int64)
        self.next = 0
        self.size = 0

    def extend(self, obs: np.ndarray, labels: np.ndarray, episodes: np.ndarray) -> None:
        cap = len(self.labels)
        n = len(obs)
        # only the last `cap` of a long batch survive; drop the rest so no slot is written twice
        skip = max(n - cap, 0)
        idx = (self.next + skip + np.arange(n - skip)) % cap
        self.obs[idx] = obs[skip:]
        self.labels[idx] = labels[skip:]
        self.episodes[idx] = episodes[skip:]
        self.next = (self.next + n) % cap
        self.size = min(self.size + n, cap)


def cross_entropy_step(
    model: nn.Module, optimizer: torch.optim.Optimizer, obs: torch.Tensor, labels: torch.Tensor
) -> float:
    """One gradient step on the cross-entropy between the zone logits and the labels;
    returns the loss before the step."""
    model.train()
    loss = F.cross_entropy(model(obs), labels)
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    return float(loss.item())


def topk_accuracy(
    scores: torch.Tensor | np.ndarray, labels: torch.Tensor | np.ndarray, k: int
) -> float:
    """Fraction of rows whose label is among the `k` highest scores (logits or probs)."""
    scores, labels = torch.as_tensor(scores), torch.as_tensor(labels)
    if scores.ndim != 2 or labels.shape != scores.shape[:1] or len(labels) == 0:
        raise ValueError(
            f"expected scores (B, Z) and labels (B,), B > 0, got "
            f"{tuple(scores.shape)} and {tuple(labels.shape)}"
        )
    if not 1 <= k <= scores.shape[1]:
        raise ValueError(f"k must be 1..{scores.shape[1]}, got {k}")
    top = scores.topk(k, dim=1).indices
    return float((top == labels[:, None]).any(dim=1).double().mean().item())


def evaluate_predictor(
    model: nn.Module, obs: torch.Tensor, labels: torch.Tensor
) -> dict[str, float]:
    """Cross-entropy loss and top-1 / top-2 accuracy on (obs, labels), without gradients."""
    was_training = model.training
    model.eval()
    with torch.no_grad():
        logits = model(obs)
        loss = float(F.cross_entropy(logits, labels).item())
    model.train(was_training)
    return {
        "loss": loss,
        "top1": topk_accuracy(logits, labels, 1),
        "top2": topk_accuracy(logits, labels, 2),
    }


def predictor_state(model: SPPN | NNPredictor) -> dict[str, np.ndarray]:
    """The weights as a flat name -> float32 array dict (for safetensors.numpy.save_file)."""
    return {
        name: t.detach().cpu().numpy().astype(np.float32, copy=True)
        for name, t in model.state_dict().items()
    }


class WindowPairs:
    """One match's D2 pairs: the observation (robot 0's row) at a step is paired with the zone
    the ball is in T_p steps later, unless a restart came between them: a kickoff after a
    goal, or a free ball's re-placement, moves the ball, so the zone after it says nothing
    about the play before it. A window starts every `stride` steps: every T_p steps (the
    default, one pair per window and no two sharing a step), or down to every step (stride
    1), which gives T_p times the pairs, each overlapping its neighbours. The pairs go to
    `buffer` as episode `episode` (by default the buffer's current one)."""

    def __init__(
        self,
        t_p: int,
        cfg: ArenaConfig,
        buffer: PredictionBuffer,
        *,
        episode: int | None = None,
        stride: int | None = None,
    ) -> None:
        stride = t_p if stride is None else stride
        if not 1 <= stride <= t_p:
            raise ValueError(f"stride must be between 1 and T_p = {t_p}, got {stride}")
        self.t_p, self.cfg, self.buffer, self.episode = t_p, cfg, buffer, episode
        self.stride = stride
        self.pending: collections.deque[tuple[int, np.ndarray]] = collections.deque()

    def see(self, step: int, row: np.ndarray, *, restart: bool) -> None:
        """The observation after `step`; `restart` when that step re-placed the bodies (the
        row is then the new placement's, and may start the next window)."""
        if restart:
            self.pending.clear()
        row = np.asarray(row, dtype=np.float32)
        # windows whose T_p steps are up end here (any older were cut by a gap in the steps)
        while self.pending and self.pending[0][0] <= step - self.t_p:
            start, first = self.pending.popleft()
            if start == step - self.t_p:
                self.buffer.add(first, int(zone_label(row, self.cfg)), episode=self.episode)
        if step % self.stride == 0:
            self.pending.append((step, row))
