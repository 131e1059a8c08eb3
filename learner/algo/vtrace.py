"""V-trace off-policy value targets and policy-gradient advantages (IMPALA, Espeholt et al. 2018, Sec. 4).

Conventions (the same as IMPALA's ``vtrace.py`` and torchbeast):

* Tensors are time-major, ``[T, B, ...]``: any trailing dimensions are allowed as long as every
  ``[T, B, ...]`` argument has the same shape; ``bootstrap_value`` is ``V(x_T)`` with shape ``[B, ...]``.
* ``discounts[t] = gamma * (1 - terminated[t])``: zero where the episode *terminated* at step ``t``, so
  nothing after it leaks into the target.
* Truncation (a time limit) is not termination and is handled by the caller: at a truncated step ``t`` the
  learner folds ``gamma * V(final_obs)`` (detached, from the learner's value network) into ``rewards[t]`` and
  sets ``discounts[t] = 0``. This is exact, not an approximation: ``V(x_{t+1})`` and ``v_{t+1}`` only ever
  enter the recursion multiplied by ``discounts[t]``, so ``vs[t]``, ``pg_advantages[t]`` and everything before
  ``t`` come out exactly as if the unroll had ended at ``t + 1`` with ``bootstrap_value = V(final_obs)``, and
  the zero discount stops the trace from crossing into the next episode.
* Importance weights ``rho_t = pi(a_t|x_t) / mu(a_t|x_t)`` are given as ``log_rhos``. The value target uses
  ``min(clip_rho_threshold, rho_t)`` (IMPALA's rho-bar), the trace coefficients are
  ``c_t = lambda_ * min(1, rho_t)`` (IMPALA's c-bar = 1), and the policy-gradient advantage uses
  ``min(clip_pg_rho_threshold, rho_t)``. A threshold of ``None`` means no clipping.

Everything is computed under ``torch.no_grad()``: the outputs are targets, not differentiable quantities.
"""
from __future__ import annotations

from typing import NamedTuple

import torch


class VTraceReturns(NamedTuple):
    """V-trace outputs, both ``[T, B, ...]`` and without gradient.

    Attributes:
        vs: value targets ``v_s`` for the baseline loss.
        pg_advantages: ``min(clip_pg_rho_threshold, rho_s) * (r_s + discount_s * v_{s+1} - V(x_s))``,
            with ``v_T = bootstrap_value``, for the policy-gradient loss.
    """

    vs: torch.Tensor
    pg_advantages: torch.Tensor


def _check_threshold(name: str, value: float | None) -> None:
    if value is not None and not value > 0:
        raise ValueError(f"{name}: expected a positive number or None, got {value!r}")


def _check_shapes(
    log_rhos: torch.Tensor,
    discounts: torch.Tensor,
    rewards: torch.Tensor,
    values: torch.Tensor,
    bootstrap_value: torch.Tensor,
) -> None:
    if log_rhos.dim() < 2:
        raise ValueError(f"log_rhos: expected time-major [T, B, ...], got shape {tuple(log_rhos.shape)}")
    for name, tensor in (("discounts", discounts), ("rewards", rewards), ("values", values)):
        if tensor.shape != log_rhos.shape:
            raise ValueError(
                f"{name}: expected shape {tuple(log_rhos.shape)} (that of log_rhos), got {tuple(tensor.shape)}"
            )
    if bootstrap_value.shape != log_rhos.shape[1:]:
        raise ValueError(
            f"bootstrap_value: expected shape {tuple(log_rhos.shape[1:])} ([B, ...]), "
            f"got {tuple(bootstrap_value.shape)}"
        )


