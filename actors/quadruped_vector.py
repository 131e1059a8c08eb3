"""The quadruped tasks through the actor's vector-env interface, stepped as one MuJoCo batch.

``LockstepEnvs`` steps E separate environment objects; for the Go1 terrains that would mean E
MuJoCo models. ``BatchedQuadrupedEnvs`` drives one ``QuadrupedBatch`` (one model, E robot states,
``mujoco.rollout`` stepping, scandots from the numpy height grid) and returns the same
:class:`actors.vector.StepResult` as ``LockstepEnvs`` so the actor loop does not care which it has.
Its part of the CPU-time ledger (:meth:`BatchedQuadrupedEnvs.cpu_seconds`) is coarser: the batch's
whole step (physics, observations, rewards, auto-resets) is ``env_step``.
"""
from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping, Sequence
from typing import Any, Optional

import gymnasium as gym
import numpy as np

from actors.episodes import EpisodeRecord, EpisodeTracker
from actors.vector import StepResult


class BatchedQuadrupedEnvs:
    """E Go1 robots of one task in one simulation batch (auto-reset, episode bookkeeping)."""

    def __init__(self, env_id: str, num_envs: int, env_kwargs: Optional[Mapping[str, Any]] = None,
                 seed: Optional[int] = None, max_episode_steps: Optional[int] = None) -> None:
        from actors.envs.quadruped import ENV_IDS, QuadrupedBatch
        from actors.envs.quadruped.env import split_env_kwargs

        if env_id not in ENV_IDS:
            raise ValueError(f"unknown quadruped task {env_id!r}; known: {', '.join(ENV_IDS)}")
        env_args, cfg = split_env_kwargs(env_kwargs, max_episode_steps)
        self.batch = QuadrupedBatch(ENV_IDS[env_id], num_envs, seed=0 if seed is None else int(seed), config=cfg,
                                    **env_args)
        self.num_envs = num_envs
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (self.batch.observation_size,), np.float32)
        self._episodes = EpisodeTracker(num_envs)
        self._closed = False
        self._cpu = {"env_step": 0.0, "env_reset": 0.0, "env_loop": 0.0}  # thread CPU seconds (cpu_seconds)

    def set_smoothness_weight(self, weight: float) -> None:
        """The stage's weight of the action-smoothness reward (computed inside the batch on applied actions)."""
        self.batch.set_smoothness_weight(float(weight))

    def reset(self, seeds: Optional[Sequence[Optional[int]]] = None, out: Optional[np.ndarray] = None) -> np.ndarray:
        """Reset every robot; ``seeds`` is accepted for interface parity (the batch is seeded at construction)."""
        c0 = time.thread_time()
        obs = self.batch.reset()
        self._cpu["env_reset"] += time.thread_time() - c0
        self._episodes.reset()
        if out is not None:
            out[...] = obs
            return out
        return np.array(obs, copy=True)

    def step(self, actions: np.ndarray, out: Optional[np.ndarray] = None) -> StepResult:
        """Step all robots with joint-target actions ``[E, 12]``; ended episodes restart at once."""
        c0 = time.thread_time()
        obs, reward, term, trunc, info = self.batch.step(np.asarray(actions))
        c1 = time.thread_time()
        self._episodes.add(reward, info.get("reward_terms"))  # weighted terms, summed per episode
        progress = info.get("max_progress", np.zeros(self.num_envs))
        episodes = self._episodes.finish(term | trunc, trunc, info["success"], progress)
        if episodes and (self.batch.curriculum is not None or self.batch.command_curriculum is not None):
            episodes = [self._with_curricula(ep, info) for ep in episodes]
        final_obs = {int(i): np.array(info["final_obs"][i], copy=True) for i in np.flatnonzero(trunc)}
        if out is not None:
            out[...] = obs
            obs = out
        result = StepResult(obs, reward.astype(np.float32), term.astype(bool), trunc.astype(bool), final_obs, episodes)
        self._cpu["env_step"] += c1 - c0
        self._cpu["env_loop"] += time.thread_time() - c1
        return result

    def cpu_seconds(self) -> dict[str, float]:
        """Thread CPU seconds since construction: ``env_step`` (the batch's step), ``env_reset`` and
        ``env_loop`` (episode bookkeeping and copies around the step)."""
        return dict(self._cpu)

    def _with_curricula(self, ep: EpisodeRecord, info: Mapping[str, Any]) -> EpisodeRecord:
        """Add the curricula's state to a finished episode's extras (``curriculum/...``, see
        ``actors.envs.quadruped.curriculum``): its tile's difficulty, the command ranges' upper ends."""
        extras = dict(ep.extras)
        if self.batch.curriculum is not None:
            extras["curriculum/terrain_level"] = float(info["level"][ep.env_index])
        if self.batch.command_curriculum is not None:
            r = self.batch.command_ranges
            extras.update({"curriculum/lin_vel_x_max": float(r.lin_vel_x[1]),
                           "curriculum/lin_vel_y_max": float(r.lin_vel_y[1]),
                           "curriculum/yaw_rate_max": float(r.yaw_rate[1])})
        return dataclasses.replace(ep, extras=extras)

    def close(self) -> None:
        """Release the simulation (idempotent)."""
        if not self._closed:
            self._closed = True
            self.batch.close()

    def __enter__(self) -> "BatchedQuadrupedEnvs":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def make_vector_envs(env_id: str, observation: str, num_envs: int, env_kwargs: Optional[Mapping[str, Any]] = None,
                     seed: Optional[int] = None, max_episode_steps: Optional[int] = None,
                     exploration_bonus: float = 0.0, exploration_stop: str = "never") -> Any:
    """The fastest vector form of a task: one MuJoCo batch for the Go1 terrains, lockstep envs otherwise
    (``exploration_bonus``/``exploration_stop``: MiniHack's new-cells bonus, :mod:`actors.envs.exploration`)."""
    if env_id.startswith("dpnet/Go1-"):
        if exploration_bonus:
            raise ValueError(f"exploration_bonus is MiniHack's (newly seen map cells); {env_id} has no map")
        return BatchedQuadrupedEnvs(env_id, num_envs, env_kwargs, seed, max_episode_steps)
    from actors.vector import LockstepEnvs

    return LockstepEnvs.from_task(env_id, observation, num_envs, env_kwargs or {}, seed=seed,
                                  max_episode_steps=max_episode_steps, exploration_bonus=exploration_bonus,
                                  exploration_stop=exploration_stop)
