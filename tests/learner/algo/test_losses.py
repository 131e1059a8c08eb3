"""The IMPALA loss against hand-computed numbers, both reductions, the PPO-clip branch, masks and gradients."""
from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from learner.models.distributions import categorical_entropy, categorical_log_prob, categorical_probs
from learner.algo.losses import LossConfig, LossTerms, impala_loss
from learner.algo.vtrace import vtrace_from_log_probs

D = torch.float64


def hand_case() -> dict[str, torch.Tensor]:
    """T=2, B=1, gamma=0.5, V = [1, 2], V(x_2) = 4, r = [1, 2], rho = [0.5, 2].

    rho_bar = c = [0.5, 1]                     (rho clipped at 1)
    delta_1 = 1.0 * (2 + 0.5*4 - 2) = 2        vs_1 = 2 + 2 = 4
    delta_0 = 0.5 * (1 + 0.5*2 - 1) = 0.5      vs_0 = 1 + 0.5 + 0.5*0.5*(vs_1 - V_1 = 2) = 2
    A_0 = 0.5 * (1 + 0.5*vs_1 - 1) = 1         A_1 = 1.0 * (2 + 0.5*4 - 2) = 2
    target log-probs: log 0.25, log 0.8; behaviour: log 0.5, log 0.4 (so rho = 0.5, 2)
    entropy = [1.0, 0.5]
    """
    return {
        "target_log_probs": torch.tensor([[math.log(0.25)], [math.log(0.8)]], dtype=D, requires_grad=True),
        "behaviour_log_probs": torch.tensor([[math.log(0.5)], [math.log(0.4)]], dtype=D),
        "entropy": torch.tensor([[1.0], [0.5]], dtype=D, requires_grad=True),
        "values": torch.tensor([[1.0], [2.0]], dtype=D, requires_grad=True),
        "bootstrap_value": torch.tensor([4.0], dtype=D),
        "rewards": torch.tensor([[1.0], [2.0]], dtype=D),
        "discounts": torch.tensor([[0.5], [0.5]], dtype=D),
    }


# pg = -(log 0.25 * 1 + log 0.8 * 2) = 1.386294361 + 0.446287103 = 1.832581464
HAND_PG_SUM = 1.8325814637483102
# baseline = 0.5 * ((2 - 1)^2 + (4 - 2)^2) = 2.5 ; entropy loss = -(1.0 + 0.5) = -1.5
HAND_BASELINE_SUM = 2.5
HAND_ENTROPY_SUM = -1.5


def test_hand_computed_sum_reduction() -> None:
    terms = impala_loss(**hand_case(), cfg=LossConfig())
    assert isinstance(terms, LossTerms)
    assert terms.pg.item() == pytest.approx(HAND_PG_SUM, abs=1e-12)
    assert terms.baseline.item() == pytest.approx(HAND_BASELINE_SUM, abs=1e-12)
    assert terms.entropy.item() == pytest.approx(HAND_ENTROPY_SUM, abs=1e-12)
    # total = 1.832581464 + 0.5 * 2.5 + 0.01 * (-1.5) = 3.067581464
    assert terms.total.item() == pytest.approx(3.0675814637483102, abs=1e-12)
    assert terms.rho_mean.item() == pytest.approx(1.25)  # (0.5 + 2) / 2
    assert terms.rho_clip_fraction.item() == pytest.approx(0.5)  # only rho = 2 exceeds 1
    assert terms.vs_mean.item() == pytest.approx(3.0)  # (2 + 4) / 2
    assert terms.advantage_mean.item() == pytest.approx(1.5)  # (1 + 2) / 2
    # k3: ((0.5 - 1) - log 0.5 + (2 - 1) - log 2) / 2 = (-0.5 + 0.693147 + 1 - 0.693147) / 2 = 0.25
    assert terms.approx_kl.item() == pytest.approx(0.25, abs=1e-12)
    for name in ("rho_mean", "rho_clip_fraction", "vs_mean", "advantage_mean", "approx_kl"):
        assert not getattr(terms, name).requires_grad