@torch.no_grad()
def vtrace_from_importance_weights(
    log_rhos: torch.Tensor,
    discounts: torch.Tensor,
    rewards: torch.Tensor,
    values: torch.Tensor,
    bootstrap_value: torch.Tensor,
    clip_rho_threshold: float | None = 1.0,
    clip_pg_rho_threshold: float | None = 1.0,
    lambda_: float = 1.0,
) -> VTraceReturns:
    """V-trace targets and advantages from log importance weights ``log(pi/mu)``.

    Implements IMPALA's backward recursion
    ``v_s - V(x_s) = delta_s + discount_s * c_s * (v_{s+1} - V(x_{s+1}))`` with
    ``delta_s = min(rho_bar, rho_s) * (r_s + discount_s * V(x_{s+1}) - V(x_s))``, one loop step per time step,
    so the cost is O(T) tensor operations over ``[B, ...]``. See the module docstring for the conventions.

    Args:
        log_rhos: ``[T, B, ...]`` log importance weights of the taken actions.
        discounts: ``[T, B, ...]`` ``gamma * (1 - terminated)``.
        rewards: ``[T, B, ...]`` rewards (with truncation bootstraps folded in by the caller).
        values: ``[T, B, ...]`` ``V(x_t)`` under the current (learner) value function.
        bootstrap_value: ``[B, ...]`` ``V(x_T)``.
        clip_rho_threshold: rho-bar for the value targets; ``None`` for no clipping.
        clip_pg_rho_threshold: clipping of rho in the policy-gradient advantage; ``None`` for none.
        lambda_: trace-cutting factor in ``[0, 1]`` multiplying ``c_s`` (1 is IMPALA's V-trace).
    """
    _check_shapes(log_rhos, discounts, rewards, values, bootstrap_value)
    _check_threshold("clip_rho_threshold", clip_rho_threshold)
    _check_threshold("clip_pg_rho_threshold", clip_pg_rho_threshold)
    if not 0.0 <= lambda_ <= 1.0:
        raise ValueError(f"lambda_: expected a number in [0, 1], got {lambda_!r}")

    rhos = torch.exp(log_rhos)
    clipped_rhos = rhos if clip_rho_threshold is None else torch.clamp(rhos, max=clip_rho_threshold)
    cs = lambda_ * torch.clamp(rhos, max=1.0)

    values_t_plus_1 = torch.cat([values[1:], bootstrap_value.unsqueeze(0)], dim=0)
    deltas = clipped_rhos * (rewards + discounts * values_t_plus_1 - values)

    acc = torch.zeros_like(bootstrap_value)
    vs_minus_v_xs = torch.empty_like(values)
    for t in range(values.shape[0] - 1, -1, -1):
        acc = deltas[t] + discounts[t] * cs[t] * acc
        vs_minus_v_xs[t] = acc
    vs = vs_minus_v_xs + values

    vs_t_plus_1 = torch.cat([vs[1:], bootstrap_value.unsqueeze(0)], dim=0)
    clipped_pg_rhos = rhos if clip_pg_rho_threshold is None else torch.clamp(rhos, max=clip_pg_rho_threshold)
    pg_advantages = clipped_pg_rhos * (rewards + discounts * vs_t_plus_1 - values)
    return VTraceReturns(vs=vs, pg_advantages=pg_advantages)


def vtrace_from_log_probs(
    target_log_probs: torch.Tensor,
    behaviour_log_probs: torch.Tensor,
    discounts: torch.Tensor,
    rewards: torch.Tensor,
    values: torch.Tensor,
    bootstrap_value: torch.Tensor,
    clip_rho_threshold: float | None = 1.0,
    clip_pg_rho_threshold: float | None = 1.0,
    lambda_: float = 1.0,
) -> VTraceReturns:
    """V-trace from the taken actions' log-probabilities under the target and behaviour policies.

    A convenience over :func:`vtrace_from_importance_weights` with
    ``log_rhos = target_log_probs - behaviour_log_probs`` (both ``[T, B, ...]``); the log-probabilities are
    detached, so calling this never builds a graph.
    """
    if target_log_probs.shape != behaviour_log_probs.shape:
        raise ValueError(
            f"behaviour_log_probs: expected shape {tuple(target_log_probs.shape)} (that of target_log_probs), "
            f"got {tuple(behaviour_log_probs.shape)}"
        )
    log_rhos = target_log_probs.detach() - behaviour_log_probs.detach()
    return vtrace_from_importance_weights(
        log_rhos,
        discounts,
        rewards,
        values,
        bootstrap_value,
        clip_rho_threshold=clip_rho_threshold,
        clip_pg_rho_threshold=clip_pg_rho_threshold,
        lambda_=lambda_,
    )


__all__ = ["VTraceReturns", "vtrace_from_importance_weights", "vtrace_from_log_probs"]
