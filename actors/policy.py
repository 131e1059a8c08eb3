"""The actor's CPU copy of the policy: build from an assignment, load published weights, act.

A recurrent policy (``model.core``) keeps one core state per environment: :meth:`ActorPolicy.act` steps
it, :meth:`ActorPolicy.episodes_ended` zeroes the rows whose episode just ended (the vector env's next
observation there is a new episode's first), and :meth:`ActorPolicy.core_state` is what an unroll sends
as its initial state. New weights do not reset it (the learner re-runs from the state that was sent).
"""
from __future__ import annotations

import warnings
from typing import Any, Mapping, Optional, Union

import numpy as np
import torch

from actors.envs.tasks import spaces_from_meta
from learner.models.distributions import categorical_log_probs, gaussian_log_prob, gaussian_sample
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
        self.state: Optional[dict[str, torch.Tensor]] = None  # the core's state per environment (recurrent only)

    def set_mask(self, mask: Optional[np.ndarray]) -> None:
        """Use the task's legal-action mask ``[A]`` (``None``: every action legal)."""
        self.mask = None if mask is None else torch.as_tensor(np.asarray(mask, dtype=bool))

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
        if not self.model.recurrent:
            return None
        if self.state is None or next(iter(self.state.values())).shape[0] != num_envs:
            self.begin(num_envs)
        assert self.state is not None
        return {k: v.numpy().astype(np.float32, copy=True) for k, v in self.state.items()}

    def begin(self, num_envs: int) -> None:
        """Zero the state of ``num_envs`` environments (their first episodes start now)."""
        self.state = self.model.initial_state(num_envs) if self.model.recurrent else None

    def episodes_ended(self, ended: np.ndarray) -> None:
        """Zero the state of the environments whose episode ended at this step (terminated | truncated):
        the vector env's next observation there starts a new episode."""
        if self.state is not None and np.any(ended):
            self.state = reset_ended(self.state, np.asarray(ended, dtype=bool))

    def _forward(self, obs: torch.Tensor) -> Any:
        if self.model.recurrent and (self.state is None or next(iter(self.state.values())).shape[0] != obs.shape[0]):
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
        if self.model.head == "categorical":
            # one masked log-softmax serves sampling, the log-probability and the probabilities
            # (the same arithmetic as learner.models.distributions, which the tests hold it to)
            log_probs = categorical_log_probs(out.policy, self.mask)
            probs = log_probs.exp()
            mask = _greedy_mask(greedy, obs.shape[0])
            if mask is True:
                a = log_probs.argmax(-1)
            else:
                a = torch.multinomial(probs, 1, generator=self.generator).squeeze(-1)
                if isinstance(mask, torch.Tensor):
                    a = torch.where(mask, log_probs.argmax(-1), a)
            logp = log_probs.gather(-1, a.unsqueeze(-1)).squeeze(-1)
            return a.numpy().astype(np.int64), logp.numpy().astype(np.float32), probs.numpy()
        mask = _greedy_mask(greedy, obs.shape[0])
        a = out.policy if mask is True else gaussian_sample(out.policy, out.log_std, generator=self.generator)
        if isinstance(mask, torch.Tensor):
            a = torch.where(mask.unsqueeze(-1), out.policy, a)
        logp = gaussian_log_prob(out.policy, out.log_std, a)
        return a.numpy().astype(np.float32), logp.numpy().astype(np.float32), out.policy.numpy()


def _greedy_mask(greedy: Union[bool, np.ndarray], n: int) -> Union[bool, torch.Tensor]:
    """``act``'s ``greedy`` as True / False (every environment alike) or a ``[n]`` bool tensor."""
    if isinstance(greedy, (bool, np.bool_)):
        return bool(greedy)
    m = np.asarray(greedy, dtype=bool).reshape(-1)
    if m.shape[0] != n:
        raise ValueError(f"greedy mask has {m.shape[0]} entries for {n} environments")
    return bool(m[0]) if m.all() or not m.any() else torch.from_numpy(m.copy())
