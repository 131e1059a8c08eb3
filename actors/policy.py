"""The actor's CPU copy of the policy: build from an assignment, load published weights, act.

A recurrent policy (``model.core``) keeps one core state per environment: :meth:`ActorPolicy.act` steps
it, :meth:`ActorPolicy.episodes_ended` zeroes the rows whose episode just ended (the vector env's next
observation there is a new episode's first), and :meth:`ActorPolicy.core_state` is what an unroll sends
as its initial state. New weights do not reset it (the learner re-runs from the state that was sent).

:meth:`ActorPolicy.act` runs once per environment step, so it does no work a step does not need: the
observations go to the model as they are (``torch.from_numpy``, no copy; the model's own input adapter
converts them), a feed-forward model is called directly, the legal-action mask is inverted once when it
is set, the categorical head is sampled with one masked log-softmax (no distribution objects, no argmax
unless asked to be greedy; ``torch.multinomial``'s own draw without its argument checks), and the results come back as views of fresh tensors rather than copies. The
arithmetic is that of :mod:`learner.models.distributions`, op for op, so the actions, log-probabilities
and probabilities are bitwise those of the straightforward path (``tests/actors/test_policy.py`` keeps it
as the reference).
"""
from __future__ import annotations

import warnings
from typing import Any, Mapping, Optional, Union

import numpy as np
import torch

from actors.envs.tasks import spaces_from_meta
from learner.models.distributions import gaussian_log_prob, gaussian_sample
from learner.models import build_model
from learner.models.base import ActorCritic
from learner.models.core import reset_ended, step_once


class ActorPolicy:
    """Batched action selection with a legal-action mask (categorical) or a diagonal Gaussian."""

    def __init__(self, model_cfg: Mapping[str, Any], spaces: Mapping[str, Any], seed: int) -> None:
        obs_space, action_space = spaces_from_meta(spaces)
        self.model: ActorCritic = build_model(dict(model_cfg), obs_space, action_space)
        self.model.eval()
        self.version = -1
        self.generator = torch.Generator().manual_seed(int(seed))
        self.mask: Optional[torch.Tensor] = None
        self._illegal: Optional[torch.Tensor] = None  # ~mask, made once (None: every action legal)
        self._recurrent = self.model.recurrent  # fixed for the model's life (a grown model is a new policy)
        self.state: Optional[dict[str, torch.Tensor]] = None  # the core's state per environment (recurrent only)

    def set_mask(self, mask: Optional[np.ndarray]) -> None:
        """Use the task's legal-action mask ``[A]``, or one per environment ``[E, A]`` (environments of
        several tasks in one batch: :mod:`actors.eval_group`); ``None``: every action legal.

        Raises:
            ValueError: if the mask is not one flag per action of the model's head.
        """
        if mask is None:
            self.mask = self._illegal = None
            return
        m = torch.as_tensor(np.asarray(mask, dtype=bool))
        if self.model.head == "categorical" and (m.dim() not in (1, 2) or m.shape[-1] != self.model.num_actions):
            raise ValueError(f"mask: expected {self.model.num_actions} legal-action flags (per environment or "
                             f"for all), got shape {tuple(m.shape)}")
        self.mask, self._illegal = m, ~m

    def keep_rows(self, rows: np.ndarray) -> None:
        """Keep only these environments (indices into the current batch, in order): the core state's rows
        and a per-environment mask's; the next ``act`` gets their observations alone."""
        idx = torch.as_tensor(np.asarray(rows, dtype=np.int64))
        if self.state is not None:
            self.state = {k: v.index_select(0, idx) for k, v in self.state.items()}
        if self.mask is not None and self.mask.dim() == 2:
            self.set_mask(self.mask.index_select(0, idx).numpy())

    def load(self, arrays: Mapping[str, np.ndarray], version: int) -> None:
        """Copy published weights into the model (the names and shapes must match exactly)."""
        state = self.model.state_dict()
        missing = set(state) - set(arrays)
        extra = set(arrays) - set(state)
        if missing or extra:
            raise ValueError(f"published parameters do not fit the model: missing {sorted(missing)[:3]}, "
                             f"unexpected {sorted(extra)[:3]}")
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # from_numpy of read-only frames: we only read them
            for k, t in state.items():
                src = torch.from_numpy(arrays[k])
                if src.shape != t.shape:
                    raise ValueError(f"published parameter {k} has shape {tuple(src.shape)}, model {tuple(t.shape)}")
                t.copy_(src)
        self.version = int(version)

    # -- the recurrent core's state, one row per environment (learner.models.core) --------------------
    def core_state(self, num_envs: int) -> Optional[dict[str, np.ndarray]]:
        """The core state of the ``num_envs`` environments before their next observation, ``{name: [E, ...]}``
        float32 copies (what an unroll sends as its initial state; zeros before the first step), or None
        for a feed-forward model."""
        if not self._recurrent:
            return None
        if self.state is None or next(iter(self.state.values())).shape[0] != num_envs:
            self.begin(num_envs)
        assert self.state is not None
        return {k: v.numpy().astype(np.float32, copy=True) for k, v in self.state.items()}

    def begin(self, num_envs: int) -> None:
        """Zero the state of ``num_envs`` environments (their first episodes start now)."""
        self.state = self.model.initial_state(num_envs) if self._recurrent else None

    def episodes_ended(self, ended: np.ndarray) -> None:
        """Zero the state of the environments whose episode ended at this step (terminated | truncated):
        the vector env's next observation there starts a new episode."""
        if self.state is not None and np.any(ended):
            self.state = reset_ended(self.state, np.asarray(ended, dtype=bool))

    def _forward(self, obs: torch.Tensor) -> Any:
        if not self._recurrent:
            return self.model(obs)  # what step_once does for a feed-forward model, one call less
        if self.state is None or next(iter(self.state.values())).shape[0] != obs.shape[0]:
            self.begin(obs.shape[0])
        out, self.state = step_once(self.model, obs, self.state)
        return out

    @torch.inference_mode()
    def act(self, obs: np.ndarray, greedy: Union[bool, np.ndarray] = False
            ) -> tuple[np.ndarray, np.ndarray, Optional[np.ndarray]]:
        """Choose actions for a batch of observations (``greedy``: the most likely legal action / the mean;
        a ``[E]`` bool mask: greedily in those environments, sampled in the others, in one forward).

        A recurrent model steps its core from the current state (:meth:`core_state`) and keeps the state
        it leaves; call :meth:`episodes_ended` after the environment step.

        Returns:
            ``(actions, log_probs, action_outputs)``: union action indices ``[E]`` int64 (or
            continuous actions ``[E, A]`` float32), their log-probabilities ``[E]`` float32, and the
            per-step action output used by the smoothness reward (probabilities or means).
        """
        out = self._forward(torch.from_numpy(obs))
        mask = False if greedy is False else _greedy_mask(greedy, obs.shape[0])
        if self.model.head == "categorical":
            # one masked log-softmax serves sampling, the log-probability and the probabilities: the
            # arithmetic of learner.models.distributions.categorical_log_probs (masked_logits), op for op
            logits = out.policy
            if self._illegal is not None:
                logits = logits.masked_fill(self._illegal, torch.finfo(logits.dtype).min)
            log_probs = torch.log_softmax(logits, dim=-1)
            probs = log_probs.exp()
            if mask is True:
                a = log_probs.argmax(-1, keepdim=True)
            else:
                a = _multinomial1(probs, self.generator)  # [E, 1]
                if isinstance(mask, torch.Tensor):
                    a = torch.where(mask.unsqueeze(-1), log_probs.argmax(-1, keepdim=True), a)
            logp = log_probs.gather(-1, a).squeeze(-1)
            return a.squeeze(-1).numpy(), _f32(logp), probs.numpy()
        a = out.policy if mask is True else gaussian_sample(out.policy, out.log_std, generator=self.generator)
        if isinstance(mask, torch.Tensor):
            a = torch.where(mask.unsqueeze(-1), out.policy, a)
        logp = gaussian_log_prob(out.policy, out.log_std, a)
        return _f32(a), _f32(logp), out.policy.numpy()


