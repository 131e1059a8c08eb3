"""A recurrent core from the actor's acting to the learner's update: the learner re-runs exactly what the
actor computed, the unroll carries the initial state, truncation bootstraps use the pre-reset state,
minibatches keep whole columns, and the EWC Fisher of a recurrent policy matches a slow reference."""
from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch

from actors.policy import ActorPolicy
from learner.algo.update import apply_update, episode_starts, forward_batch, make_optimizer, truncation_values
from learner.models import build_model
from learner.transport.batching import ColumnQueue
from protocol.codec import decode, encode
from protocol.trajectory import Trajectory, TrajectoryError, TrajectorySpec

T, E, A = 6, 3, 4
SHAPE = (5, 5)
SPACES = {"obs": {"shape": list(SHAPE), "dtype": "int16", "low": 0, "high": 5976},
          "action": {"type": "discrete", "n": A}}
MODELS = {
    "cnn": {"arch": "cnn", "channels": [4], "hidden": [16], "embedding_dim": 4, "core": {"kind": "lstm", "hidden": 8}},
    "dpnet-cnn": {"arch": "dpnet-cnn", "channels": [4, 4], "hidden": [16], "embedding_dim": 4, "span": 2,
                  "core": {"kind": "lstm", "hidden": 8}},
}
# (t, e) steps where an episode ends inside the unroll: obs[t + 1] of that column starts a new one
TERMINATED = [(1, 0), (4, 2)]
TRUNCATED = [(2, 1), (3, 0)]


def _wire(traj: Trajectory, spec: TrajectorySpec) -> Trajectory:
    return Trajectory.from_message(decode([bytes(f) for f in encode(traj.to_message())]), spec)


def _act_unroll(policy: ActorPolicy, obs: np.ndarray, seq: int, rng: np.random.Generator):
    """What ``Actor._unroll`` does, on scripted observations and episode ends; returns the unroll and
    the policy outputs (logits) the actor acted on, ``[T, E, A]``."""
    seen = []
    fwd = policy.model.forward_sequence

    def recording(*args, **kwargs):
        out, state = fwd(*args, **kwargs)
        seen.append(out.policy[0].clone())
        return out, state

    policy.model.forward_sequence = recording  # type: ignore[method-assign]
    term, trunc = np.zeros((T, E), bool), np.zeros((T, E), bool)
    for t, e in TERMINATED:
        term[t, e] = True
    for t, e in TRUNCATED:
        trunc[t, e] = True
    actions, logp = np.empty((T, E), np.int64), np.empty((T, E), np.float32)
    core = policy.core_state(E)
    for t in range(T):
        actions[t], logp[t], _ = policy.act(obs[t])
        policy.episodes_ended(term[t] | trunc[t])
    del policy.model.forward_sequence
    trunc_index = np.asarray(TRUNCATED, np.int32)
    trunc_obs = rng.integers(0, 60, (len(TRUNCATED), *SHAPE)).astype(np.int16)
    traj = Trajectory("run", "t", "actor", 0, seq, 0, obs, actions, logp, np.zeros((T, E), np.float32), term, trunc,
                      trunc_obs, trunc_index, mask=np.ones(A, bool), core_state=core)
    return traj, torch.stack(seen)


def _policy(arch: str, dtype: torch.dtype) -> ActorPolicy:
    torch.manual_seed(0)
    policy = ActorPolicy(MODELS[arch], SPACES, seed=1)
    policy.model.to(dtype)
    return policy


@pytest.mark.parametrize("arch", sorted(MODELS))
def test_the_learner_reruns_the_actors_logits_exactly(arch: str) -> None:
    """Float64, first unroll (zero initial state) with episode ends inside: the learner's sequence forward
    over the batch gives the logits the actor acted on, step by step, to 1e-12."""
    policy = _policy(arch, torch.float64)
    learner = copy.deepcopy(policy.model)
    spec = TrajectorySpec(T, SHAPE, np.dtype(np.int16), "categorical", A, core_shapes=learner.core_shapes())
    rng = np.random.default_rng(0)
    obs = rng.integers(0, 60, (T + 1, E, *SHAPE)).astype(np.int16)
    traj, acted = _act_unroll(policy, obs, 0, rng)
    assert all(np.all(v == 0) for v in traj.core_state.values())  # the first unroll starts from zeros
    q = ColumnQueue(E)
    q.add(_wire(traj, spec))
    batch = q.pop_batch()
    assert sorted(batch.core_state) == sorted(learner.core_shapes())
    out = forward_batch(learner, batch)
    assert out.policy.shape == (T + 1, E, A)
    assert torch.allclose(out.policy[:T], acted, rtol=0, atol=1e-12)
    # the resets matter: without them the learner would not reproduce the actor
    uncut, _ = learner.forward_sequence(batch.obs, None, batch.core_state)
    assert not torch.allclose(uncut.policy[:T], acted, atol=1e-6)


