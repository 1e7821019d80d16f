"""Fixtures shared by the agents tests."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import torch

from agents.marl.algo import AlgoConfig, Learner
from agents.phrl.bundle import export_phrl_bundle
from agents.phrl.coach import COND_DIM
from agents.phrl.sppn import SPPN, predictor_state


@pytest.fixture
def phrl_bundle(tmp_path):
    """A small untrained P-HRL bundle (16-wide controllers, an SPPN coach) in tmp_path/src."""
    layers = Learner(AlgoConfig(hidden=16, cond_dim=COND_DIM), seed=2).actor.numpy_layers()
    return export_phrl_bundle(tmp_path / "src", layers, coach="sppn",
                              predictor_state=predictor_state(SPPN(4)), name="src",
                              version="1.0.0", description="test")  # fmt: skip


@pytest.fixture
def one_torch_thread() -> Iterator[None]:
    """torch on one thread for the test (fixed-order sums), the setting restored after."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
