"""What a task set looks like to a policy: one observation space, one action space, per-task masks.

MiniHack tasks have different action sets (8 or 11 actions); the policy head is sized to their
ordered union and each task gets a mask of its legal actions. Continuous-control families share one
``Box`` action space (no mask).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Optional, Sequence

import gymnasium as gym
import numpy as np

from actors.envs import make_env
from actors.envs.minihack import ActionUnion
from actors.envs.observations import get_preset


@dataclass(frozen=True)
class TaskSpecLite:
    """The few task fields this module needs (decoupled from the config dataclasses)."""

    label: str
    env_id: str
    env_kwargs: Mapping[str, Any]
    max_episode_steps: Optional[int]


@dataclass(frozen=True)
class TaskSetInfo:
    """Spaces and masks of a task set."""

    obs_space: gym.spaces.Box
    action_space: gym.Space
    union: Optional[ActionUnion]
    masks: Mapping[str, np.ndarray]  # label -> bool [A]; empty for continuous control

    def space_meta(self) -> dict[str, Any]:
        """The spaces as plain data (for assignments over msgpack)."""
        obs = {"shape": list(self.obs_space.shape), "dtype": np.dtype(self.obs_space.dtype).str,
               "low": float(np.min(self.obs_space.low)), "high": float(np.max(self.obs_space.high))}
        if isinstance(self.action_space, gym.spaces.Discrete):
            act = {"type": "discrete", "n": int(self.action_space.n)}
        else:
            act = {"type": "box", "shape": list(self.action_space.shape),
                   "low": np.asarray(self.action_space.low, np.float64).tolist(),
                   "high": np.asarray(self.action_space.high, np.float64).tolist()}
        return {"obs": obs, "action": act}


def spaces_from_meta(meta: Mapping[str, Any]) -> tuple[gym.spaces.Box, gym.Space]:
    """Inverse of :meth:`TaskSetInfo.space_meta`."""
    o = meta["obs"]
    dtype = np.dtype(o["dtype"])
    obs = gym.spaces.Box(low=o["low"], high=o["high"], shape=tuple(o["shape"]), dtype=dtype)
    a = meta["action"]
    if a["type"] == "discrete":
        return obs, gym.spaces.Discrete(int(a["n"]))
    return obs, gym.spaces.Box(low=np.asarray(a["low"], np.float32), high=np.asarray(a["high"], np.float32),
                               dtype=np.float32)


def is_minihack(env_id: str) -> bool:
    """Whether ``env_id`` belongs to the MiniHack family."""
    return env_id.startswith("MiniHack-")


def check_exploration_bonus(tasks: Sequence[TaskSpecLite], observation: str) -> None:
    """Raise ValueError naming the first task whose environments cannot pay ``env.exploration_bonus``.

    The bonus counts cells of NetHack's glyph map, which an env keeps only on MiniHack's direct path
    (:mod:`actors.envs.minihack_fast`); this builds each task's env once (no reset) and asks, so a curriculum
    that the actors could not run is refused when it is submitted, not in an actor restart loop."""
    for t in tasks:
        if not is_minihack(t.env_id):
            raise ValueError(f"tasks: {t.label} ({t.env_id}): env.exploration_bonus counts MiniHack map cells, "
                             "and this task has no map")
        env = make_env(t.env_id, observation, dict(t.env_kwargs), seed=0, max_episode_steps=t.max_episode_steps)
        try:
            why = None if getattr(env, "fast_path", False) else getattr(env, "slow_reason", None) or "no glyph map"
        finally:
            env.close()
        if why is not None:
            raise ValueError(f"tasks: {t.label} ({t.env_id}): env.exploration_bonus needs MiniHack's direct path, "
                             f"which keeps the glyph map the bonus counts; this task does not take it ({why})")


def describe_task_set(tasks: Sequence[TaskSpecLite], observation: str,
                      exploration_bonus: float = 0.0) -> TaskSetInfo:
    """Work out the shared spaces and per-task masks (builds one environment per family if needed, and one
    per task with ``exploration_bonus`` > 0: :func:`check_exploration_bonus`).

    Raises:
        ValueError: if the tasks mix MiniHack with continuous-control families, the continuous tasks disagree
            on their spaces, or a task cannot pay the exploration bonus.
    """
    kinds = {is_minihack(t.env_id) for t in tasks}
    if len(kinds) > 1:
        raise ValueError("tasks: a task set cannot mix MiniHack and continuous-control tasks")
    if exploration_bonus:
        check_exploration_bonus(tasks, observation)
    if kinds == {True}:
        union = ActionUnion.from_tasks([(t.env_id, dict(t.env_kwargs)) for t in tasks])
        masks = {t.label: union.mask(t.env_id) for t in tasks}
        return TaskSetInfo(get_preset(observation).space, gym.spaces.Discrete(union.size), union, masks)
    spaces = []
    for t in tasks:
        env = make_env(t.env_id, observation, dict(t.env_kwargs), seed=0, max_episode_steps=t.max_episode_steps)
        try:
            spaces.append((env.observation_space, env.action_space))
        finally:
            env.close()
    obs, act = spaces[0]
    for (o, a), t in zip(spaces[1:], tasks[1:]):
        if o.shape != obs.shape or a.shape != act.shape:
            raise ValueError(f"tasks: {t.env_id} has spaces {o.shape}/{a.shape}, the first task {obs.shape}/{act.shape}")
    return TaskSetInfo(obs, act, None, {})