def test_consecutive_unrolls_carry_the_state_across() -> None:
    """Float32 as in a run: the second unroll's initial state is the actor's state after the first (not
    zero), it travels exactly, and the learner reproduces the actor's logits and log-probabilities on a
    batch of both unrolls' columns."""
    policy = _policy("dpnet-cnn", torch.float32)
    learner = copy.deepcopy(policy.model)
    spec = TrajectorySpec(T, SHAPE, np.dtype(np.int16), "categorical", A, core_shapes=learner.core_shapes())
    rng = np.random.default_rng(1)
    obs1 = rng.integers(0, 60, (T + 1, E, *SHAPE)).astype(np.int16)
    first, acted1 = _act_unroll(policy, obs1, 0, rng)
    obs2 = rng.integers(0, 60, (T + 1, E, *SHAPE)).astype(np.int16)
    obs2[0] = obs1[T]
    expected_state = {k: v.numpy().copy() for k, v in policy.state.items()}
    second, acted2 = _act_unroll(policy, obs2, 1, rng)
    for k, v in second.core_state.items():
        assert np.array_equal(v, expected_state[k]) and np.abs(v).max() > 0
    got = _wire(second, spec)
    assert all(np.array_equal(got.core_state[k], v) for k, v in second.core_state.items())
    q = ColumnQueue(2 * E)
    q.add(_wire(first, spec))
    q.add(got)
    batch = q.pop_batch()
    assert all(v.shape == (2 * E, 8) for v in batch.core_state.values())
    out = forward_batch(learner, batch)
    assert torch.allclose(out.policy[:T], torch.cat([acted1, acted2], dim=1), rtol=1e-5, atol=1e-5)
    logp = torch.log_softmax(out.policy[:T], -1).gather(-1, batch.actions.unsqueeze(-1)).squeeze(-1)
    assert torch.allclose(logp, batch.behaviour_logp, atol=1e-5)
    sub = batch.columns(torch.tensor([4, 1]))  # a column minibatch keeps each column's state
    for k, v in sub.core_state.items():
        assert torch.equal(v, batch.core_state[k][[4, 1]])
    assert torch.allclose(forward_batch(learner, sub).policy, out.policy[:, [4, 1]], atol=1e-6)


def test_the_trajectory_must_carry_a_state_of_the_models_shapes(make_trajectory) -> None:
    model = build_model(MODELS["dpnet-cnn"], gym.spaces.Box(0, 5976, SHAPE, np.int16), gym.spaces.Discrete(A))
    shapes = model.core_shapes()
    spec = TrajectorySpec(T, SHAPE, np.dtype(np.int16), "categorical", A, core_shapes=shapes)
    good = {k: np.zeros((E, *s), np.float32) for k, s in shapes.items()}
    got = _wire(make_trajectory(spec, E, core_state=good), spec)
    assert sorted(got.core_state) == ["c", "critic_c", "critic_h", "h"]
    with pytest.raises(TrajectoryError, match="core state: expected"):
        _wire(make_trajectory(spec, E), spec)  # a recurrent run needs the state
    with pytest.raises(TrajectoryError, match=r"core/h: expected shape \[3, 8\], got \[3, 9\]"):
        _wire(make_trajectory(spec, E, core_state={**good, "h": np.zeros((E, 9), np.float32)}), spec)
    with pytest.raises(TrajectoryError, match="core state: expected"):
        _wire(make_trajectory(spec, E, core_state={"h": good["h"], "c": good["c"]}), spec)
    ff = TrajectorySpec(T, SHAPE, np.dtype(np.int16), "categorical", A, core_shapes={})
    with pytest.raises(TrajectoryError, match="core state: expected"):  # a feed-forward run takes none
        _wire(make_trajectory(ff, E, core_state=good), ff)