def test_hand_computed_mean_reduction_and_costs() -> None:
    cfg = LossConfig(reduction="mean", baseline_cost=0.25, entropy_cost=0.1)
    terms = impala_loss(**hand_case(), cfg=cfg)
    assert terms.pg.item() == pytest.approx(HAND_PG_SUM / 2, abs=1e-12)
    assert terms.baseline.item() == pytest.approx(1.25, abs=1e-12)
    assert terms.entropy.item() == pytest.approx(-0.75, abs=1e-12)
    # 0.916290732 + 0.25 * 1.25 + 0.1 * (-0.75) = 1.153790732
    assert terms.total.item() == pytest.approx(1.1537907318741551, abs=1e-12)


def test_clip_thresholds_reach_the_targets() -> None:
    """No rho clipping: rho_bar = [0.5, 2], c = [0.5, 1].

    delta_1 = 2 * 2 = 4, vs_1 = 6; delta_0 = 0.5, vs_0 = 1 + 0.5 + 0.25 * 4 = 2.5
    baseline = 0.5 * (1.5^2 + 4^2) = 9.125; A_1 (pg rho clipped at 1) = 2, A_0 = 0.5 * (1 + 3 - 1) = 1.5
    """
    cfg = LossConfig(clip_rho_threshold=None)
    terms = impala_loss(**hand_case(), cfg=cfg)
    assert terms.baseline.item() == pytest.approx(9.125, abs=1e-12)
    assert terms.rho_clip_fraction.item() == 0.0
    expected_pg = -(math.log(0.25) * 1.5 + math.log(0.8) * 2.0)
    assert terms.pg.item() == pytest.approx(expected_pg, abs=1e-12)


def ppo_case() -> dict[str, torch.Tensor]:
    """T=1, B=5, discount 0, V = 0: the V-trace advantage is A = min(1, rho) * r.

    column  rho  r    A     ratio*A  clip(ratio)*A  min     -> loss   d loss / d log pi
    0       1.1  +1   1.0   1.1      1.1            1.1        -1.1     -1.1   (inside the range)
    1       2.0  +1   1.0   2.0      1.2            1.2        -1.2      0     (clipped above)
    2       0.5  +1   0.5   0.25     0.4            0.25       -0.25    -0.25  (below, not clipped as A > 0)
    3       0.5  -1   -0.5  -0.25    -0.4           -0.4        0.4      0     (clipped below)
    4       0.9  -1   -0.9  -0.81    -0.81          -0.81       0.81     0.81  (inside the range)
    """
    rhos = torch.tensor([[1.1, 2.0, 0.5, 0.5, 0.9]], dtype=D)
    behaviour = torch.full((1, 5), math.log(0.3), dtype=D)
    return {
        "target_log_probs": (behaviour + rhos.log()).requires_grad_(True),
        "behaviour_log_probs": behaviour,
        "entropy": torch.zeros(1, 5, dtype=D),
        "values": torch.zeros(1, 5, dtype=D, requires_grad=True),
        "bootstrap_value": torch.full((5,), 9.0, dtype=D),
        "rewards": torch.tensor([[1.0, 1.0, 1.0, -1.0, -1.0]], dtype=D),
        "discounts": torch.zeros(1, 5, dtype=D),
    }


def test_ppo_clip_inside_and_outside_the_range() -> None:
    inputs = ppo_case()
    terms = impala_loss(**inputs, cfg=LossConfig(policy_loss="ppo-clip", ppo_clip=0.2))
    assert terms.pg.item() == pytest.approx(-1.1 - 1.2 - 0.25 + 0.4 + 0.81, abs=1e-12)
    assert terms.rho_mean.item() == pytest.approx(1.0)  # (1.1 + 2 + 0.5 + 0.5 + 0.9) / 5
    assert terms.rho_clip_fraction.item() == pytest.approx(0.4)  # 1.1 and 2.0 exceed 1
    terms.pg.backward()
    expected_grad = torch.tensor([[-1.1, 0.0, -0.25, 0.0, 0.81]], dtype=D)
    torch.testing.assert_close(inputs["target_log_probs"].grad, expected_grad, rtol=0, atol=1e-12)


