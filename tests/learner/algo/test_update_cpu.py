"""An update given a CPU-time ledger charges its backward passes and optimiser steps, within the thread's time."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from curricula.schema_learning import LearnerConfig, LossConfig, OptimizerConfig
from learner.algo.algorithm import Algorithm
from learner.models import build_model
from learner.transport.batching import Batch
from protocol.cputime import LEARNER_COMPONENTS, CpuLedger, clock


def _batch(T: int = 5, B: int = 8) -> Batch:
    g = torch.Generator().manual_seed(0)
    return Batch(obs=torch.randn(T + 1, B, 3, generator=g), actions=torch.randint(0, 4, (T, B), generator=g),
                 behaviour_logp=torch.log(torch.full((T, B), 0.25)), rewards=torch.randn(T, B, generator=g),
                 terminated=torch.zeros(T, B, dtype=torch.bool), truncated=torch.zeros(T, B, dtype=torch.bool),
                 trunc_obs=torch.zeros(0, 3), trunc_index=torch.zeros(0, 2, dtype=torch.int64),
                 mask=torch.ones(B, 4, dtype=torch.bool), tasks=["t"] * B, versions=torch.zeros(B, dtype=torch.int64))


def test_every_gradient_step_charges_backward_and_optimizer() -> None:
    model = build_model({"arch": "mlp", "hidden": [16]}, gym.spaces.Box(-1, 1, (3,), np.float32), gym.spaces.Discrete(4))
    algo = Algorithm(model, LossConfig(), OptimizerConfig(name="adam", lr=1e-3), LearnerConfig(epochs=2, minibatches=2),
                     seed=0)
    algo.cpu = CpuLedger(LEARNER_COMPONENTS)
    c0 = clock()
    for _ in range(3):
        algo.update(_batch())
    spent = clock() - c0
    s = algo.cpu.seconds
    assert s["backward"] > 0 and s["optimizer"] > 0
    assert s["backward"] + s["optimizer"] <= spent
    assert all(s[c] == 0 for c in LEARNER_COMPONENTS if c not in ("backward", "optimizer"))  # the service's
