"""Elastic weight consolidation for the learner (Kirkpatrick et al. 2017; online: Schwarz et al. 2018).

Two pure pieces and a small container:

- :func:`diagonal_fisher` estimates the TRUE diagonal Fisher of the policy,
  F_i = E_s E_{a~pi(.|s)} [ (d/dtheta_i log pi(a|s))^2 ], from per-state gradients (not the squared
  gradient of a batch loss, which is what CORA's EWC uses: it squares the gradient of the batch's
  pg + baseline loss, mixing states and the value head).
- :class:`EWCState` holds consolidated snapshots (Fisher, theta*, task, steps) and a running online one.
- :func:`ewc_penalty` is lam / 2 * sum_tasks sum_i F_i (theta_i - theta*_i)^2.

Policies (``model_fn(params, obs) -> outputs``, called on a batch of one state under ``torch.func``):
- ``"categorical"``: outputs are logits [B, A]; an optional boolean legal-action mask [B, A] gives illegal
  actions probability exactly zero, so they add nothing to the Fisher.
- ``"gaussian"``: outputs are ``(mean [B, K], log_std [B, K] or [K])`` of a diagonal Gaussian.

Estimators:
- ``"expected"``: exact inner expectation. Categorical: sum_a pi(a|s) g_a^2 with one gradient per action
  (A backward passes per state, fine for small action sets). Gaussian: the Gaussian's Fisher in
  (mean, log_std) is diagonal, diag(1 / sigma^2, 2) per dimension, so
  F_i = sum_k (d mean_k / d theta_i)^2 / sigma_k^2 + 2 (d log_std_k / d theta_i)^2 exactly.
- ``"sampled"``: ``action_samples`` actions a ~ pi(.|s) per state, averaging g_a^2 (unbiased).
The outer expectation over s is the mean over the states given (``num_states`` caps how many).

Parameters absent from a snapshot (for example DPNet branches added by growth after it was taken)
contribute zero to the penalty: no Fisher was estimated for them, so they are free to move. A parameter
present in both with a different shape is an error.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor
from torch.func import grad, jacrev, vmap

Params = dict[str, Tensor]
ModelFn = Callable[[Mapping[str, Tensor], Any], Any]
"""``model_fn(params, obs)``: logits [B, A] (categorical) or ``(mean, log_std)`` (gaussian)."""

POLICIES = ("categorical", "gaussian")
ESTIMATORS = ("expected", "sampled")
NORMALISATIONS = ("max", "norm")
STATE_FORMAT_VERSION = 1


# --------------------------------------------------------------------------------------------- Fisher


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


def _masked_log_softmax(logits: Tensor, mask: Tensor | None) -> Tensor:
    """Log-probabilities with illegal actions at a huge negative log-probability (probability 0)."""
    if mask is not None:
        logits = torch.where(mask, logits, torch.finfo(logits.dtype).min)
    return torch.log_softmax(logits, dim=-1)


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
            return _masked_log_softmax(model_fn(params, _unsqueeze(obs))[0], mask)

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


def _sample_actions(
    model_fn: ModelFn, params: Params, obs: Any, mask: Tensor | None, policy: str, n: int, gen: torch.Generator | None
) -> Tensor:
    """Draw ``n`` actions per state from the current policy without gradients: [B, n] or [B, n, K]."""
    with torch.no_grad():
        out = model_fn(params, obs)
        if policy == "categorical":
            probs = _masked_log_softmax(out, mask).exp()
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
    if policy not in POLICIES:
        raise ValueError(f"unknown policy {policy!r}; valid: {', '.join(POLICIES)}")
    if estimator not in ESTIMATORS:
        raise ValueError(f"unknown estimator {estimator!r}; valid: {', '.join(ESTIMATORS)}")
    if normalise is not None and normalise not in NORMALISATIONS:
        raise ValueError(f"unknown normalise {normalise!r}; valid: None, {', '.join(NORMALISATIONS)}")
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


# -------------------------------------------------------------------------------------- state, penalty


@dataclass(frozen=True)
class EWCSnapshot:
    """One consolidation point: Fisher and parameters theta* after ``steps`` steps on ``task``."""

    fisher: dict[str, Tensor]
    theta_star: dict[str, Tensor]
    task: str
    steps: int


def _detached(d: Mapping[str, Tensor]) -> dict[str, Tensor]:
    """Return a detached copy of a tensor dict (snapshots must not alias live parameters)."""
    return {k: v.detach().clone() for k, v in d.items()}


class EWCState:
    """Consolidated EWC snapshots, one per finished task, plus the running online-EWC snapshot.

    :meth:`add` appends a snapshot (multi-task EWC, penalty summed over tasks) and folds it into the
    online snapshot (Schwarz et al. 2018): F_online = gamma * F_online + F_new, theta*_online = the newest
    theta* (parameters only in the older snapshot keep their decayed Fisher and their old theta*).
    Schwarz et al. also scale the stored Fisher by gamma inside the penalty; we do not, which is the same
    as using lambda * gamma. With ``keep_snapshots=False`` only the online snapshot is kept (memory of
    one Fisher and one theta* instead of one per task).
    """

    def __init__(self, gamma: float = 1.0, keep_snapshots: bool = True) -> None:
        """Create an empty state; ``gamma`` in [0, 1] is online EWC's decay of the old Fisher."""
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma}")
        self.gamma = float(gamma)
        self.keep_snapshots = keep_snapshots
        self.snapshots: list[EWCSnapshot] = []
        self.online: EWCSnapshot | None = None

    def add(self, fisher: Mapping[str, Tensor], theta_star: Mapping[str, Tensor], task: str, steps: int) -> None:
        """Consolidate a finished task: store its Fisher and theta* and update the online snapshot."""
        missing = sorted(set(fisher) - set(theta_star))
        if missing:
            raise ValueError(f"theta_star lacks parameters that have a Fisher: {missing}")
        snap = EWCSnapshot(_detached(fisher), _detached({k: theta_star[k] for k in fisher}), task, int(steps))
        if self.keep_snapshots:
            self.snapshots.append(snap)
        if self.online is None:
            self.online = EWCSnapshot(_detached(snap.fisher), _detached(snap.theta_star), task, snap.steps)
            return
        old = self.online
        new_f = {k: self.gamma * v for k, v in old.fisher.items()}
        new_t = dict(old.theta_star)
        for k, v in snap.fisher.items():
            if k in new_f and new_f[k].shape != v.shape:
                raise ValueError(f"parameter {k!r} changed shape from {tuple(new_f[k].shape)} to {tuple(v.shape)}")
            new_f[k] = new_f[k] + v if k in new_f else v.clone()
            new_t[k] = snap.theta_star[k].clone()
        self.online = EWCSnapshot(new_f, new_t, task, old.steps + snap.steps)

    def state_dict(self) -> dict[str, Any]:
        """Return a checkpointable dict of tensors, strings and numbers (loads with weights_only=True)."""

        def snap(s: EWCSnapshot) -> dict[str, Any]:
            return {"fisher": dict(s.fisher), "theta_star": dict(s.theta_star), "task": s.task, "steps": s.steps}

        return {
            "format_version": STATE_FORMAT_VERSION,
            "gamma": self.gamma,
            "keep_snapshots": self.keep_snapshots,
            "snapshots": [snap(s) for s in self.snapshots],
            "online": None if self.online is None else snap(self.online),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore from :meth:`state_dict` output, replacing the current contents."""
        if state.get("format_version") != STATE_FORMAT_VERSION:
            raise ValueError(
                f"EWC state format_version {state.get('format_version')!r} is not {STATE_FORMAT_VERSION}"
            )

        def snap(d: Mapping[str, Any]) -> EWCSnapshot:
            return EWCSnapshot(_detached(d["fisher"]), _detached(d["theta_star"]), str(d["task"]), int(d["steps"]))

        self.gamma = float(state["gamma"])
        self.keep_snapshots = bool(state["keep_snapshots"])
        self.snapshots = [snap(s) for s in state["snapshots"]]
        self.online = None if state["online"] is None else snap(state["online"])


def _snapshot_penalty(params: Mapping[str, Tensor], snap: EWCSnapshot) -> Tensor | None:
    """Return sum_i F_i (theta_i - theta*_i)^2 over the parameters present in both, or None if none."""
    total: Tensor | None = None
    for k, f in snap.fisher.items():
        if k not in params:
            continue
        p = params[k]
        if p.shape != f.shape:
            raise ValueError(f"parameter {k!r} has shape {tuple(p.shape)} but its snapshot has {tuple(f.shape)}")
        f = f.to(device=p.device, dtype=p.dtype)
        t = snap.theta_star[k].to(device=p.device, dtype=p.dtype)
        term = (f * (p - t) ** 2).sum()
        total = term if total is None else total + term
    return total


def ewc_penalty(params: Mapping[str, Tensor], state: EWCState, lam: float, online: bool = False) -> Tensor:
    """Return lam / 2 * sum_snapshots sum_i F_i (theta_i - theta*_i)^2, differentiable in ``params``.

    ``online=False`` sums over all stored task snapshots (Kirkpatrick et al.); ``online=True`` uses the
    single running snapshot (Schwarz et al.). Parameters missing from a snapshot, and snapshot entries
    missing from ``params``, contribute zero. With nothing consolidated yet the penalty is a zero scalar.
    Whether the penalty is active yet (e.g. a minimum number of steps on the current task) is the
    caller's decision.
    """
    if online:
        snaps = [] if state.online is None else [state.online]
    else:
        if not state.keep_snapshots and state.online is not None:
            raise ValueError("this EWCState keeps only the online snapshot; call ewc_penalty with online=True")
        snaps = state.snapshots
    ref = next(iter(params.values()), None)
    zero = torch.zeros((), dtype=ref.dtype if ref is not None else torch.float32,
                       device=ref.device if ref is not None else None)
    total = zero
    for s in snaps:
        term = _snapshot_penalty(params, s)
        if term is not None:
            total = total + term
    return 0.5 * lam * total