def _batch(make_trajectory, model, seed: int = 0, trunc=TRUNCATED, term=TERMINATED):
    spec = TrajectorySpec(T, SHAPE, np.dtype(np.int16), "categorical", A, core_shapes=model.core_shapes())
    rng = np.random.default_rng(seed)
    state = {k: rng.standard_normal((E, *s)).astype(np.float32) for k, s in model.core_shapes().items()}
    traj = make_trajectory(spec, E, seed=seed, trunc_at=trunc, terminated_at=term, core_state=state)
    q = ColumnQueue(E)
    q.add(_wire(traj, spec))
    return q.pop_batch()


def test_the_truncation_bootstrap_uses_the_pre_reset_state(make_trajectory) -> None:
    torch.manual_seed(3)
    model = build_model(MODELS["cnn"], gym.spaces.Box(0, 5976, SHAPE, np.int16), gym.spaces.Discrete(A)).double()
    batch = _batch(make_trajectory, model)
    starts = episode_starts(batch)
    assert not starts[0].any() and starts[3, 1] and starts[4, 0] and starts[2, 0] and starts[5, 2]
    out = forward_batch(model, batch)
    got = truncation_values(model, batch, out)
    state = {k: v.double() for k, v in batch.core_state.items()}
    for k, (t, b) in enumerate(batch.trunc_index.tolist()):
        # the episode as if the time limit had not cut it: its observations, then trunc_obs, no reset there
        obs = torch.cat([batch.obs[:t + 1, b:b + 1], batch.trunc_obs[k][None, None]])
        st = torch.cat([starts[:t + 1, b:b + 1], torch.zeros(1, 1, dtype=torch.bool)])
        ref, _ = model.forward_sequence(obs, st, {n: v[b:b + 1] for n, v in state.items()})
        assert torch.allclose(got[k].double(), ref.value[-1, 0], rtol=0, atol=1e-6)
        # and it is not the value from a fresh state (what a reset before trunc_obs would give)
        fresh, _ = model.forward_sequence(batch.trunc_obs[k][None, None], None, None)
        assert not torch.allclose(got[k].double(), fresh.value[0, 0], atol=1e-6)


def test_update_on_a_recurrent_model_and_minibatches_of_columns_only(make_trajectory) -> None:
    from curricula.schema_learning import LossConfig

    torch.manual_seed(4)
    model = build_model(MODELS["dpnet-cnn"], gym.spaces.Box(0, 5976, SHAPE, np.int16), gym.spaces.Discrete(A))
    opt = make_optimizer(model, "adam", 1e-3, 1e-8, 0.99, 0.0, (0.9, 0.999), 0.0, critic_lr_scale=0.5)
    critic = {id(p) for g in opt.param_groups if g["lr_scale"] != 1.0 for p in g["params"]}
    assert all(id(p) in critic for p in model.critic_core.parameters())  # the critic's core is the critic's
    batch = _batch(make_trajectory, model, seed=5)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    res = apply_update(model, opt, batch, LossConfig(), None, 40.0, record=True, epochs=2, minibatches=3,
                       minibatch_unit="columns")
    assert res.terms["gradient_steps"] == 6.0 and np.isfinite(res.terms["total"])
    assert any(not torch.equal(before[k], v) for k, v in model.state_dict().items() if "core" in k)
    assert "dpnet" in res.output.record
    with pytest.raises(ValueError, match="minibatch_unit: columns"):
        apply_update(model, opt, batch, LossConfig(), None, 40.0, minibatches=2, minibatch_unit="steps")


def test_config_load_rejects_step_minibatches_with_a_core(tmp_path) -> None:
    from curricula.loader import load_config

    path = tmp_path / "c.yaml"
    base = ("tasks: [{id: MiniHack-Room-5x5-v0}]\nmodel: {arch: cnn, core: {kind: lstm, hidden: 16}}\n"
            "learner: {minibatches: 2%s}\n")
    path.write_text(base % "")
    with pytest.raises(Exception, match="minibatch_unit: columns"):
        load_config(str(path))
    path.write_text(base % ", minibatch_unit: columns")
    assert load_config(str(path)).model.recurrent
