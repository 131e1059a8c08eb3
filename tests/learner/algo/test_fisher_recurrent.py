"""The EWC Fisher of a recurrent policy: over stored windows re-run from their initial core state, equal to
a slow per-(window, step, action) reference, counted honestly, and wired into the continual module."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from learner.algo.continual import ContinualLearning
from learner.algo.fisher_seq import sequence_fisher
from learner.models import build_model
from learner.models.distributions import categorical_log_probs
from learner.transport.batching import ColumnQueue
from protocol.trajectory import TrajectorySpec

SHAPE = (3, 3)
TINY = {"arch": "cnn", "channels": [2], "kernel": 2, "hidden": [4], "embedding_dim": 2, "num_embeddings": 10,
        "core": {"kind": "lstm", "hidden": 3}}


def _windows(model, N: int, T: int, A: int | None, float_obs: int | None = None, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    if float_obs is None:
        obs = torch.randint(0, 10, (N, T, *SHAPE), generator=g, dtype=torch.int16)
    else:
        obs = torch.randn(N, T, float_obs, generator=g)
    starts = torch.zeros(N, T, dtype=torch.bool)
    starts[0, 2] = True  # an episode starts inside the first window
    dtype = next(model.parameters()).dtype
    state = {k: torch.randn(N, *s, generator=g).to(dtype) for k, s in model.core_shapes().items()}
    out = {"obs": obs, "starts": starts, "state": state}
    if A is not None:
        mask = torch.ones(N, A, dtype=torch.bool)
        mask[1, 0] = False  # an illegal action adds nothing
        out["action_mask"] = mask
    return out


def _reference_categorical(model, w):
    """Mean over every (window, step) of sum_a pi(a) (d log pi(a) / d theta)^2, one backward pass each."""
    params = dict(model.named_parameters())
    total = {k: torch.zeros_like(v) for k, v in params.items()}
    N, T = w["obs"].shape[:2]
    for i in range(N):
        out, _ = model.forward_sequence(w["obs"][i][:, None], w["starts"][i][:, None],
                                        {k: v[i:i + 1] for k, v in w["state"].items()})
        lp = categorical_log_probs(out.policy[:, 0], w["action_mask"][i])
        for t in range(T):
            for a in range(lp.shape[-1]):
                grads = torch.autograd.grad(lp[t, a], list(params.values()), retain_graph=True, allow_unused=True)
                for (k, _), gr in zip(params.items(), grads):
                    if gr is not None:
                        total[k] += lp[t, a].exp().detach() * gr * gr
    return {k: v / (N * T) for k, v in total.items()}


def test_categorical_fisher_equals_the_slow_reference() -> None:
    torch.manual_seed(0)
    model = build_model(TINY, gym.spaces.Box(0, 9, SHAPE, np.int16), gym.spaces.Discrete(3)).double()
    w = _windows(model, N=3, T=4, A=3)
    params = {k: v.detach() for k, v in model.named_parameters()}
    fisher, count = sequence_fisher(model, params, w, policy="categorical", estimator="expected")
    assert count == 12  # every step of every window is one state
    ref = _reference_categorical(model, w)
    for k in ref:
        assert torch.allclose(fisher[k], ref[k], rtol=1e-9, atol=1e-14), k
    assert float(fisher["actor_core.weight_hh"].abs().sum()) > 0  # gradients flow through the core's recurrence
    assert float(fisher["value_head.weight"].abs().sum()) == 0  # the value head is not the policy's
    normed, _ = sequence_fisher(model, params, w, normalise="max")
    assert max(float(v.max()) for v in normed.values()) == 1.0


def test_sampled_and_gaussian_fishers() -> None:
    torch.manual_seed(1)
    model = build_model(TINY, gym.spaces.Box(0, 9, SHAPE, np.int16), gym.spaces.Discrete(3)).double()
    w = _windows(model, N=2, T=3, A=3)
    params = {k: v.detach() for k, v in model.named_parameters()}
    sampled, count = sequence_fisher(model, params, w, estimator="sampled", generator=torch.Generator().manual_seed(0))
    assert count == 6 and all(torch.isfinite(v).all() and (v >= 0).all() for v in sampled.values())
    # Gaussian head (float32 MLP): the closed form against a per-step reference
    g = build_model({"arch": "mlp", "hidden": [5], "core": {"kind": "lstm", "hidden": 3}},
                    gym.spaces.Box(-np.inf, np.inf, (4,), np.float32), gym.spaces.Box(-1, 1, (2,), np.float32))
    wg = _windows(g, N=2, T=3, A=None, float_obs=4, seed=2)
    gp = dict(g.named_parameters())
    fisher, count = sequence_fisher(g, {k: v.detach() for k, v in gp.items()}, wg, policy="gaussian")
    ref = {k: torch.zeros_like(v) for k, v in gp.items()}
    for i in range(2):
        out, _ = g.forward_sequence(wg["obs"][i][:, None], wg["starts"][i][:, None],
                                    {k: v[i:i + 1] for k, v in wg["state"].items()})
        for t in range(3):
            for j in range(2):
                for value, weight in ((out.policy[t, 0, j], torch.exp(-2 * g.log_std[j]).detach()),
                                      (g.log_std[j], 2.0)):
                    grads = torch.autograd.grad(value, list(gp.values()), retain_graph=True, allow_unused=True)
                    for (k, _), gr in zip(gp.items(), grads):
                        if gr is not None:
                            ref[k] += weight * gr * gr
    assert count == 6
    for k in ref:
        assert torch.allclose(fisher[k], ref[k] / 6, rtol=1e-4, atol=1e-7), k


def test_continual_learning_keeps_windows_and_snapshots_a_recurrent_policy(make_trajectory) -> None:
    torch.manual_seed(2)
    model = build_model({**TINY, "num_embeddings": 100}, gym.spaces.Box(0, 99, SHAPE, np.int16),
                        gym.spaces.Discrete(3))
    T, E = 5, 4
    spec = TrajectorySpec(T, SHAPE, np.dtype(np.int16), "categorical", 3, core_shapes=model.core_shapes())
    cl = ContinualLearning(lam=1.0, fisher_samples=10, seed=0)
    for seed in range(3):
        state = {k: np.full((E, *s), 0.1 * seed, np.float32) for k, s in model.core_shapes().items()}
        q = ColumnQueue(E)
        q.add(make_trajectory(spec, E, seed=seed, task="a", terminated_at=[(1, 0)], core_state=state))
        cl.observe(q.pop_batch())
    wins = cl.buffer.windows["a"]
    assert len(wins) == 3 * 4  # ceil(64 / T) windows per batch, at most E of them
    assert all(w["obs"].shape == (T, *SHAPE) and w["starts"].shape == (T,) and not w["starts"][0] for w in wins)
    assert sum(bool(w["starts"][2]) for w in wins) == 3  # column 0's episode end at t = 1, once per batch
    assert sorted(wins[-1]["state"]) == ["c", "h"] and float(wins[-1]["state"]["h"][0]) == np.float32(0.2)
    assert not cl.buffer.obs  # no single states kept for a recurrent model
    assert cl.snapshot(model, ("a",), "a", 100, torch.device("cpu"))
    taken = cl.snapshots_taken[-1]
    assert taken["windows"] == 2 and taken["states"] == 10  # 10 // T windows, every step counted
    assert float(cl.penalty(model).detach()) == 0.0
    with torch.no_grad():
        model.actor_core.weight_hh.add_(0.1)
    assert float(cl.penalty(model).detach()) > 0.0
