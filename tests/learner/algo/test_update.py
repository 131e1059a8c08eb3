"""The learner update: V-trace inputs built from a batch (clipping, termination, truncation bootstrap)."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from learner.transport.batching import Batch
from learner.models.distributions import categorical_entropy, categorical_log_prob
from learner.algo.losses import LossConfig, impala_loss
from learner.models import build_model
from learner.algo.update import apply_update, compute_loss, make_optimizer
from learner.algo.vtrace import VTraceReturns, vtrace_from_importance_weights


def _model():
    torch.manual_seed(0)
    return build_model({"arch": "mlp", "hidden": [8]}, gym.spaces.Box(-1, 1, (3,), np.float32), gym.spaces.Discrete(4))


def _batch(T=3, B=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(T + 1, B, 3, generator=g)
    term = torch.zeros(T, B, dtype=torch.bool)
    trunc = torch.zeros(T, B, dtype=torch.bool)
    term[2, 1] = True
    trunc[1, 0] = True
    mask = torch.tensor([[True, True, False, True], [True, False, True, True]])
    actions = torch.tensor([[0, 2], [3, 0], [1, 3]])
    return Batch(obs=obs, actions=actions, behaviour_logp=torch.log(torch.full((T, B), 1 / 3)),
                 rewards=torch.tensor([[0.5, -3.0], [2.0, 0.1], [0.0, 1.0]]), terminated=term, truncated=trunc,
                 trunc_obs=torch.randn(1, 3, generator=g), trunc_index=torch.tensor([[1, 0]]), mask=mask,
                 tasks=["a", "b"], versions=torch.zeros(B, dtype=torch.int64))


def _by_hand_inputs(model, b: Batch, terminated: list, truncated: list) -> tuple[torch.Tensor, ...]:
    """``(values [T+1, B], logits [T, B, 4], rewards, discounts)`` for discount 0.9 and reward clip 1: a zero
    discount at each terminated (t, b); at the k-th truncated one, also ``+ 0.9 V(trunc_obs[k])`` on the reward."""
    T1, B = b.obs.shape[:2]
    out = model(b.obs.reshape(-1, 3))
    values, logits = out.value.reshape(T1, B), out.policy.reshape(T1, B, 4)[:-1]
    rewards = b.rewards.clamp(-1, 1).clone()
    discounts = torch.full((T1 - 1, B), 0.9)
    for t, col in terminated:
        discounts[t, col] = 0.0
    with torch.no_grad():
        v_final = model(b.trunc_obs).value
    for k, (t, col) in enumerate(truncated):  # bootstrap from the final observation
        rewards[t, col] = rewards[t, col] + 0.9 * v_final[k]
        discounts[t, col] = 0.0
    return values, logits, rewards, discounts


def test_loss_folds_clipping_termination_and_truncation_bootstrap() -> None:
    model, b, cfg = _model(), _batch(), LossConfig(discount=0.9)
    terms, _ = compute_loss(model, b, cfg, reward_clip=1.0)
    # expected inputs, by hand: step (2, 1) terminated, (1, 0) truncated (reward clip(2.0) = 1.0, then the bootstrap)
    values, logits, rewards, discounts = _by_hand_inputs(model, b, terminated=[(2, 1)], truncated=[(1, 0)])
    mask = b.mask.unsqueeze(0)
    want = impala_loss(categorical_log_prob(logits, mask, b.actions), b.behaviour_logp,
                       categorical_entropy(logits, mask), values[:-1], values[-1], rewards, discounts, cfg)
    for name in ("total", "pg", "baseline", "entropy"):
        assert torch.allclose(getattr(terms, name), getattr(want, name), atol=1e-6), name
    # and the bootstrap matters: without it the baseline loss differs
    b2 = _batch()
    b2.truncated[:] = False
    b2.trunc_index = torch.zeros((0, 2), dtype=torch.int64)
    b2.trunc_obs = torch.zeros((0, 3))
    other, _ = compute_loss(model, b2, cfg, reward_clip=1.0)
    assert not torch.allclose(other.baseline, terms.baseline)


def test_masked_actions_get_no_probability_mass_after_updates() -> None:
    model, b = _model(), _batch()
    opt = make_optimizer(model, "adam", 1e-2, 1e-8, 0.99, 0.0, (0.9, 0.999), 0.0)
    before = [p.detach().clone() for p in model.parameters()]
    for _ in range(5):
        res = apply_update(model, opt, b, LossConfig(), 1.0, 40.0)
    assert res.grad_norm > 0
    assert any(not torch.equal(p, q) for p, q in zip(before, model.parameters()))
    from learner.models.distributions import categorical_probs

    probs = categorical_probs(model(b.obs[0]).policy, b.mask)
    assert torch.all(probs[~b.mask] == 0)
    assert torch.allclose(probs.sum(-1), torch.ones(2))


def test_gaussian_head_update_runs_and_moves_log_std() -> None:
    torch.manual_seed(0)
    model = build_model({"arch": "mlp", "hidden": [8]}, gym.spaces.Box(-1, 1, (3,), np.float32),
                        gym.spaces.Box(-1, 1, (2,), np.float32))
    b = _batch()
    b.actions = torch.randn(3, 2, 2)
    b.mask = None
    opt = make_optimizer(model, "sgd", 1e-2, 0.0, 0.0, 0.0, (0.9, 0.999), 0.0)
    before = model.log_std.detach().clone()
    res = apply_update(model, opt, b, LossConfig(), None, None)
    assert np.isfinite(res.terms["total"])
    assert not torch.equal(before, model.log_std)


def test_unknown_optimizer_is_rejected() -> None:
    with pytest.raises(ValueError, match="optimizer.name"):
        make_optimizer(_model(), "adagrad", 1e-3, 1e-8, 0.9, 0.0, (0.9, 0.999), 0.0)


def test_adaptive_kl_schedule_steps_and_bounds() -> None:
    from learner.algo.update import adapt_lr_to_kl

    w = torch.nn.Parameter(torch.zeros(2))
    opt = torch.optim.Adam([w], lr=1e-3)
    assert adapt_lr_to_kl(opt, kl=0.03, desired_kl=0.01) == pytest.approx(1e-3 / 1.5)  # > 2 x target
    assert adapt_lr_to_kl(opt, kl=0.015, desired_kl=0.01) == pytest.approx(1e-3 / 1.5)  # in the band
    assert adapt_lr_to_kl(opt, kl=0.004, desired_kl=0.01) == pytest.approx(1e-3)  # < target / 2
    assert adapt_lr_to_kl(opt, kl=float("nan"), desired_kl=0.01) == pytest.approx(1e-3)
    for _ in range(40):
        adapt_lr_to_kl(opt, kl=1.0, desired_kl=0.01)
    assert opt.param_groups[0]["lr"] == 1e-5
    for _ in range(40):
        adapt_lr_to_kl(opt, kl=0.0, desired_kl=0.01)
    assert opt.param_groups[0]["lr"] == 1e-2


def test_critic_lr_scale_makes_two_groups_that_schedules_keep_in_ratio() -> None:
    from learner.algo.update import adapt_lr_to_kl, is_critic_parameter, set_base_lr

    model = build_model({"arch": "mlp", "hidden": [8]}, gym.spaces.Box(-1, 1, (3,), np.float32),
                        gym.spaces.Box(-1, 1, (2,), np.float32))
    opt = make_optimizer(model, "adam", 1e-4, 1e-8, 0.99, 0.0, (0.9, 0.999), 0.0, critic_lr_scale=10.0)
    actor, critic = opt.param_groups
    names = {id(p): n for n, p in model.named_parameters()}
    assert all(is_critic_parameter(names[id(p)]) for p in critic["params"])
    assert not any(is_critic_parameter(names[id(p)]) for p in actor["params"])
    assert len(actor["params"]) + len(critic["params"]) == len(list(model.parameters()))
    assert (actor["lr"], critic["lr"]) == (1e-4, pytest.approx(1e-3))
    set_base_lr(opt, 2e-4)
    assert (actor["lr"], critic["lr"]) == (2e-4, pytest.approx(2e-3))
    adapt_lr_to_kl(opt, kl=1.0, desired_kl=0.01)
    assert critic["lr"] / actor["lr"] == pytest.approx(10.0)
    assert len(make_optimizer(model, "adam", 1e-4, 1e-8, 0.99, 0.0, (0.9, 0.999), 0.0).param_groups) == 1


def _wide_batch(T=3, B=5, seed=1):
    """A batch of B columns with truncations in columns 0 and 3 and a termination in column 2."""
    g = torch.Generator().manual_seed(seed)
    term = torch.zeros(T, B, dtype=torch.bool)
    trunc = torch.zeros(T, B, dtype=torch.bool)
    term[1, 2] = True
    trunc[0, 0] = trunc[2, 3] = True
    return Batch(obs=torch.randn(T + 1, B, 3, generator=g), actions=torch.randint(0, 4, (T, B), generator=g),
                 behaviour_logp=torch.log(torch.full((T, B), 0.25)), rewards=torch.randn(T, B, generator=g),
                 terminated=term, truncated=trunc, trunc_obs=torch.randn(2, 3, generator=g),
                 trunc_index=torch.tensor([[0, 0], [2, 3]]), mask=torch.ones(B, 4, dtype=torch.bool),
                 tasks=[f"t{i}" for i in range(B)], versions=torch.arange(B))


def test_batch_columns_selects_columns_and_reindexes_truncations() -> None:
    b = _wide_batch()
    sub = b.columns(torch.tensor([3, 1, 0]))
    for name in ("obs", "actions", "behaviour_logp", "rewards", "terminated", "truncated"):
        full = getattr(b, name)
        assert torch.equal(getattr(sub, name), torch.stack([full[:, 3], full[:, 1], full[:, 0]], dim=1)), name
    assert sub.tasks == ["t3", "t1", "t0"] and sub.versions.tolist() == [3, 1, 0]
    # column 3's truncation (row 1) is now at position 0, column 0's (row 0) at position 2
    pairs = {tuple(i.tolist()): o for i, o in zip(sub.trunc_index, sub.trunc_obs)}
    assert set(pairs) == {(2, 0), (0, 2)}
    assert torch.equal(pairs[(2, 0)], b.trunc_obs[1]) and torch.equal(pairs[(0, 2)], b.trunc_obs[0])
    none = b.columns(torch.tensor([1, 2]))
    assert none.trunc_index.shape == (0, 2) and none.trunc_obs.shape == (0, 3)


def _by_hand_columns(b: Batch, cols: list[int]) -> Batch:
    """Obviously-correct column selection for the reference below (loops, no index arithmetic)."""
    keep = [k for k in range(b.trunc_index.shape[0]) if int(b.trunc_index[k, 1]) in cols]
    t_idx = [[int(b.trunc_index[k, 0]), cols.index(int(b.trunc_index[k, 1]))] for k in keep]
    col = lambda x: torch.stack([x[:, c] for c in cols], dim=1)  # noqa: E731
    return Batch(obs=col(b.obs), actions=col(b.actions), behaviour_logp=col(b.behaviour_logp),
                 rewards=col(b.rewards), terminated=col(b.terminated), truncated=col(b.truncated),
                 trunc_obs=b.trunc_obs[keep] if keep else torch.zeros((0, 3)),
                 trunc_index=torch.tensor(t_idx, dtype=torch.int64).reshape(-1, 2),
                 mask=torch.stack([b.mask[c] for c in cols]), tasks=[b.tasks[c] for c in cols],
                 versions=torch.stack([b.versions[c] for c in cols]))


def test_epochs_and_minibatches_equal_that_many_steps_on_shuffled_column_subsets() -> None:
    b, cfg = _wide_batch(), LossConfig(discount=0.9, policy_loss="ppo-clip", normalize_advantages=True)
    model, ref = _model(), _model()
    opt = make_optimizer(model, "adam", 1e-2, 1e-8, 0.99, 0.0, (0.9, 0.999), 0.0)
    ref_opt = make_optimizer(ref, "adam", 1e-2, 1e-8, 0.99, 0.0, (0.9, 0.999), 0.0)
    seen: list[dict] = []
    res = apply_update(model, opt, b, cfg, 1.0, 40.0, epochs=3, minibatches=2, after_step=seen.append,
                       generator=torch.Generator().manual_seed(5), minibatch_unit="columns")
    full = _by_hand_targets(ref, b)
    # ... then 3 passes; each draws a permutation and steps on its first 3 and last 2 columns with those targets
    g = torch.Generator().manual_seed(5)
    ref_kls = []
    for _ in range(3):
        perm = torch.randperm(5, generator=g).tolist()
        for cols in (perm[:3], perm[3:]):
            fixed = VTraceReturns(full.vs[:, cols], full.pg_advantages[:, cols])
            terms, _ = compute_loss(ref, _by_hand_columns(b, cols), cfg, 1.0, targets=fixed)
            ref_kls.append(terms.approx_kl.item())
            ref_opt.zero_grad()
            terms.total.backward()
            torch.nn.utils.clip_grad_norm_(list(ref.parameters()), 40.0)
            ref_opt.step()
    for p, q in zip(model.parameters(), ref.parameters()):
        assert torch.allclose(p, q, atol=1e-6)
    assert len(seen) == 6 and res.terms["gradient_steps"] == 6.0
    assert np.allclose([s["approx_kl"] for s in seen], ref_kls, atol=1e-6)
    assert res.terms["approx_kl"] == pytest.approx(np.mean(ref_kls), abs=1e-6)
    assert len(set(round(k, 9) for k in ref_kls)) == 6  # every step saw a different (moved) policy


def test_one_epoch_one_minibatch_is_the_single_impala_step() -> None:
    b, cfg = _wide_batch(), LossConfig(discount=0.9)
    model, ref = _model(), _model()
    opt = make_optimizer(model, "rmsprop", 1e-2, 0.01, 0.99, 0.0, (0.9, 0.999), 0.0)
    ref_opt = make_optimizer(ref, "rmsprop", 1e-2, 0.01, 0.99, 0.0, (0.9, 0.999), 0.0)
    res = apply_update(model, opt, b, cfg, 1.0, 40.0)
    terms, _ = compute_loss(ref, b, cfg, 1.0)
    ref_opt.zero_grad()
    terms.total.backward()
    torch.nn.utils.clip_grad_norm_(list(ref.parameters()), 40.0)
    ref_opt.step()
    assert "gradient_steps" not in res.terms
    for p, q in zip(model.parameters(), ref.parameters()):
        assert torch.allclose(p, q, atol=1e-7)


def _by_hand_targets(ref, b: Batch) -> VTraceReturns:
    """V-trace targets of ``_wide_batch`` under ``ref`` (discount 0.9, reward clip 1), inputs built by hand."""
    with torch.no_grad():
        values, logits, rewards, discounts = _by_hand_inputs(ref, b, terminated=[(1, 2)], truncated=[(0, 0), (2, 3)])
        log_rhos = categorical_log_prob(logits, b.mask.unsqueeze(0), b.actions) - b.behaviour_logp
        return vtrace_from_importance_weights(log_rhos, discounts, rewards, values[:-1], values[-1], lambda_=1.0)


def test_step_minibatches_take_ppo_steps_on_random_steps_with_the_batch_targets() -> None:
    b = _wide_batch()
    cfg = LossConfig(discount=0.9, policy_loss="ppo-clip", normalize_advantages=True, reduction="mean",
                     baseline_cost=0.5, entropy_cost=0.01, ppo_clip=0.2)
    model, ref = _model(), _model()
    opt = make_optimizer(model, "adam", 1e-2, 1e-8, 0.99, 0.0, (0.9, 0.999), 0.0)
    ref_opt = make_optimizer(ref, "adam", 1e-2, 1e-8, 0.99, 0.0, (0.9, 0.999), 0.0)
    res = apply_update(model, opt, b, cfg, 1.0, 40.0, epochs=2, minibatches=4,
                       generator=torch.Generator().manual_seed(9))
    full = _by_hand_targets(ref, b)
    g = torch.Generator().manual_seed(9)
    for _ in range(2):
        perm = torch.randperm(15, generator=g)
        for idx in torch.tensor_split(perm, 4):  # 4, 4, 4 and 3 of the 15 steps
            t, col = (idx // 5).tolist(), (idx % 5).tolist()
            obs = torch.stack([b.obs[i, j] for i, j in zip(t, col)])
            out = ref(obs)
            logp = torch.log_softmax(out.policy, -1)
            new_lp = torch.stack([logp[k, b.actions[i, j]] for k, (i, j) in enumerate(zip(t, col))])
            old_lp = torch.stack([b.behaviour_logp[i, j] for i, j in zip(t, col)])
            adv = torch.stack([full.pg_advantages[i, j] for i, j in zip(t, col)])
            adv = (adv - adv.mean()) / (adv.std(correction=0) + 1e-8)
            vs = torch.stack([full.vs[i, j] for i, j in zip(t, col)])
            ratio = torch.exp(new_lp - old_lp)
            pg = -torch.minimum(ratio * adv, ratio.clamp(0.8, 1.2) * adv).mean()
            ent = -(logp.exp() * logp).sum(-1).mean()
            loss = pg + 0.5 * 0.5 * ((vs - out.value) ** 2).mean() - 0.01 * ent
            ref_opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(list(ref.parameters()), 40.0)
            ref_opt.step()
    for p, q in zip(model.parameters(), ref.parameters()):
        assert torch.allclose(p, q, atol=1e-6)
    assert res.terms["gradient_steps"] == 8.0
    with pytest.raises(ValueError, match="minibatch_unit"):
        apply_update(model, opt, b, cfg, 1.0, 40.0, epochs=2, minibatch_unit="episodes")


def test_normaliser_folds_the_batch_in_after_the_steps_so_the_loss_sees_the_acting_statistics() -> None:
    torch.manual_seed(3)
    space, acts = gym.spaces.Box(-1, 1, (3,), np.float32), gym.spaces.Box(-1, 1, (2,), np.float32)
    model = build_model({"arch": "mlp", "hidden": [8], "normalize_obs": True, "policy_head_gain": 1.0}, space, acts)
    from learner.models.distributions import gaussian_log_prob

    b = _wide_batch()
    b.obs = b.obs * 5.0 + 2.0  # far from the initial statistics (mean 0, var 1)
    with torch.no_grad():  # the acting policy: the model as published, before this batch
        out = model(b.obs[:-1].reshape(-1, 3))
        b.actions = out.policy.reshape(3, 5, 2) + torch.randn(3, 5, 2)
        b.behaviour_logp = gaussian_log_prob(out.policy.reshape(3, 5, 2), out.log_std, b.actions)
    opt = make_optimizer(model, "adam", 1e-3, 1e-8, 0.99, 0.0, (0.9, 0.999), 0.0)
    seen: list[dict] = []
    apply_update(model, opt, b, LossConfig(policy_loss="ppo-clip"), None, 1.0, epochs=2, minibatches=1,
                 after_step=seen.append)
    assert seen[0]["approx_kl"] == pytest.approx(0.0, abs=1e-7)  # on-policy at the first step
    norm = model.obs_norm
    assert norm.count.item() == 4 * 5
    assert torch.allclose(norm.mean, b.obs.reshape(-1, 3).double().mean(0))


@pytest.mark.parametrize("unit,parts", [("steps", 3), ("columns", 2), ("steps", 1)])
def test_normalising_the_batch_once_per_update_changes_nothing(unit: str, parts: int) -> None:
    """A normalised model's update standardises the batch once for all epochs (``normalize_once``): parameters,
    optimiser state, statistics, reported terms and the analysis record equal the per-forward path's to the bit."""
    from learner.models.distributions import gaussian_log_prob

    space, acts = gym.spaces.Box(-1, 1, (3,), np.float32), gym.spaces.Box(-1, 1, (2,), np.float32)
    runs = []
    for once in (True, False):
        torch.manual_seed(4)
        model = build_model({"arch": "mlp", "hidden": [8], "normalize_obs": True}, space, acts)
        b = _wide_batch()
        b.obs, b.trunc_obs = b.obs * 3.0 - 1.0, b.trunc_obs * 3.0 - 1.0
        model.update_normalizer(torch.randn(50, 3) * 2.0 + 0.5)  # statistics that move every input
        with torch.no_grad():
            out = model(b.obs[:-1].reshape(-1, 3))
            b.actions = out.policy.reshape(3, 5, 2) + 0.5
            b.behaviour_logp = gaussian_log_prob(out.policy.reshape(3, 5, 2), out.log_std, b.actions)
        opt = make_optimizer(model, "adam", 1e-2, 1e-8, 0.99, 0.0, (0.9, 0.999), 0.0)
        seen: list[dict] = []
        res = apply_update(model, opt, b, LossConfig(policy_loss="ppo-clip", discount=0.9), None, 1.0, epochs=3,
                           minibatches=parts, minibatch_unit=unit, after_step=seen.append, record=True,
                           generator=torch.Generator().manual_seed(0), normalize_once=once)
        assert not model._given_normalized  # the flag does not outlive the update
        runs.append((model.state_dict(), opt.state_dict()["state"], seen, res))
    (sd_a, st_a, seen_a, res_a), (sd_b, st_b, seen_b, res_b) = runs
    assert sd_a.keys() == sd_b.keys() and all(torch.equal(sd_a[k], sd_b[k]) for k in sd_a)
    assert all(torch.equal(st_a[i][k], st_b[i][k]) for i in st_a for k in st_a[i])
    assert seen_a == seen_b and res_a.terms == res_b.terms and res_a.grad_norm == res_b.grad_norm
    assert torch.equal(res_a.output.policy, res_b.output.policy) and torch.equal(res_a.output.value, res_b.output.value)
    # and the path is not a no-op: the parameters moved
    torch.manual_seed(4)
    fresh = build_model({"arch": "mlp", "hidden": [8], "normalize_obs": True}, space, acts).state_dict()
    assert any(not torch.equal(fresh[k], sd_a[k]) for k in fresh if "obs_norm" not in k)