def test_vtrace_policy_loss_differs_from_ppo_on_the_same_batch() -> None:
    """The default branch: -sum(log pi * A), gradient -A; the clip fraction follows clip_rho_threshold."""
    inputs = ppo_case()
    terms = impala_loss(**inputs, cfg=LossConfig(clip_rho_threshold=0.7))
    assert terms.rho_clip_fraction.item() == pytest.approx(0.6)  # 1.1, 2.0 and 0.9 exceed 0.7
    terms.pg.backward()
    torch.testing.assert_close(
        inputs["target_log_probs"].grad, torch.tensor([[-1.0, -1.0, -0.5, 0.5, 0.9]], dtype=D), rtol=0, atol=1e-12
    )


def test_normalized_advantages_vtrace_and_ppo() -> None:
    """ppo_case's A = [1, 1, 0.5, -0.5, -0.9]: mean 0.22, population std sqrt(0.5336) = 0.730479...

    With normalisation the policy gradient of the vtrace loss is -(A - mean) / std per step; the ppo-clip
    loss uses the normalised A in both branches (column 3's A_n < 0 and ratio 0.5 < 0.8: clipped, no grad;
    column 2's A_n > 0 and ratio 0.5: inside min(), grad -0.5 * A_n); the diagnostics stay unnormalised.
    """
    a = torch.tensor([1.0, 1.0, 0.5, -0.5, -0.9], dtype=D)
    a_n = (a - a.mean()) / math.sqrt(((a - a.mean()) ** 2).mean().item())
    inputs = ppo_case()
    terms = impala_loss(**inputs, cfg=LossConfig(normalize_advantages=True))
    terms.pg.backward()
    torch.testing.assert_close(inputs["target_log_probs"].grad, -a_n.reshape(1, 5), rtol=0, atol=1e-7)
    assert terms.advantage_mean.item() == pytest.approx(0.22)
    assert terms.baseline.item() == pytest.approx(impala_loss(**ppo_case(), cfg=LossConfig()).baseline.item())

    inputs = ppo_case()
    terms = impala_loss(**inputs, cfg=LossConfig(policy_loss="ppo-clip", normalize_advantages=True))
    terms.pg.backward()
    ratio = torch.tensor([1.1, 2.0, 0.5, 0.5, 0.9], dtype=D)
    clipped = ratio.clamp(0.8, 1.2)
    expected = torch.where(ratio * a_n <= clipped * a_n, ratio * a_n, torch.zeros_like(a_n))
    loss = -torch.minimum(ratio * a_n, clipped * a_n).sum()
    assert terms.pg.item() == pytest.approx(loss.item(), abs=1e-7)
    torch.testing.assert_close(inputs["target_log_probs"].grad, -expected.reshape(1, 5), rtol=0, atol=1e-7)
    assert expected[3] == 0 and expected[1] == 0 and expected[2] != 0


