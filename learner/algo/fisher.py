"""The true diagonal Fisher of a policy, the importance weights of elastic weight consolidation.

:func:`diagonal_fisher` estimates F_i = E_s E_{a~pi(.|s)} [ (d/dtheta_i log pi(a|s))^2 ] from per-state
gradients (not the squared gradient of a batch loss, which is what CORA's EWC uses: it squares the
gradient of the batch's pg + baseline loss, mixing states and the value head). The penalty and the
snapshots that use it are in :mod:`learner.algo.ewc`.

Policies (``model_fn(params, obs) -> outputs``, called on a batch of one state under ``torch.func``):
- ``"categorical"``: outputs are logits [B, A]; an optional boolean legal-action mask [B, A] gives illegal
  actions probability exactly zero (``learner.models.distributions``' masking), so they add nothing to
  the Fisher.
- ``"gaussian"``: outputs are ``(mean [B, K], log_std [B, K] or [K])`` of a diagonal Gaussian.

Estimators:
- ``"expected"``: exact inner expectation. Categorical: sum_a pi(a|s) g_a^2 with one gradient per action
  (A backward passes per state, fine for small action sets). Gaussian: the Gaussian's Fisher in
  (mean, log_std) is diagonal, diag(1 / sigma^2, 2) per dimension, so
  F_i = sum_k (d mean_k / d theta_i)^2 / sigma_k^2 + 2 (d log_std_k / d theta_i)^2 exactly.
- ``"sampled"``: ``action_samples`` actions a ~ pi(.|s) per state, averaging g_a^2 (unbiased).
The outer expectation over s is the mean over the states given (``num_states`` caps how many).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import Any

import torch
from torch import Tensor
from torch.func import grad, jacrev, vmap

from learner.models.distributions import categorical_log_probs, categorical_probs

Params = dict[str, Tensor]
ModelFn = Callable[[Mapping[str, Tensor], Any], Any]
"""``model_fn(params, obs)``: logits [B, A] (categorical) or ``(mean, log_std)`` (gaussian)."""

POLICIES = ("categorical", "gaussian")
ESTIMATORS = ("expected", "sampled")
NORMALISATIONS = ("max", "norm")


def _batch_size(obs: Any) -> int:
    """Return the leading dimension of an observation tensor or a mapping of tensors."""
    if isinstance(obs, Tensor):
        return obs.shape[0]
    return next(iter(obs.values())).shape[0]


def _device(obs: Any) -> torch.device:
    """Return the device of an observation tensor or of the first tensor of a mapping."""
    return obs.device if isinstance(obs, Tensor) else next(iter(obs.values())).device


def _index(obs: Any, sl: slice) -> Any:
    """Slice the leading dimension of an observation tensor or a mapping of tensors."""
    return obs[sl] if isinstance(obs, Tensor) else {k: v[sl] for k, v in obs.items()}


def _repeat(obs: Any, n: int) -> Any:
    """Repeat each state of an observation batch ``n`` times in place (s0, s0, ..., s1, s1, ...)."""
    if isinstance(obs, Tensor):
        return obs.repeat_interleave(n, dim=0)
    return {k: v.repeat_interleave(n, dim=0) for k, v in obs.items()}


def _unsqueeze(obs: Any) -> Any:
    """Add a batch dimension of one to a single (possibly vmapped) observation."""
    return obs.unsqueeze(0) if isinstance(obs, Tensor) else {k: v.unsqueeze(0) for k, v in obs.items()}


def _split_batch(batch: Any) -> tuple[Any, Tensor | None]:
    """Return ``(obs, action_mask)`` from a tensor or a mapping with 'obs' and optional 'action_mask'."""
    if isinstance(batch, Tensor):
        return batch, None
    if "obs" not in batch:
        raise ValueError(f"a Fisher batch must be a tensor or a mapping with key 'obs', got keys {list(batch)}")
    return batch["obs"], batch.get("action_mask")


def _gaussian(out: Any) -> tuple[Tensor, Tensor]:
    """Unpack ``(mean, log_std)`` for one state, broadcasting a state-independent log_std."""
    mean, log_std = out
    mean = mean[0]
    log_std = log_std[0] if log_std.dim() == mean.dim() + 1 else log_std
    return mean, log_std.expand_as(mean)


def _per_state_fisher_fn(model_fn: ModelFn, policy: str, estimator: str) -> Callable[..., Params]:
    """Build f(params, obs_i, mask_i, action_i) -> per-state Fisher contribution (a dict like params)."""

    if policy == "categorical":

        def log_pi(params: Params, obs: Any, mask: Tensor | None) -> Tensor:
            return categorical_log_probs(model_fn(params, _unsqueeze(obs))[0], mask)

        if estimator == "expected":

            def f(params: Params, obs: Any, mask: Tensor | None, _action: Tensor) -> Params:
                jac = jacrev(log_pi)(params, obs, mask)  # {name: [A, *shape]}
                probs = log_pi(params, obs, mask).detach().exp()
                return {k: torch.einsum("a,a...->...", probs, j * j) for k, j in jac.items()}

            return f

        def f(params: Params, obs: Any, mask: Tensor | None, action: Tensor) -> Params:
            g = grad(lambda p: log_pi(p, obs, mask).gather(0, action.reshape(1)).squeeze(0))(params)
            return {k: v * v for k, v in g.items()}

        return f

    if estimator == "expected":

        def outputs(params: Params, obs: Any) -> tuple[Tensor, Tensor]:
            return _gaussian(model_fn(params, _unsqueeze(obs)))

        def f(params: Params, obs: Any, _mask: Any, _action: Tensor) -> Params:
            jm, js = jacrev(outputs)(params, obs)  # each {name: [K, *shape]}
            _mean, log_std = outputs(params, obs)
            inv_var = torch.exp(-2.0 * log_std.detach())
            return {
                k: torch.einsum("k,k...->...", inv_var, jm[k] * jm[k]) + 2.0 * (js[k] * js[k]).sum(0) for k in jm
            }

        return f

    def log_prob(params: Params, obs: Any, action: Tensor) -> Tensor:
        mean, log_std = _gaussian(model_fn(params, _unsqueeze(obs)))
        z = (action - mean) * torch.exp(-log_std)
        return (-0.5 * z * z - log_std).sum()  # constant -0.5 log(2 pi) dropped: no gradient

    def f(params: Params, obs: Any, _mask: Any, action: Tensor) -> Params:
        g = grad(log_prob)(params, obs, action)
        return {k: v * v for k, v in g.items()}

    return f


def check_options(policy: str, estimator: str, normalise: str | None) -> None:
    """Refuse an unknown ``policy``, ``estimator`` or ``normalise`` (ValueError naming the valid ones)."""
    if policy not in POLICIES:
        raise ValueError(f"unknown policy {policy!r}; valid: {', '.join(POLICIES)}")
    if estimator not in ESTIMATORS:
        raise ValueError(f"unknown estimator {estimator!r}; valid: {', '.join(ESTIMATORS)}")
    if normalise is not None and normalise not in NORMALISATIONS:
        raise ValueError(f"unknown normalise {normalise!r}; valid: None, {', '.join(NORMALISATIONS)}")


def _sample_actions(
    model_fn: ModelFn, params: Params, obs: Any, mask: Tensor | None, policy: str, n: int, gen: torch.Generator | None
) -> Tensor:
    """Draw ``n`` actions per state from the current policy without gradients: [B, n] or [B, n, K]."""
    with torch.no_grad():
        out = model_fn(params, obs)
        if policy == "categorical":
            probs = categorical_probs(out, mask)
            return torch.multinomial(probs, n, replacement=True, generator=gen)
        mean, log_std = out
        std = torch.exp(log_std).expand_as(mean)
        eps = torch.randn((mean.shape[0], n, mean.shape[1]), generator=gen, dtype=mean.dtype, device=mean.device)
        return mean.unsqueeze(1) + std.unsqueeze(1) * eps


def diagonal_fisher(
    model_fn: ModelFn,
    params: Mapping[str, Tensor],
    batches: Iterable[Any],
    *,
    policy: str = "categorical",
    estimator: str = "expected",
    num_states: int | None = None,
    action_samples: int = 1,
    normalise: str | None = None,
    vectorise: bool = True,
    chunk_size: int | None = None,
    generator: torch.Generator | None = None,
) -> Params:
    """Estimate the true diagonal Fisher of the policy, E_s E_{a~pi} [(d log pi(a|s) / d theta)^2].

    ``batches`` yields state batches from the task's recent data: a tensor obs [B, ...], a mapping of
    obs tensors, or a mapping ``{"obs": ..., "action_mask": bool [B, A]}``. At most ``num_states`` states
    are used (all if None); the result is their mean (a dict shaped like ``params``, detached). See the
    module docstring for ``policy`` and ``estimator``; ``action_samples`` is the number of a ~ pi per
    state for "sampled" (drawn with ``generator``, which must live on the observations' device).

    ``vectorise=True`` computes per-state gradients with ``torch.func.vmap`` (``chunk_size`` states at a
    time, to bound memory: "expected" holds A gradients per state); ``False`` loops over states, the
    slow reference path.

    ``normalise``: None (Table S1, "Normalize Fisher: No"); ``"max"`` divides every tensor by the global
    maximum over all entries, so F is in [0, 1] and lambda becomes scale-free; ``"norm"`` divides each
    tensor by its own L2 norm, which is what CORA's ``normalize_fisher_method="full"`` does. An all-zero
    Fisher is returned unchanged.
    """
    check_options(policy, estimator, normalise)
    if action_samples < 1:
        raise ValueError(f"action_samples must be >= 1, got {action_samples}")
    p = {k: v.detach() for k, v in params.items()}
    f = _per_state_fisher_fn(model_fn, policy, estimator)
    total = {k: torch.zeros_like(v) for k, v in p.items()}
    count = 0
    for batch in batches:
        if num_states is not None and count >= num_states:
            break
        obs, mask = _split_batch(batch)
        b = _batch_size(obs)
        if num_states is not None:
            b = min(b, num_states - count)
            obs = _index(obs, slice(0, b))
            mask = None if mask is None else mask[:b]
        if mask is not None and policy != "categorical":
            raise ValueError("an action_mask is only meaningful for the categorical policy")
        if estimator == "sampled":
            # One (state, action) pair per sample, all in one vectorised pass; each pair weighs 1 / n.
            actions = _sample_actions(model_fn, p, obs, mask, policy, action_samples, generator)
            actions = actions.reshape(b * action_samples, *actions.shape[2:])
            obs_rep = _repeat(obs, action_samples)
            mask_rep = None if mask is None else mask.repeat_interleave(action_samples, dim=0)
            contrib = _sum_over_states(f, p, obs_rep, mask_rep, actions, b * action_samples, vectorise, chunk_size)
            contrib = {k: v / action_samples for k, v in contrib.items()}
        else:
            actions = torch.zeros(b, dtype=torch.long, device=_device(obs))  # unused placeholder
            contrib = _sum_over_states(f, p, obs, mask, actions, b, vectorise, chunk_size)
        for k in total:
            total[k] += contrib[k]
        count += b
    if count == 0:
        raise ValueError("diagonal_fisher needs at least one state; batches was empty")
    fisher = {k: v / count for k, v in total.items()}
    return _normalise(fisher, normalise)


def _sum_over_states(
    f: Callable[..., Params],
    params: Params,
    obs: Any,
    mask: Tensor | None,
    actions: Tensor,
    b: int,
    vectorise: bool,
    chunk_size: int | None,
) -> Params:
    """Sum the per-state Fisher contributions of ``b`` states, vectorised or in a plain loop."""
    if vectorise:
        in_dims = (None, 0, None if mask is None else 0, 0)
        per_state = vmap(f, in_dims=in_dims, chunk_size=chunk_size)(params, obs, mask, actions)
        return {k: v.sum(0) for k, v in per_state.items()}
    out = {k: torch.zeros_like(v) for k, v in params.items()}
    for i in range(b):
        obs_i = obs[i] if isinstance(obs, Tensor) else {k: v[i] for k, v in obs.items()}
        c = f(params, obs_i, None if mask is None else mask[i], actions[i])
        for k in out:
            out[k] += c[k]
    return out


def _normalise(fisher: Params, how: str | None) -> Params:
    """Apply the ``normalise`` option of :func:`diagonal_fisher`."""
    if how is None:
        return fisher
    if how == "max":
        peak = max((float(v.max()) for v in fisher.values() if v.numel()), default=0.0)
        return fisher if peak == 0.0 else {k: v / peak for k, v in fisher.items()}
    return {k: v / n if (n := torch.linalg.vector_norm(v)) > 0 else v for k, v in fisher.items()}
