"""The P-HRL coach's ball-position predictors in torch (SPPN, its NN ablation, and ours, the
SPPN over deceleration) and their training steps; their data, D2, is `agents.phrl.d2`.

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
    zone_log_masses,
)
from arena.config import ArenaConfig
from arena.observe import OBS_SIZE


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