def test_gradients_flow_to_logits_and_values_and_masked_actions_get_none() -> None:
    T, B, A = 4, 3, 5
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(T, B, A, generator=g, dtype=D, requires_grad=True)
    values = torch.randn(T, B, generator=g, dtype=D, requires_grad=True)
    mask = torch.tensor([True, True, False, True, False])
    behaviour_logits = torch.randn(T, B, A, generator=g, dtype=D)
    actions = torch.tensor([0, 1, 3])[torch.randint(0, 3, (T, B), generator=g)]
    bootstrap = torch.randn(B, generator=g, dtype=D)
    rewards = torch.randn(T, B, generator=g, dtype=D)
    discounts = torch.full((T, B), 0.99, dtype=D)
    target_log_probs = categorical_log_prob(logits, mask, actions)
    behaviour_log_probs = categorical_log_prob(behaviour_logits, mask, actions)
    cfg = LossConfig()
    terms = impala_loss(
        target_log_probs=target_log_probs,
        behaviour_log_probs=behaviour_log_probs,
        entropy=categorical_entropy(logits, mask),
        values=values,
        bootstrap_value=bootstrap,
        rewards=rewards,
        discounts=discounts,
        cfg=cfg,
    )
    terms.total.backward()
    assert torch.isfinite(logits.grad).all()
    assert (logits.grad[..., ~mask] == 0).all()
    assert (logits.grad[..., mask].abs() > 0).all()
    assert (categorical_probs(logits, mask)[..., ~mask] == 0).all()
    # vs is a constant target (V-trace sees detached values), so d total / d V = -baseline_cost * (vs - V)
    vs = vtrace_from_log_probs(target_log_probs, behaviour_log_probs, discounts, rewards, values, bootstrap).vs
    torch.testing.assert_close(values.grad, -cfg.baseline_cost * (vs - values.detach()), rtol=0, atol=1e-12)
    assert (values.grad != 0).all()


def test_value_gradient_is_the_baseline_residual() -> None:
    inputs = hand_case()
    impala_loss(**inputs, cfg=LossConfig(baseline_cost=0.5)).total.backward()
    # vs = [2, 4], V = [1, 2]: d/dV 0.5 * 0.5 * sum (vs - V)^2 = -0.5 * (vs - V) = [-0.5, -1.0]
    torch.testing.assert_close(inputs["values"].grad, torch.tensor([[-0.5], [-1.0]], dtype=D), rtol=0, atol=1e-12)
    # d total / d log pi = -A = [-1, -2]; d total / d entropy = -entropy_cost
    torch.testing.assert_close(inputs["target_log_probs"].grad, torch.tensor([[-1.0], [-2.0]], dtype=D))
    torch.testing.assert_close(inputs["entropy"].grad, torch.full((2, 1), -0.01, dtype=D))


def test_masked_entropy_bonus_ignores_illegal_actions() -> None:
    """Only legal actions enter the entropy term: its value is the entropy over the legal subset."""
    logits = torch.tensor([[[2.0, 0.0, -1.0, 5.0]]], dtype=D)
    mask = torch.tensor([True, True, True, False])
    entropy = categorical_entropy(logits, mask)
    p = torch.softmax(torch.tensor([2.0, 0.0, -1.0], dtype=D), 0)
    assert entropy.item() == pytest.approx(-(p * p.log()).sum().item(), abs=1e-12)
    unmasked = categorical_entropy(logits, None)
    assert unmasked.item() != pytest.approx(entropy.item())


@pytest.mark.parametrize(
    "field,value",
    [
        ("discount", 1.5),
        ("baseline_cost", -0.1),
        ("entropy_cost", float("nan")),
        ("clip_rho_threshold", 0.0),
        ("clip_pg_rho_threshold", -2.0),
        ("lambda_", 1.1),
        ("reduction", "avg"),
        ("policy_loss", "ppo"),
        ("ppo_clip", 1.0),
        ("discount", True),
        ("normalize_advantages", 1),
    ],
)
def test_bad_config_values_name_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        LossConfig(**{field: value})


def test_config_is_frozen() -> None:
    cfg = LossConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.discount = 0.5  # type: ignore[misc]


def test_shape_mismatch_is_an_error() -> None:
    inputs = hand_case()
    inputs["entropy"] = torch.zeros(2, 2, dtype=D)
    with pytest.raises(ValueError, match="entropy"):
        impala_loss(**inputs, cfg=LossConfig())
