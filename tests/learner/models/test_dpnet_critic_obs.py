"""DPNet-MLP's asymmetric critic (``model.actor_obs`` / ``critic_obs``): the policy never sees the
privileged values, each trunk computes exactly a DPNet-MLP on its own columns, the keys survive growth
and checkpoints, and without them the model is the one it always was."""
from __future__ import annotations

import io

import gymnasium as gym
import numpy as np
import pytest
import torch

from learner.models import ModelConfigError, build_model, parse_model_config
from learner.models.edd import RECORD_KEY
from learner.models.dpnet_model import CRITIC_RECORD_KEY
from learner.models.growth import grow_dpnet, growth_deviation_bound, is_branch_key
from learner.models.info import describe

ACTOR_DIM, OBS_DIM = 921, 936  # the quadruped's Appendix-B observation, then 15 privileged values
OBS = gym.spaces.Box(-1, 1, (OBS_DIM,), np.float32)
ACTS = gym.spaces.Box(-1, 1, (12,), np.float32)
ENCODERS = [{"name": "scandots", "start": 0, "size": 792, "hidden": [8, 4]},  # locomotion-paper-mlp's slices
            {"name": "past_joints", "start": 801, "size": 96, "hidden": [8], "out": 4}]
BLOCK = {"arch": "dpnet-mlp", "encoders": ENCODERS, "hidden": [16, 12, 8], "span": 2, "gate_hidden": 8,
         "activation": "elu", "policy_head_gain": 1.0, "value_head_gain": 1.0,
         "actor_obs": [[0, ACTOR_DIM]], "critic_obs": [[0, OBS_DIM]]}
SMALL = gym.spaces.Box(-1, 1, (12,), np.float32)  # multi-range selections on a short vector
SMALL_BLOCK = {"arch": "dpnet-mlp", "hidden": [10, 8], "span": 2, "gate_hidden": 6, "policy_head_gain": 1.0,
               "value_head_gain": 1.0, "actor_obs": [[6, 9], [0, 4]], "critic_obs": [[2, 12]]}


def _model(block=BLOCK, obs=OBS, seed: int = 0):
    torch.manual_seed(seed)
    return build_model(block, obs, ACTS)


def test_the_policy_ignores_the_privileged_values_and_the_value_reads_them() -> None:
    model = _model()
    x = torch.randn(6, OBS_DIM)
    moved = x.clone()
    moved[:, ACTOR_DIM:] += 3.0
    with torch.no_grad():
        a, b = model(x), model(moved)
        assert torch.equal(a.policy, b.policy) and not torch.allclose(a.value, b.value)
        seen = x.clone()
        seen[:, 792:801] += 3.0  # commands and IMU: passed through to F_0 of both trunks
        c = model(seen)
    assert not torch.allclose(c.policy, a.policy) and not torch.allclose(c.value, a.value)
    assert model.actor_trunk.stack.shapes[0] == (4 + 4 + 9 + 24,)  # codes + pass-through of [0, 921)
    assert model.critic_trunk.stack.shapes[0] == (4 + 4 + 9 + 24 + 15,)
    assert model.critic_select is None  # [0, 936) is the whole observation: nothing to select


@pytest.mark.parametrize("block, obs", [(BLOCK, OBS), (SMALL_BLOCK, SMALL)], ids=["locomotion", "ranges"])
def test_each_trunk_is_a_dpnet_mlp_on_its_own_columns(block, obs) -> None:
    model = _model(block, obs)
    x = torch.randn(5, obs.shape[0])
    for role, head, key in (("actor", "policy", "actor_obs"), ("critic", "value", "critic_obs")):
        cols = [i for a, b in block[key] for i in range(a, b)]
        ref = build_model({**block, "actor_obs": None, "critic_obs": None},
                          gym.spaces.Box(-1, 1, (len(cols),), np.float32), ACTS)
        prefix = (f"{role}_trunk.", "policy_head." if role == "actor" else "value_head.")
        ref.load_state_dict({**ref.state_dict(),
                             **{k: v for k, v in model.state_dict().items() if k.startswith(prefix)}})
        with torch.no_grad():
            want, got = ref(x[:, cols].contiguous(), record=True), model(x, record=True)
        assert torch.equal(getattr(got, head), getattr(want, head)), role
        rec = RECORD_KEY if role == "actor" else CRITIC_RECORD_KEY  # the EDD records keep coming
        assert len(got.record[rec]) == len(block["hidden"])
        for mine_rec, ref_rec in zip(got.record[rec], want.record[rec]):
            assert torch.equal(mine_rec.backbone.abs_mean, ref_rec.backbone.abs_mean)
            assert torch.equal(mine_rec.self_dilation.gate, ref_rec.self_dilation.gate)


def test_without_the_keys_the_model_is_unchanged() -> None:
    plain_obs = {k: v for k, v in SMALL_BLOCK.items() if k not in ("actor_obs", "critic_obs")}
    base, nulls = _model(plain_obs, SMALL), _model({**plain_obs, "actor_obs": None, "critic_obs": None}, SMALL)
    whole = _model({**plain_obs, "actor_obs": 12, "critic_obs": [[0, 12]]}, SMALL)  # all of it, in order
    x = torch.randn(4, 12)
    for other in (nulls, whole):
        assert list(other.state_dict()) == list(base.state_dict())
        assert [n for n, _ in other.named_parameters()] == [n for n, _ in base.named_parameters()]
        assert all(torch.equal(v, other.state_dict()[k]) for k, v in base.state_dict().items())
        assert other.actor_select is None and other.critic_select is None
        with torch.no_grad():
            assert torch.equal(other(x).policy, base(x).policy) and torch.equal(other(x).value, base(x).value)
    assert not any("select" in k for k in _model().state_dict())  # selections stay out of checkpoints


