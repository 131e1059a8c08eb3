"""The actor's CPU copy of the policy: build from an assignment, load published weights, act."""
from __future__ import annotations

import warnings
from typing import Any, Mapping, Optional

import numpy as np
import torch

from actors.envs.tasks import spaces_from_meta
from learner.models.distributions import categorical_log_probs, gaussian_log_prob, gaussian_sample
from learner.models import build_model
from learner.models.base import ActorCritic


class ActorPolicy:
    """Batched action selection with a legal-action mask (categorical) or a diagonal Gaussian."""

    def __init__(self, model_cfg: Mapping[str, Any], spaces: Mapping[str, Any], seed: int) -> None:
        obs_space, action_space = spaces_from_meta(spaces)
        self.model: ActorCritic = build_model(dict(model_cfg), obs_space, action_space)
        self.model.eval()
        self.version = -1
        self.generator = torch.Generator().manual_seed(int(seed))
        self.mask: Optional[torch.Tensor] = None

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

    @torch.inference_mode()
    def act(self, obs: np.ndarray, greedy: bool = False) -> tuple[np.ndarray, np.ndarray, Optional[np.ndarray]]:
        """Choose actions for a batch of observations (``greedy``: the most likely legal action / the mean).

        Returns:
            ``(actions, log_probs, action_outputs)``: union action indices ``[E]`` int64 (or
            continuous actions ``[E, A]`` float32), their log-probabilities ``[E]`` float32, and the
            per-step action output used by the smoothness reward (probabilities or means).
        """
        out = self.model(torch.from_numpy(obs))
        if self.model.head == "categorical":
            # one masked log-softmax serves sampling, the log-probability and the probabilities
            # (the same arithmetic as learner.models.distributions, which the tests hold it to)
            log_probs = categorical_log_probs(out.policy, self.mask)
            probs = log_probs.exp()
            if greedy:
                a = log_probs.argmax(-1)
            else:
                a = torch.multinomial(probs, 1, generator=self.generator).squeeze(-1)
            logp = log_probs.gather(-1, a.unsqueeze(-1)).squeeze(-1)
            return a.numpy().astype(np.int64), logp.numpy().astype(np.float32), probs.numpy()
        a = out.policy if greedy else gaussian_sample(out.policy, out.log_std, generator=self.generator)
        logp = gaussian_log_prob(out.policy, out.log_std, a)
        return a.numpy().astype(np.float32), logp.numpy().astype(np.float32), out.policy.numpy()
