"""ActorPolicy.act, the actor's per-step inference, against the straightforward path it replaced: on the same
seed and observations it returns bitwise the same actions, log-probabilities and action outputs (and the
logits it acted on are the model's), for a categorical head with and without a mask, a recurrent core, a
Gaussian head, greedy and per-environment greedy choices."""
from __future__ import annotations

from typing import Any, Optional, Union

import numpy as np
import pytest
import torch

from actors.policy import ActorPolicy, _greedy_mask
from learner.models.core import step_once
from learner.models.distributions import categorical_log_probs, gaussian_log_prob, gaussian_sample

E, STEPS = 16, 12
GLYPHS = {"obs": {"shape": [9, 9], "dtype": "int16", "low": 0, "high": 5976},
          "action": {"type": "discrete", "n": 11}}
VECTOR = {"obs": {"shape": [10], "dtype": "float32", "low": -1e9, "high": 1e9},
          "action": {"type": "continuous", "low": [-1.0] * 3, "high": [1.0] * 3}}
CASES = {
    "cnn-213k-masked": ({"arch": "cnn"}, GLYPHS, np.array([True] * 8 + [False] * 3)),
    "cnn-unmasked": ({"arch": "cnn", "channels": [8], "hidden": [16]}, GLYPHS, None),
    "cnn-lstm-masked": ({"arch": "cnn", "channels": [4], "hidden": [16], "embedding_dim": 4,
                         "core": {"kind": "lstm", "hidden": 8}}, GLYPHS, np.array([True, False] * 5 + [True])),
    "dpnet-cnn": ({"arch": "dpnet-cnn", "channels": [4, 4], "hidden": [16], "embedding_dim": 4, "span": 2},
                  GLYPHS, np.array([True] * 11)),
    "mlp-gaussian": ({"arch": "mlp", "hidden": [16, 16]}, VECTOR, None),
}


def reference_act(policy: ActorPolicy, obs: np.ndarray, greedy: Union[bool, np.ndarray] = False
                  ) -> tuple[np.ndarray, np.ndarray, Optional[np.ndarray]]:
    """ActorPolicy.act as it was before issue 16's inference work: kept here as the reference."""
    with torch.inference_mode():
        model = policy.model
        if model.recurrent and (policy.state is None or next(iter(policy.state.values())).shape[0] != obs.shape[0]):
            policy.begin(obs.shape[0])
        out, policy.state = step_once(model, torch.from_numpy(obs), policy.state)
        if model.head == "categorical":
            log_probs = categorical_log_probs(out.policy, policy.mask)
            probs = log_probs.exp()
            mask = _greedy_mask(greedy, obs.shape[0])
            if mask is True:
                a = log_probs.argmax(-1)
            else:
                a = torch.multinomial(probs, 1, generator=policy.generator).squeeze(-1)
                if isinstance(mask, torch.Tensor):
                    a = torch.where(mask, log_probs.argmax(-1), a)
            logp = log_probs.gather(-1, a.unsqueeze(-1)).squeeze(-1)
            return a.numpy().astype(np.int64), logp.numpy().astype(np.float32), probs.numpy()
        mask = _greedy_mask(greedy, obs.shape[0])
        a = out.policy if mask is True else gaussian_sample(out.policy, out.log_std, generator=policy.generator)
        if isinstance(mask, torch.Tensor):
            a = torch.where(mask.unsqueeze(-1), out.policy, a)
        logp = gaussian_log_prob(out.policy, out.log_std, a)
        return a.numpy().astype(np.float32), logp.numpy().astype(np.float32), out.policy.numpy()


def _pair(case: str, seed: int = 7) -> tuple[ActorPolicy, ActorPolicy]:
    """Two policies with the same weights, mask and sampling seed."""
    cfg, spaces, mask = CASES[case]
    torch.manual_seed(0)
    fast, ref = ActorPolicy(cfg, spaces, seed), ActorPolicy(cfg, spaces, seed)
    ref.model.load_state_dict(fast.model.state_dict())
    for p in (fast, ref):
        p.set_mask(mask)
        p.version = 0
    return fast, ref