@pytest.mark.parametrize("keys, match", [
    ({"actor_obs": 5, "shared_trunk": True}, "model.shared_trunk: actor_obs / critic_obs need shared_trunk: false"),
    ({"critic_obs": [[0, 3], [2, 5]]}, "model.critic_obs: expected N or a list of non-overlapping"),
    ({"actor_obs": [0, 3]}, "model.actor_obs: expected N"),
    ({"actor_obs": 2.5}, "model.actor_obs: expected N"),
    ({"actor_obs": [[4, 4]]}, "model.actor_obs: expected N"),
    ({"encoders": [{"name": "e", "start": 2, "size": 4, "hidden": [3]}], "actor_obs": 5},
     r"model.encoders\[0\]: slice \[2, 6\) of 'e' does not fit the 5 values model.actor_obs selects"),
])
def test_config_errors_name_the_key(keys, match) -> None:
    with pytest.raises(ModelConfigError, match=match):
        parse_model_config({**SMALL_BLOCK, **keys})


def test_errors_that_need_the_observation_size() -> None:
    with pytest.raises(ModelConfigError, match=r"model.critic_obs: .*within the 936 observation values"):
        build_model({**BLOCK, "critic_obs": [[0, 940]]}, OBS, ACTS)
    short = {**BLOCK, "encoders": [*ENCODERS, {"name": "late", "start": 921, "size": 15, "hidden": [4]}]}
    with pytest.raises(ModelConfigError, match=r"model.encoders\[2\]: slice \[921, 936\) .* 921 values model.actor_obs"):
        parse_model_config(short)  # fits the critic's 936 values, not the policy's 921
    with pytest.raises(ModelConfigError, match=r"model.encoders\[2\]: .* fit the observation vector of size 936"):
        build_model({**short, "encoders": [*ENCODERS, {"name": "late", "start": 930, "size": 8, "hidden": [4]}],
                     "actor_obs": None, "critic_obs": None}, OBS, ACTS)  # a trunk without a selection: the observation's size


def test_growth_keeps_the_selection_copies_weights_and_stays_within_the_bound() -> None:
    plain = _model({**BLOCK, "span": 0, "backbone_gating": False})
    with torch.no_grad():  # stand-in for trained weights
        for p in plain.parameters():
            p.add_(0.05 * torch.randn_like(p))
    grown = grow_dpnet(plain, {"span": 2, "gating": "light", "backbone_gating": True})
    assert grown.config["actor_obs"] == BLOCK["actor_obs"] and grown.config["critic_obs"] == BLOCK["critic_obs"]
    assert grown.actor_trunk.stack.shapes == plain.actor_trunk.stack.shapes
    assert grown.critic_trunk.stack.shapes == plain.critic_trunk.stack.shapes
    src, dst = plain.state_dict(), grown.state_dict()
    assert all(torch.equal(dst[k], v) for k, v in src.items())
    assert all(is_branch_key(k) for k in dst if k not in src)
    x = torch.randn(64, OBS_DIM)
    moved = x.clone()
    moved[:, ACTOR_DIM:] += 3.0
    bound = growth_deviation_bound(grown)
    with torch.no_grad():
        a, b = plain(x), grown(x)
        assert torch.equal(grown(moved).policy, b.policy)
    for name in ("policy", "value"):
        ya, yb = getattr(a, name), getattr(b, name)
        assert (ya - yb).abs().max() / ya.abs().max() <= bound, name
    with pytest.raises(ModelConfigError, match="grow.critic_obs: growth keeps what each trunk reads"):
        grow_dpnet(plain, {"span": 2, "critic_obs": [[15, 936]]})


def test_a_checkpoint_round_trip_and_a_recurrent_core() -> None:
    model = _model(SMALL_BLOCK, SMALL)
    buf = io.BytesIO()
    torch.save(model.state_dict(), buf)
    again = _model(SMALL_BLOCK, SMALL, seed=5)
    again.load_state_dict(torch.load(io.BytesIO(buf.getvalue())))
    x = torch.randn(3, 12)
    with torch.no_grad():
        assert torch.equal(again(x).policy, model(x).policy) and torch.equal(again(x).value, model(x).value)
    lstm = _model({**SMALL_BLOCK, "core": {"kind": "lstm", "hidden": 6}}, SMALL)
    seq = torch.randn(4, 2, 12)
    moved = seq.clone()
    moved[..., 4:6] += 3.0  # read by the critic only
    with torch.no_grad():
        a, b = lstm.forward_sequence(seq)[0], lstm.forward_sequence(moved)[0]
    assert torch.equal(a.policy, b.policy) and not torch.allclose(a.value, b.value)


def test_model_info_says_what_each_trunk_reads() -> None:
    text = describe({**SMALL_BLOCK, "critic_obs": None}, SMALL, ACTS)
    assert "inputs: actor trunk reads [6, 9) + [0, 4) (7 values); critic trunk reads all 12 values" in text
    assert "critic trunk: F_0 [12] (it reads other inputs)" in text
    shared = {k: v for k, v in SMALL_BLOCK.items() if k not in ("actor_obs", "critic_obs")}
    assert "inputs: one shared trunk reads all 12 values" in describe({**shared, "shared_trunk": True}, SMALL, ACTS)
