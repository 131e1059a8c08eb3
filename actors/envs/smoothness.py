"""Action-smoothness reward of progressive training (Section 3.3, eqs. 5-6).

The reward penalises the policy output's acceleration (second finite difference in time):

    r_smooth,t = -sum_k (a_t,k - 2 a_{t-1,k} + a_{t-2,k})^2

over the K action dimensions, per environment. It is returned unweighted: the caller multiplies it by the
stage weight (alpha_smooth on atomic tasks, epsilon * alpha_smooth on compositional tasks) and adds it to
the task reward, so that the weights live in the curriculum, not here.

What "action" means:
- continuous policies: the policy output (e.g. the Gaussian mean or the action sent to the robot,
  whichever the caller passes; the paper penalises the policy output);
- discrete policies: the vector of the policy's action probabilities pi(.|s_t), shape [E, A]. This
  measures how abruptly the distribution changes and is bounded by 8 per step (see
  :func:`smoothness_penalty`). The alternative, the one-hot vector of the sampled action, penalises every
  change of action (2 for a, a, b; 6 for a, b, c; 8 for a, b, a) and adds exploration's sampling noise to
  the reward; pass one-hot vectors if that is wanted, the arithmetic is the same.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def smoothness_penalty(a_t: ArrayLike, a_tm1: ArrayLike, a_tm2: ArrayLike) -> np.ndarray:
    """Return sum_k (a_t - 2 a_{t-1} + a_{t-2})^2 over the last axis (>= 0; the reward is its negative).

    Inputs broadcast against each other, shape [..., K]; the output has shape [...]. For probability
    vectors the second difference of each component lies in [-2, 2] and its L1 norm is at most 4, so
    the penalty is at most 8.
    """
    acc = np.asarray(a_t, dtype=np.float64) - 2.0 * np.asarray(a_tm1, dtype=np.float64) + np.asarray(
        a_tm2, dtype=np.float64
    )
    return np.sum(acc * acc, axis=-1)


class SmoothnessTracker:
    """Per-environment history of the last two actions, producing r_smooth,t for E environments at once.

    Episode starts: after :meth:`reset` (and at construction) an environment has no past actions. Its
    first two steps of an episode get reward 0, because the second difference needs a_{t-1} and a_{t-2}
    from the same episode; from the third step on the full penalty applies. Actions are never carried
    across an episode boundary.
    """

    def __init__(self, num_envs: int, action_dim: int) -> None:
        """Create an empty history for ``num_envs`` environments with ``action_dim`` action components."""
        if num_envs < 1 or action_dim < 1:
            raise ValueError(f"num_envs and action_dim must be >= 1, got {num_envs} and {action_dim}")
        self.num_envs = num_envs
        self.action_dim = action_dim
        self._prev1 = np.zeros((num_envs, action_dim), dtype=np.float64)  # a_{t-1}
        self._prev2 = np.zeros((num_envs, action_dim), dtype=np.float64)  # a_{t-2}
        self._count = np.zeros(num_envs, dtype=np.int64)  # past actions held in this episode, capped at 2

    def reward(self, actions: ArrayLike) -> np.ndarray:
        """Return r_smooth,t [E] (<= 0) for this step's actions [E, K] and push them into the history."""
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, self.action_dim):
            raise ValueError(f"actions must have shape {(self.num_envs, self.action_dim)}, got {a.shape}")
        r = np.where(self._count >= 2, -smoothness_penalty(a, self._prev1, self._prev2), 0.0)
        self._prev2 = self._prev1
        self._prev1 = a.copy()
        self._count = np.minimum(self._count + 1, 2)
        return r

    def reset(self, env_indices: ArrayLike) -> None:
        """Forget the history of the given environments (indices, or a boolean mask of length E).

        Call it for every environment whose next action is the first of a new episode.
        """
        idx = np.asarray(env_indices)
        if idx.dtype == np.bool_:
            if idx.shape != (self.num_envs,):
                raise ValueError(f"a boolean mask must have shape {(self.num_envs,)}, got {idx.shape}")
            idx = np.flatnonzero(idx)
        self._count[idx.astype(np.int64)] = 0