def _observations(spaces: dict[str, Any], rng: np.random.Generator) -> np.ndarray:
    shape = (STEPS, E, *spaces["obs"]["shape"])
    if spaces["obs"]["dtype"] == "int16":
        return rng.integers(0, 5976, shape).astype(np.int16)
    return rng.standard_normal(shape).astype(np.float32)


def _same(got: tuple, want: tuple) -> None:
    for g, w in zip(got, want):
        assert g.dtype == w.dtype and g.shape == w.shape
        assert np.array_equal(g, w), (g, w)  # bitwise: same values, no tolerance


@pytest.mark.parametrize("case", sorted(CASES))
def test_act_matches_the_reference_path_bitwise(case: str) -> None:
    """A sampled unroll's worth of steps (the generator advancing), then greedy, then a per-environment greedy
    mask, then sampled again: every output equal, in dtype, shape and every bit; a recurrent state likewise."""
    fast, ref = _pair(case)
    obs = _observations(CASES[case][1], np.random.default_rng(3))
    mixed = np.arange(E) % 3 == 0
    for t in range(STEPS):
        greedy: Union[bool, np.ndarray] = True if t == 5 else mixed if t in (6, 7) else False
        _same(fast.act(obs[t], greedy=greedy), reference_act(ref, obs[t], greedy=greedy))
        ended = np.arange(E) == t % E  # one episode ends per step: a recurrent core is reset there
        fast.episodes_ended(ended)
        ref.episodes_ended(ended)
        if fast.state is not None:
            assert all(torch.equal(fast.state[k], ref.state[k]) for k in ref.state)
    assert torch.equal(fast.generator.get_state(), ref.generator.get_state())
    if fast.model.head == "categorical":  # legal actions only
        legal = np.flatnonzero(fast.mask.numpy()) if fast.mask is not None else np.arange(fast.model.num_actions)
        assert np.isin(fast.act(obs[0])[0], legal).all()


def test_the_logits_acted_on_are_the_models() -> None:
    """The probabilities act returns are the masked softmax of the model's own logits on those observations."""
    fast, _ = _pair("cnn-213k-masked")
    obs = _observations(GLYPHS, np.random.default_rng(5))[0]
    _a, logp, probs = fast.act(obs)
    with torch.inference_mode():
        logits = fast.model(torch.from_numpy(obs)).policy
    want = categorical_log_probs(logits, fast.mask)
    assert torch.equal(torch.from_numpy(probs), want.exp())
    assert torch.equal(torch.from_numpy(logp), want.gather(-1, torch.from_numpy(_a).unsqueeze(-1)).squeeze(-1))
    assert np.all(probs[:, 8:] == 0)


def test_outputs_are_fresh_each_step() -> None:
    """The arrays act returns are views of that call's tensors: a later call does not change them."""
    fast, _ = _pair("cnn-unmasked")
    obs = _observations(GLYPHS, np.random.default_rng(6))
    kept = fast.act(obs[0])
    again = tuple(x.copy() for x in kept)
    for t in range(1, STEPS):
        fast.act(obs[t])
    _same(kept, again)


def test_a_mask_of_the_wrong_size_is_refused() -> None:
    fast, _ = _pair("cnn-unmasked")
    with pytest.raises(ValueError, match="expected 11 legal-action flags"):
        fast.set_mask(np.ones(8, bool))


def test_the_sampler_is_torch_multinomial_bitwise() -> None:
    """_multinomial1 draws what torch.multinomial(probs, 1) draws from the same generator state, and leaves the
    generator in the same state: masked rows, peaked and flat rows, float32 and float64."""
    from actors.policy import _multinomial1

    g1, g2 = torch.Generator().manual_seed(11), torch.Generator().manual_seed(11)
    src = torch.Generator().manual_seed(0)
    for i in range(3000):
        n = 1 + i % 13
        logits = torch.randn(16, n, generator=src, dtype=torch.float64 if i % 7 == 0 else torch.float32) * (1 + i % 6)
        if i % 3 == 0:
            logits[:, : n // 2] = torch.finfo(logits.dtype).min
        probs = torch.log_softmax(logits, -1).exp()
        assert torch.equal(_multinomial1(probs, g1), torch.multinomial(probs, 1, generator=g2)), i
    assert torch.equal(g1.get_state(), g2.get_state())
