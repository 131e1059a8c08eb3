"""The diagonal Fisher of a recurrent policy, over stored sequence windows.

A recurrent policy's action distribution at step t depends on the whole episode so far through its core
state, so "a state" of the Fisher is a step of a stored window: a column of a training unroll (its T
observations the policy acted on, the episode starts inside it, and the core state the actor sent for
its start; :class:`learner.algo.continual.StateBuffer` keeps them). Each window is re-run from its
stored initial state with the current parameters, zeroing the state at episode starts as the actor did;
the gradient of log pi(a | s_t) flows through the core over the window's earlier steps (the stored
initial state is a constant: it came from the actor, computed with older parameters). Every step of
every window is one state, so the Fisher is the mean over ``N * T`` (window, step) pairs and the count
reported is exactly that.

Estimators as in :mod:`learner.algo.fisher`: ``"expected"`` sums over the actions weighted by pi
(categorical) or uses the Gaussian's closed form; ``"sampled"`` draws one action per step. The
per-step gradients of one window come from one ``jacrev`` over its ``[T, A]`` (or ``[T]``) outputs, so
a window costs about as much memory as T states of the feed-forward Fisher.
"""
from __future__ import annotations

from typing import Any, Mapping, Optional

import torch
from torch import Tensor, nn
from torch.func import functional_call, jacrev

from learner.algo.fisher import Params, _normalise, check_options
from learner.models.distributions import categorical_log_probs


class _Sequence(nn.Module):
    """``forward(obs [T, 1, ...], starts [T, 1], state)`` -> ``(policy [T, A], log_std)`` of one window."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, obs: Tensor, starts: Tensor, state: Mapping[str, Tensor]) -> tuple[Tensor, Any]:
        out, _ = self.model.forward_sequence(obs, starts, state)
        log_std = out.log_std
        if log_std is not None and log_std.dim() > 1:
            log_std = log_std[:, 0]
        return out.policy[:, 0], log_std


def sequence_fisher(model: nn.Module, params: Mapping[str, Tensor], windows: Mapping[str, Any], *,
                    policy: str = "categorical", estimator: str = "expected", normalise: Optional[str] = None,
                    generator: Optional[torch.Generator] = None) -> tuple[Params, int]:
    """The diagonal Fisher of recurrent ``model`` at ``params`` over ``windows``; returns it and the
    number of states (window steps) it averages.

    ``windows``: ``obs [N, T, ...]``, ``starts [N, T]`` bool, ``state {name: [N, ...]}`` (the core state
    before each window's first step) and optionally ``action_mask [N, A]`` bool (categorical).
    """
    check_options(policy, estimator, normalise)
    obs, starts, state = windows["obs"], windows["starts"].bool(), windows["state"]
    mask = windows.get("action_mask")
    N, T = int(obs.shape[0]), int(obs.shape[1])
    if N == 0 or T == 0:
        raise ValueError("sequence_fisher needs at least one window of at least one step")
    wrapper = _Sequence(model)
    p = {k: v.detach() for k, v in params.items()}
    total = {k: torch.zeros_like(v) for k, v in p.items()}
    for i in range(N):
        args = (obs[i].unsqueeze(1), starts[i].unsqueeze(1), {k: v[i].unsqueeze(0) for k, v in state.items()})
        m = None if mask is None else mask[i]

        def outputs(q: Params) -> tuple[Tensor, Any]:
            return functional_call(wrapper, {"model." + k: v for k, v in q.items()}, args)

        contrib = _window_fisher(outputs, p, m, policy, estimator, generator)
        for k in total:
            total[k] += contrib[k]
    count = N * T
    return _normalise({k: v / count for k, v in total.items()}, normalise), count


def _window_fisher(outputs: Any, p: Params, mask: Optional[Tensor], policy: str, estimator: str,
                   generator: Optional[torch.Generator]) -> Params:
    """Sum over one window's T steps of the per-state Fisher contributions."""
    if policy == "categorical":
        def log_probs(q: Params) -> Tensor:
            return categorical_log_probs(outputs(q)[0], mask)  # [T, A]

        with torch.no_grad():
            lp = log_probs(p)
        if estimator == "expected":
            jac = jacrev(log_probs)(p)  # {name: [T, A, *shape]}
            probs = lp.exp()
            return {k: torch.einsum("ta,ta...->...", probs, j * j) for k, j in jac.items()}
        actions = torch.multinomial(lp.exp(), 1, replacement=True, generator=generator)  # [T, 1]
        jac = jacrev(lambda q: log_probs(q).gather(-1, actions).squeeze(-1))(p)  # {name: [T, *shape]}
        return {k: (j * j).sum(0) for k, j in jac.items()}

    def gaussian(q: Params) -> tuple[Tensor, Tensor]:
        mean, log_std = outputs(q)
        return mean, log_std.expand_as(mean)

    with torch.no_grad():
        mean, log_std = gaussian(p)
    if estimator == "expected":
        jm, js = jacrev(gaussian)(p)  # each {name: [T, K, *shape]}
        inv_var = torch.exp(-2.0 * log_std)
        return {k: torch.einsum("tk,tk...->...", inv_var, jm[k] * jm[k]) + 2.0 * (js[k] * js[k]).sum((0, 1))
                for k in jm}
    eps = torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)
    action = mean + torch.exp(log_std) * eps

    def log_prob(q: Params) -> Tensor:
        mu, ls = gaussian(q)
        z = (action - mu) * torch.exp(-ls)
        return (-0.5 * z * z - ls).sum(-1)  # [T]

    jac = jacrev(log_prob)(p)
    return {k: (j * j).sum(0) for k, j in jac.items()}
