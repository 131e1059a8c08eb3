"""Masked categorical and diagonal Gaussian against torch.distributions (on the legal subset for the former)."""
from __future__ import annotations

import math

import pytest
import torch
from torch.distributions import Categorical, Independent, Normal

from learner.models.distributions import (
    categorical_entropy,
    categorical_log_prob,
    categorical_log_probs,
    categorical_probs,
    categorical_sample,
    gaussian_entropy,
    gaussian_log_prob,
    gaussian_sample,
    masked_logits,
)


def logits_and_mask(n: int = 6, a: int = 7, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Random logits (some large, to stress the masking) and a mask with 1..a legal actions per row."""
    g = torch.Generator().manual_seed(seed)
    logits = torch.randn(n, a, generator=g, dtype=torch.float64) * 3.0
    logits[0, 0] = 50.0  # a huge logit on an illegal action must not leak probability
    mask = torch.rand(n, a, generator=g) < 0.6
    mask[0] = torch.tensor([False] + [True] * (a - 1))
    mask[1] = False
    mask[1, 3] = True  # a single legal action
    mask[2] = True  # everything legal
    assert mask.any(dim=-1).all() and not mask.all()
    return logits, mask


def test_masked_logits_are_finite_and_untouched_where_legal() -> None:
    logits, mask = logits_and_mask()
    out = masked_logits(logits, mask)
    assert torch.isfinite(out).all()
    assert torch.equal(out[mask], logits[mask])
    assert (out[~mask] == torch.finfo(torch.float64).min).all()
    assert masked_logits(logits, None) is logits


def test_log_prob_probs_entropy_match_categorical_on_the_legal_subset() -> None:
    logits, mask = logits_and_mask()
    probs = categorical_probs(logits, mask)
    entropy = categorical_entropy(logits, mask)
    log_probs = categorical_log_probs(logits, mask)
    for row in range(logits.shape[0]):
        legal = mask[row].nonzero().squeeze(-1)
        ref = Categorical(logits=logits[row, legal])
        torch.testing.assert_close(probs[row, legal], ref.probs)
        torch.testing.assert_close(entropy[row], ref.entropy())
        for j, action in enumerate(legal.tolist()):
            lp = categorical_log_prob(logits[row : row + 1], mask[row : row + 1], torch.tensor([action]))
            torch.testing.assert_close(lp[0], ref.log_prob(torch.tensor(j)))
            torch.testing.assert_close(log_probs[row, action], ref.log_prob(torch.tensor(j)))
    assert (probs[~mask] == 0).all()
    torch.testing.assert_close(probs.sum(-1), torch.ones(logits.shape[0], dtype=torch.float64))
    assert entropy[1] == 0  # one legal action: a deterministic policy


def test_unmasked_matches_categorical() -> None:
    logits, _ = logits_and_mask(seed=4)
    ref = Categorical(logits=logits)
    actions = torch.tensor([0, 1, 2, 3, 4, 5])
    torch.testing.assert_close(categorical_log_prob(logits, None, actions), ref.log_prob(actions))
    torch.testing.assert_close(categorical_entropy(logits, None), ref.entropy())
    torch.testing.assert_close(categorical_probs(logits, None), ref.probs)


def test_mask_broadcasts_over_batch_and_time() -> None:
    """A per-task mask [A] applies to logits [T, B, A]."""
    g = torch.Generator().manual_seed(1)
    logits = torch.randn(4, 3, 5, generator=g)
    mask = torch.tensor([True, False, True, True, False])
    entropy = categorical_entropy(logits, mask)
    ref = Categorical(logits=logits[..., mask]).entropy()
    assert entropy.shape == (4, 3)
    torch.testing.assert_close(entropy, ref)
    actions = categorical_sample(logits, mask, generator=g)
    assert actions.shape == (4, 3) and mask[actions].all()


def test_masked_actions_are_never_sampled_and_frequencies_match() -> None:
    logits, mask = logits_and_mask()
    n = 4000
    g = torch.Generator().manual_seed(123)
    repeated_logits = logits.unsqueeze(0).expand(n, -1, -1)
    actions = categorical_sample(repeated_logits, mask, generator=g)  # [n, rows]
    assert actions.dtype == torch.int64 and actions.shape == (n, logits.shape[0])
    chosen_legal = mask.gather(1, actions.T)  # [rows, n]
    assert chosen_legal.all()
    probs = categorical_probs(logits, mask)
    counts = torch.zeros_like(probs)
    counts.scatter_add_(1, actions.T, torch.ones(actions.T.shape, dtype=probs.dtype))
    freq = counts / n
    # binomial standard error is at most sqrt(0.25 / 4000) ~ 0.008; allow 5 sigma
    assert (freq - probs).abs().max() < 0.04


def test_sampling_is_reproducible_with_a_generator() -> None:
    logits, mask = logits_and_mask()
    a = categorical_sample(logits, mask, generator=torch.Generator().manual_seed(5))
    b = categorical_sample(logits, mask, generator=torch.Generator().manual_seed(5))
    assert torch.equal(a, b)


def test_illegal_actions_get_zero_gradient_and_no_nans() -> None:
    logits, mask = logits_and_mask()
    logits = logits.clone().requires_grad_(True)
    actions = torch.tensor([1, 3, 0, 0, 0, 0])
    actions[3:] = mask[3:].float().argmax(-1)  # some legal action in each remaining row
    loss = categorical_entropy(logits, mask).sum() + categorical_log_prob(logits, mask, actions).sum()
    loss.backward()
    assert torch.isfinite(logits.grad).all()
    assert (logits.grad[~mask] == 0).all()
    assert (logits.grad[mask] != 0).any()


def test_row_without_legal_actions_is_finite() -> None:
    logits = torch.randn(2, 4)
    mask = torch.tensor([[False] * 4, [True, True, False, False]])
    assert torch.isfinite(categorical_probs(logits, mask)).all()
    assert torch.isfinite(categorical_entropy(logits, mask)).all()


def test_float32_extreme_logits() -> None:
    logits = torch.tensor([[1e4, -1e4, 0.0, 3.0]], dtype=torch.float32)
    mask = torch.tensor([[False, True, True, True]])
    probs = categorical_probs(logits, mask)
    assert probs[0, 0] == 0 and torch.isfinite(probs).all()
    torch.testing.assert_close(categorical_entropy(logits, mask), Categorical(logits=logits[0, 1:]).entropy()[None])


def test_entropy_is_nan_free_even_when_illegal_log_probs_overflow_to_minus_inf() -> None:
    """With a legal logit near the float32 limit, finfo.min - max overflows: log p = -inf, p = 0 for illegal."""
    logits = torch.tensor([[3e38, 0.0, 1.0]], dtype=torch.float32, requires_grad=True)
    mask = torch.tensor([[True, True, False]])
    entropy = categorical_entropy(logits, mask)
    assert entropy.item() == 0.0
    entropy.sum().backward()
    assert torch.isfinite(logits.grad).all()


def test_mask_type_and_shape_are_checked() -> None:
    logits = torch.randn(3, 4)
    with pytest.raises(TypeError, match="mask"):
        masked_logits(logits, torch.ones(3, 4))
    with pytest.raises(ValueError, match="mask"):
        masked_logits(logits, torch.ones(3, 5, dtype=torch.bool))
    with pytest.raises(ValueError, match="mask"):
        masked_logits(logits, torch.ones(2, 3, 4, dtype=torch.bool))
    with pytest.raises(ValueError, match="actions"):
        categorical_log_prob(logits, None, torch.zeros(4, dtype=torch.long))


def gaussian_inputs(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    mean = torch.randn(5, 3, generator=g, dtype=torch.float64)
    log_std = torch.randn(5, 3, generator=g, dtype=torch.float64) * 0.5
    actions = torch.randn(5, 3, generator=g, dtype=torch.float64) * 2.0
    return mean, log_std, actions


def test_gaussian_log_prob_and_entropy_match_independent_normal() -> None:
    mean, log_std, actions = gaussian_inputs()
    ref = Independent(Normal(mean, log_std.exp()), 1)
    torch.testing.assert_close(gaussian_log_prob(mean, log_std, actions), ref.log_prob(actions))
    torch.testing.assert_close(gaussian_entropy(log_std, mean.shape), ref.entropy())
    torch.testing.assert_close(gaussian_entropy(log_std), ref.entropy())


def test_gaussian_state_independent_log_std_broadcasts() -> None:
    mean, _, actions = gaussian_inputs(seed=2)
    log_std = torch.tensor([-0.5, 0.0, 0.7], dtype=torch.float64)
    ref = Independent(Normal(mean, log_std.exp().expand_as(mean)), 1)
    torch.testing.assert_close(gaussian_log_prob(mean, log_std, actions), ref.log_prob(actions))
    entropy = gaussian_entropy(log_std, mean.shape)
    assert entropy.shape == (5,)
    torch.testing.assert_close(entropy, ref.entropy())
    # hand value of one row: sum_i (0.5 + 0.5 log(2 pi) + log_std_i)
    assert entropy[0].item() == pytest.approx(3 * (0.5 + 0.5 * math.log(2 * math.pi)) + 0.2)


def test_gaussian_sample_moments_and_reproducibility() -> None:
    mean = torch.tensor([1.0, -2.0, 0.0], dtype=torch.float64)
    log_std = torch.log(torch.tensor([0.5, 2.0, 1.0], dtype=torch.float64))
    n = 20000
    samples = gaussian_sample(mean.expand(n, 3), log_std, generator=torch.Generator().manual_seed(0))
    assert samples.shape == (n, 3) and not samples.requires_grad
    # standard errors: std/sqrt(n) <= 0.015 for the mean; allow 5 sigma
    assert (samples.mean(0) - mean).abs().max() < 0.075
    torch.testing.assert_close(samples.std(0), log_std.exp(), rtol=0.03, atol=0.0)
    again = gaussian_sample(mean.expand(n, 3), log_std, generator=torch.Generator().manual_seed(0))
    assert torch.equal(samples, again)


def test_gaussian_gradients_flow_to_mean_and_log_std() -> None:
    mean, log_std, actions = gaussian_inputs(seed=3)
    mean.requires_grad_(True)
    log_std.requires_grad_(True)
    (gaussian_log_prob(mean, log_std, actions).sum() + gaussian_entropy(log_std).sum()).backward()
    # d/dmean log N = (a - mean) / std^2
    torch.testing.assert_close(mean.grad, (actions - mean.detach()) / log_std.detach().exp().pow(2))
    assert torch.isfinite(log_std.grad).all() and (log_std.grad != 0).any()
