"""Single-robot quadruped environments: a gymnasium Env and the actor-API wrapper ``make_quadruped`` builds.

Env ids (registered by ``registration.register_envs``): ``dpnet/Go1-Flat-v0``, ``-Slope-``, ``-Stairs-``,
``-Gap-``, ``-Climb-``, ``-Hurdle-``, ``-TiltedRamp-`` with keyword arguments ``difficulty`` (level in
[1, 10], default 5), ``gaps`` (walking terrains, Fig. S1 j), ``tiles`` ((rows, cols) of terrain tiles the
robot is spread over, default one), ``tile_options`` (e.g. ``{"direction": "up"}``), ``seed`` (terrain),
and any ``QuadrupedConfig`` field (``robot`` and ``commands`` as nested mappings). Both classes wrap a
``QuadrupedBatch`` of one robot without auto-reset; the time limit comes from ``episode_length_s`` (20 s),
or from ``max_episode_steps`` where given.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from .batch import QuadrupedBatch
from .config import QuadrupedConfig
from .registration import ENV_IDS, ENV_PREFIX, OBSERVATION_PRESETS  # noqa: F401  (ENV_PREFIX: importable here too)
from .robot import NUM_JOINTS

_CURRICULUM_KEYS = ("terrain_curriculum", "curriculum_levels", "max_init_level", "curriculum_top",
                    "command_curriculum")  # see curriculum.py
_ENV_KEYS = ("difficulty", "gaps", "tiles", "tile_options", *_CURRICULUM_KEYS)


def _scalar_info(info: Mapping[str, Any]) -> dict[str, Any]:
    """Row 0 of a batch info dict as Python scalars (reward terms flattened to floats)."""
    out: dict[str, Any] = {}
    for key, value in info.items():
        if key == "reward_terms":
            out[key] = {name: float(v[0]) for name, v in value.items()}
        elif key == "final_obs":
            continue
        else:
            item = np.asarray(value)[0]
            out[key] = item.item() if np.ndim(item) == 0 else item
    return out


class QuadrupedGymEnv(gym.Env):
    """gymnasium API for one Go1 robot on a terrain (``reset`` -> (obs, info), ``step`` -> 5-tuple)."""

    metadata = {"render_modes": []}

    def __init__(
        self, terrain: str = "flat", difficulty: float = 5.0, gaps: bool = False, seed: int = 0,
        tiles: tuple[int, int] = (1, 1), tile_options: Mapping[str, Any] | None = None,
        config: QuadrupedConfig | None = None, **config_kwargs: Any,
    ) -> None:
        """Build the terrain and the robot; ``config_kwargs`` are ``QuadrupedConfig`` fields and the
        curriculum keys of ``curriculum.py``."""
        curricula = {k: config_kwargs.pop(k) for k in _CURRICULUM_KEYS if k in config_kwargs}
        if config is not None and config_kwargs:
            raise ValueError("pass either config or QuadrupedConfig keyword arguments, not both")
        cfg = config or QuadrupedConfig.from_kwargs(config_kwargs)
        self.batch = QuadrupedBatch(
            terrain, 1, difficulty, seed, gaps=gaps, tiles=tuple(tiles), config=cfg,
            tile_options=dict(tile_options or {}), autoreset=False, **curricula,
        )
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (self.batch.observation_size,), np.float32)
        limit = np.float32(cfg.clip_actions)
        self.action_space = gym.spaces.Box(-limit, limit, (NUM_JOINTS,), np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        """Start an episode; ``seed`` reseeds spawn and command sampling (the terrain stays)."""
        super().reset(seed=seed)
        if seed is not None:
            self.batch.rng = np.random.default_rng(seed)
        return self.batch.reset()[0], {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply one action [12]."""
        obs, reward, terminated, truncated, info = self.batch.step(np.asarray(action).reshape(1, NUM_JOINTS))
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), _scalar_info(info)

    def set_smoothness_weight(self, weight: float) -> None:
        """Weight of the progressive-training smoothness reward (see ``rewards``)."""
        self.batch.set_smoothness_weight(weight)

    def close(self) -> None:
        """Release the simulation (idempotent)."""
        self.batch.close()


class QuadrupedEnv:
    """Actor API (``actors.envs.ActorEnv``): ``reset(seed) -> obs``, ``step(a) -> (obs, r, te, tr, info)``.

    ``seed`` given at construction seeds the first ``reset()``; later resets continue that stream.
    """

    def __init__(self, env_id: str, gym_env: QuadrupedGymEnv, seed: int | None = None) -> None:
        """Wrap a built gym env; ``seed`` seeds the stream of episodes."""
        self.env_id = env_id
        self.gym_env = gym_env
        self.observation_space = gym_env.observation_space
        self.action_space = gym_env.action_space
        self._seed = seed
        self._closed = False

    @property
    def batch(self) -> QuadrupedBatch:
        """The underlying one-robot batch."""
        return self.gym_env.batch

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Start an episode and return its first observation (float32 [observation_space.shape[0]])."""
        if seed is None and self._seed is not None:
            seed, self._seed = self._seed, None
        return self.gym_env.reset(seed=seed)[0]

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply one action; ``info["success"]`` says whether the tile was crossed."""
        return self.gym_env.step(action)

    def set_smoothness_weight(self, weight: float) -> None:
        """Weight of the progressive-training smoothness reward (per step)."""
        self.gym_env.set_smoothness_weight(weight)

    def close(self) -> None:
        """Release resources; idempotent."""
        if not self._closed:
            self.gym_env.close()
            self._closed = True


def split_env_kwargs(env_kwargs: Mapping[str, Any] | None, max_episode_steps: int | None = None,
                     ) -> tuple[dict[str, Any], QuadrupedConfig]:
    """Split a task's env kwargs into terrain arguments (difficulty, gaps, tiles, tile_options) and the
    ``QuadrupedConfig`` the rest describes; ``max_episode_steps`` (policy steps) sets the time limit."""
    kwargs = dict(env_kwargs or {})
    env_args = {k: kwargs.pop(k) for k in _ENV_KEYS if k in kwargs}
    if "tiles" in env_args:
        env_args["tiles"] = tuple(env_args["tiles"])
    cfg = QuadrupedConfig.from_kwargs(kwargs)
    if max_episode_steps is not None:
        cfg = dataclasses.replace(cfg, episode_length_s=max_episode_steps * cfg.robot.policy_dt)
    return env_args, cfg


def make_quadruped(
    env_id: str, observation: str | None = None, env_kwargs: Mapping[str, Any] | None = None,
    seed: int | None = None, max_episode_steps: int | None = None,
) -> QuadrupedEnv:
    """Build a ``dpnet/Go1-*`` task for the actors (same signature as ``make_minihack``).

    ``observation`` must be None or ``"proprio-scandots"`` (the Appendix B layout, ``observations.py``).
    ``env_kwargs`` take the env keywords of the module docstring; ``seed`` seeds the terrain and the
    episodes; ``max_episode_steps`` sets the time limit in policy steps (50 per second).
    """
    if env_id not in ENV_IDS:
        raise ValueError(f"unknown quadruped task {env_id!r}; known: {', '.join(ENV_IDS)}")
    if observation not in (None, *OBSERVATION_PRESETS):
        raise ValueError(f"quadruped observation presets are {OBSERVATION_PRESETS}, got {observation!r}")
    env_args, cfg = split_env_kwargs(env_kwargs, max_episode_steps)
    gym_env = QuadrupedGymEnv(ENV_IDS[env_id], seed=0 if seed is None else int(seed), config=cfg, **env_args)
    return QuadrupedEnv(env_id, gym_env, seed=seed)
