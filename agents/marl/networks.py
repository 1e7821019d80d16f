"""Several small MLPs evaluated as one batched pass (torch.baddbmm over a leading net axis).

MADDPG keeps one actor and one critic per robot; with three (or six, for twin critics) nets of
the same shape, one batched matrix product per layer replaces three separate ones, which on a
CPU is what makes the update cheap. The layout matches `agents.nets.mlp_forward`: weights
(n, in, out), biases (n, 1, out), so trained actors export to `mlp` bundles unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from agents.features import transform


class BatchedMLP(nn.Module):
    """`n` MLPs in -> hidden... -> out with ReLU between layers and an optional tanh on top.

    With `features` other than `rsoccer` (an actor's, `agents.features`), the input is the
    observation rows and the nets widen them first: sizes[0] is then the widened size.
    """

    def __init__(
        self,
        n: int,
        sizes: Sequence[int],
        *,
        tanh_out: bool,
        generator: torch.Generator,
        features: str = "rsoccer",
    ) -> None:
        super().__init__()
        self.n = n
        self.sizes = list(sizes)
        self.features = features
        self.tanh_out = tanh_out
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(self.sizes[:-1], self.sizes[1:], strict=True):
            # PyTorch's nn.Linear default: U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for both
            bound = 1.0 / math.sqrt(fan_in)
            w = torch.empty(n, fan_in, fan_out).uniform_(-bound, bound, generator=generator)
            b = torch.empty(n, 1, fan_out).uniform_(-bound, bound, generator=generator)
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(b))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(n, batch, in) -> (n, batch, out)."""
        out = self.pre_activation(x)
        return torch.tanh(out) if self.tanh_out else out

    def pre_activation(self, x: torch.Tensor) -> torch.Tensor:
        """The last layer's output before the tanh (what the actor regulariser penalises)."""
        last = len(self.weights) - 1
        x = transform(x, self.features)
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(b, x, w)
            if i < last:
                x = torch.relu(x)
        return x

    def numpy_layers(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The weights as `agents.kinds.MlpTeam` runs them (float64 copies of the float32
        values, the same numbers a bundle of this net loads)."""
        return [
            (w.detach().numpy().astype(np.float64), b.detach().numpy().astype(np.float64))
            for w, b in zip(self.weights, self.biases, strict=True)
        ]

    def sequential(self, k: int) -> nn.Sequential:
        """Net `k` as a plain nn.Sequential of Linear/ReLU (and Tanh), for bundle export."""
        modules: list[nn.Module] = []
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            linear = nn.Linear(w.shape[1], w.shape[2])
            with torch.no_grad():
                linear.weight.copy_(w[k].T)
                linear.bias.copy_(b[k, 0])
            modules.append(linear)
            if i < last:
                modules.append(nn.ReLU())
        if self.tanh_out:
            modules.append(nn.Tanh())
        return nn.Sequential(*modules)
