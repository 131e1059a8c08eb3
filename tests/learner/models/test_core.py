"""The recurrent core (``model.core``): config, shapes, resets, EDD records, growth, model-info."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from learner.models import ModelConfigError, build_model, parse_model_config
from learner.models.core import NO_CORE, CoreConfig, step_once
from learner.models.edd import effective_decision_depth

GLYPHS = gym.spaces.Box(0, 5976, (5, 5), np.int16)
FLOAT = gym.spaces.Box(-np.inf, np.inf, (6,), np.float32)
LSTM = {"kind": "lstm", "hidden": 8}
CNN = {"arch": "cnn", "channels": [4], "hidden": [16], "embedding_dim": 4}
DPCNN = {"arch": "dpnet-cnn", "channels": [4, 4], "hidden": [16], "embedding_dim": 4}


def _glyphs(T: int, B: int, seed: int = 0) -> torch.Tensor:
    return torch.randint(0, 50, (T, B, 5, 5), generator=torch.Generator().manual_seed(seed), dtype=torch.int16)


@pytest.mark.parametrize("block,space,shapes", [
    ({**CNN, "core": LSTM}, GLYPHS, ["c", "h"]),
    ({**CNN, "shared_trunk": False, "core": LSTM}, GLYPHS, ["c", "critic_c", "critic_h", "h"]),
    ({**DPCNN, "core": LSTM}, GLYPHS, ["c", "critic_c", "critic_h", "h"]),
    ({**DPCNN, "shared_trunk": True, "core": LSTM}, GLYPHS, ["c", "h"]),
    ({"arch": "mlp", "hidden": [16], "core": LSTM}, FLOAT, ["c", "critic_c", "critic_h", "h"]),
    ({"arch": "mlp", "hidden": [16], "actor_obs": 4, "core": LSTM}, FLOAT, ["c", "critic_c", "critic_h", "h"]),
    ({"arch": "dpnet-mlp", "hidden": [16, 16], "core": LSTM, "normalize_obs": True}, FLOAT,
     ["c", "critic_c", "critic_h", "h"]),
])
def test_every_arch_takes_a_core_one_per_trunk(block, space, shapes) -> None:
    model = build_model(block, space, gym.spaces.Discrete(3))
    assert model.recurrent and sorted(model.core_shapes()) == shapes
    assert all(s == (8,) for s in model.core_shapes().values())
    T, B = 4, 3
    obs = _glyphs(T, B) if space is GLYPHS else torch.randn(T, B, 6)
    out, final = model.forward_sequence(obs, torch.zeros(T, B, dtype=torch.bool), model.initial_state(B))
    assert out.policy.shape == (T, B, 3) and out.value.shape == (T, B)
    assert sorted(final) == shapes and all(v.shape == (B, 8) for v in final.values())
    assert sorted(out.core) == shapes and all(v.shape == (T, B, 8) for v in out.core.values())
    for k in final:  # the final state is the last post-step state
        assert torch.equal(final[k], out.core[k][-1])
    with pytest.raises(TypeError, match="forward_sequence"):
        model(obs[0])


def test_no_core_is_the_model_of_today() -> None:
    """``core: {kind: none}`` (or no key) builds the same network: no state, same parameters, and
    ``forward_sequence`` is the flat forward reshaped."""
    torch.manual_seed(0)
    a = build_model(CNN, GLYPHS, gym.spaces.Discrete(3))
    torch.manual_seed(0)
    b = build_model({**CNN, "core": {"kind": "none"}}, GLYPHS, gym.spaces.Discrete(3))
    assert not a.recurrent and a.core_shapes() == {} and a.initial_state(2) == {}
    assert list(a.state_dict()) == list(b.state_dict())
    assert not any("core" in k for k in a.state_dict())
    obs = _glyphs(3, 2)
    out, state = a.forward_sequence(obs)
    flat = a(obs.reshape(6, 5, 5))
    assert state == {} and torch.equal(out.policy, flat.policy.reshape(3, 2, 3))
    assert torch.equal(out.value, flat.value.reshape(3, 2))
    assert parse_model_config(CNN).core == NO_CORE and not parse_model_config(CNN).recurrent


def test_core_config_is_checked_at_load() -> None:
    cfg = parse_model_config({**DPCNN, "core": {"kind": "lstm", "hidden": 32}})
    assert cfg.core == CoreConfig("lstm", 32) and cfg.recurrent
    assert parse_model_config({"arch": "mlp", "core": {"kind": "lstm"}}).core.hidden == 256
    for bad, text in [({"kind": "gru"}, "model.core.kind"), ({"kind": "lstm", "hidden": 0}, "model.core.hidden"),
                      ({"kind": "lstm", "hiden": 4}, "did you mean 'hidden'"), ({"kind": "none", "hidden": 4},
                                                                                 "model.core.hidden"),
                      (3, "model.core")]:
        with pytest.raises(ModelConfigError, match=text):
            parse_model_config({"arch": "cnn", "core": bad})


def test_a_reset_inside_the_sequence_cuts_the_state() -> None:
    torch.manual_seed(1)
    model = build_model({**CNN, "core": LSTM}, GLYPHS, gym.spaces.Discrete(3)).double()
    T, B, k = 6, 2, 3
    obs = _glyphs(T, B, seed=2)
    state = {n: torch.randn(B, 8, dtype=torch.float64) for n in model.core_shapes()}
    starts = torch.zeros(T, B, dtype=torch.bool)
    starts[k, 0] = True  # column 0: a new episode starts with obs[k]
    cut, _ = model.forward_sequence(obs, starts, state)
    uncut, _ = model.forward_sequence(obs, torch.zeros(T, B, dtype=torch.bool), state)
    fresh, _ = model.forward_sequence(obs[k:, :1], None, None)  # from the zero state
    assert torch.allclose(cut.policy[k:, 0], fresh.policy[:, 0], rtol=0, atol=1e-12)
    assert torch.allclose(cut.value[k:, 0], fresh.value[:, 0], rtol=0, atol=1e-12)
    assert not torch.allclose(cut.policy[k:, 0], uncut.policy[k:, 0], atol=1e-6)
    assert torch.equal(cut.policy[:k], uncut.policy[:k])  # before the reset nothing differs
    assert torch.equal(cut.policy[:, 1], uncut.policy[:, 1])  # nor in the other column
    # the state carries information: a different initial state changes the first outputs
    other, _ = model.forward_sequence(obs, starts, None)
    assert not torch.allclose(other.policy[0], cut.policy[0], atol=1e-6)


def test_step_by_step_equals_the_sequence() -> None:
    torch.manual_seed(2)
    model = build_model({**DPCNN, "core": LSTM}, GLYPHS, gym.spaces.Discrete(3)).double()
    obs = _glyphs(5, 3, seed=3)
    seq, final = model.forward_sequence(obs)
    state = None
    for t in range(5):
        out, state = step_once(model, obs[t], state)
        assert torch.allclose(out.policy, seq.policy[t], rtol=0, atol=1e-12)
    assert all(torch.allclose(state[k], final[k], rtol=0, atol=1e-12) for k in final)


def test_edd_records_and_the_gaussian_head_work_with_a_core() -> None:
    model = build_model({**DPCNN, "span": 2, "core": LSTM}, GLYPHS, gym.spaces.Discrete(3))
    out, _ = model.forward_sequence(_glyphs(4, 2), None, None, record=True)
    assert effective_decision_depth(out.record).shape == (8,)  # T * B samples, time-major
    assert effective_decision_depth(out.record, "dpnet_critic").shape == (8,)
    g = build_model({"arch": "mlp", "hidden": [16], "core": LSTM, "mean_limit": 1.0}, FLOAT,
                    gym.spaces.Box(-1, 1, (2,), np.float32))
    out, _ = g.forward_sequence(torch.randn(4, 2, 6))
    assert out.policy.shape == (4, 2, 2) and out.policy.abs().max() <= 1.0 and out.log_std.shape == (2,)


def test_growth_keeps_the_core() -> None:
    from learner.models.growth import grow_dpnet

    plain = build_model({**DPCNN, "span": 0, "backbone_gating": False, "core": LSTM}, GLYPHS,
                        gym.spaces.Discrete(3))
    grown = grow_dpnet(plain, {"span": 2, "backbone_gating": True})
    assert grown.recurrent and grown.core_shapes() == plain.core_shapes()
    for k, v in plain.state_dict().items():
        if "core" in k:
            assert torch.equal(grown.state_dict()[k], v)


def test_model_info_shows_the_core(tmp_path) -> None:
    from learner.models.info import model_info_main

    path = tmp_path / "m.yaml"
    path.write_text("model: {arch: cnn, channels: [4], hidden: [16], core: {kind: lstm, hidden: 8}}\n"
                    "example_spaces: {observation: {shape: [5, 5], dtype: int16}, action: {discrete: 3}}\n")
    text = model_info_main([str(path)])
    assert "core: lstm 16->8, one, shared by both heads: parameters actor 832" in text
    assert "h [8], c [8]" in text
    path.write_text("model: {arch: dpnet-cnn, channels: [4], hidden: [16], core: {kind: lstm, hidden: 8}}\n"
                    "example_spaces: {observation: {shape: [5, 5], dtype: int16}, action: {discrete: 3}}\n")
    text = model_info_main([str(path)])
    assert "one per trunk (actor, critic): parameters actor 832, critic 832" in text
    assert "heads: policy 8->3, value 8->1" in text
