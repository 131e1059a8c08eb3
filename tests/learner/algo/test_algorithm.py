"""The Algorithm object: the same update as apply_update, its schedules, rebuild and exact state round trip."""
from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch

from curricula.schema_learning import LearnerConfig, LossConfig, OptimizerConfig
from learner.algo.algorithm import Algorithm
from learner.algo.update import apply_update, make_optimizer
from learner.models import build_model
from learner.transport.batching import Batch


def _model() -> torch.nn.Module:
    torch.manual_seed(0)
    return build_model({"arch": "mlp", "hidden": [8]}, gym.spaces.Box(-1, 1, (3,), np.float32), gym.spaces.Discrete(4))


def _batch(seed: int, T: int = 3, B: int = 4) -> Batch:
    g = torch.Generator().manual_seed(seed)
    return Batch(obs=torch.randn(T + 1, B, 3, generator=g), actions=torch.randint(0, 4, (T, B), generator=g),
                 behaviour_logp=torch.log(torch.full((T, B), 0.25)), rewards=torch.randn(T, B, generator=g),
                 terminated=torch.zeros(T, B, dtype=torch.bool), truncated=torch.zeros(T, B, dtype=torch.bool),
                 trunc_obs=torch.zeros(0, 3), trunc_index=torch.zeros(0, 2, dtype=torch.int64),
                 mask=torch.ones(B, 4, dtype=torch.bool), tasks=["t"] * B, versions=torch.zeros(B, dtype=torch.int64))


LEARNER = LearnerConfig(epochs=2, minibatches=2)
OPT = OptimizerConfig(name="adam", lr=1e-2)


def test_update_is_apply_update_with_the_configured_passes() -> None:
    algo = Algorithm(_model(), LossConfig(), OPT, LEARNER, seed=3)
    ref = _model()
    o = OPT
    ref_opt = make_optimizer(ref, o.name, o.lr, o.eps, o.alpha, o.momentum, o.betas, o.weight_decay, o.critic_lr_scale)
    gen = torch.Generator().manual_seed(3)
    for k in range(3):
        algo.update(_batch(k))
        apply_update(ref, ref_opt, _batch(k), LossConfig(), LEARNER.reward_clip, o.grad_clip, epochs=2, minibatches=2,
                     generator=gen, minibatch_unit=LEARNER.minibatch_unit)
    for (name, a), b in zip(algo.model.state_dict().items(), ref.state_dict().values()):
        assert torch.equal(a, b), name


def test_stage_settings_and_the_linear_schedule() -> None:
    algo = Algorithm(_model(), LossConfig(), OptimizerConfig(name="adam", lr=1e-3, lr_schedule="linear"), LEARNER, 0)
    algo.apply_stage(weight_decay=0.01, lr=2e-3)
    assert algo.lr == pytest.approx(2e-3)
    assert all(g["weight_decay"] == 0.01 for g in algo.optimizer.param_groups)
    algo.schedule(progress=0.25, stage_lr=2e-3)
    assert algo.lr == pytest.approx(1.5e-3)
    algo.schedule(progress=1.5, stage_lr=2e-3)  # past the budget: 0, never negative
    assert algo.lr == 0.0
    const = Algorithm(_model(), LossConfig(), OPT, LEARNER, 0)
    const.schedule(progress=0.5, stage_lr=1.0)
    assert const.lr == pytest.approx(OPT.lr)  # a constant schedule is left alone


def test_rebuild_trains_the_new_network_with_a_fresh_optimiser() -> None:
    algo = Algorithm(_model(), LossConfig(), OPT, LEARNER, 0)
    algo.update(_batch(0))
    grown = _model()
    algo.rebuild(grown)
    assert algo.model is grown
    params = {id(p) for g in algo.optimizer.param_groups for p in g["params"]}
    assert params == {id(p) for p in grown.parameters()}
    assert not algo.optimizer.state  # no moments carried over from the old network


def test_state_round_trip_continues_exactly() -> None:
    a = Algorithm(_model(), LossConfig(), OPT, LEARNER, seed=5)
    a.update(_batch(0))
    saved_model, saved = copy.deepcopy(a.model.state_dict()), copy.deepcopy(a.state_dict())
    a.update(_batch(1))
    b = Algorithm(_model(), LossConfig(), OPT, LEARNER, seed=99)  # another seed: the state must win
    restored = _model()
    restored.load_state_dict(saved_model)
    b.rebuild(restored)
    b.load_state_dict(saved)
    b.update(_batch(1))
    for (name, x), y in zip(a.model.state_dict().items(), b.model.state_dict().values()):
        assert torch.equal(x, y), name


@pytest.mark.parametrize("unit", ["steps", "columns"])
def test_a_recorded_update_with_minibatches_records_the_whole_batch(unit: str) -> None:
    """The EDD record of a multi-step update covers all [T+1, B] samples (not one minibatch's subset)."""
    torch.manual_seed(0)
    model = build_model({"arch": "dpnet-mlp", "hidden": [8, 8], "span": 1},
                        gym.spaces.Box(-1, 1, (3,), np.float32), gym.spaces.Discrete(4))
    learner = LearnerConfig(epochs=2, minibatches=2, minibatch_unit=unit)
    algo = Algorithm(model, LossConfig(), OPT, learner, seed=0)
    batch = _batch(0)
    res = algo.update(batch, record=True)
    from learner.models.edd import effective_decision_depth

    assert effective_decision_depth(res.output.record).numel() == batch.obs.shape[0] * batch.obs.shape[1]
    assert algo.update(batch, record=False).output is None