def _multinomial1(probs: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """``torch.multinomial(probs, 1, generator=generator)`` ``[N, 1]`` without its argument checks (four
    reductions and two ``item()`` calls, half its cost here): the same draw, because for one sample torch
    itself draws ``q ~ Exp(1)`` with ``exponential_`` on the generator and takes ``argmax(probs / q)``
    (``aten/native/Distributions.cpp``; ``tests/actors/test_policy.py`` holds the two equal bitwise, the
    generator's state included). ``probs`` come from a softmax: finite, non-negative, each row summing to 1."""
    q = torch.empty_like(probs).exponential_(1, generator=generator)
    torch.div(probs, q, out=q)
    return torch.argmax(q, dim=-1, keepdim=True)


def _f32(t: torch.Tensor) -> np.ndarray:
    """``t`` as a float32 array: a view of a float32 tensor (act's are fresh each call), else a converted copy."""
    return t.numpy() if t.dtype == torch.float32 else t.numpy().astype(np.float32)


def _greedy_mask(greedy: Union[bool, np.ndarray], n: int) -> Union[bool, torch.Tensor]:
    """``act``'s ``greedy`` as True / False (every environment alike) or a ``[n]`` bool tensor."""
    if isinstance(greedy, (bool, np.bool_)):
        return bool(greedy)
    m = np.asarray(greedy, dtype=bool).reshape(-1)
    if m.shape[0] != n:
        raise ValueError(f"greedy mask has {m.shape[0]} entries for {n} environments")
    return bool(m[0]) if m.all() or not m.any() else torch.from_numpy(m.copy())
