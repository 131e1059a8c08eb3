"""MiniHack tasks for the actors: a lean env wrapper, and the public names of the MiniHack layer.

The task registry and action sets live in :mod:`actors.envs.minihack_tasks`, the shared policy head's
action union in :mod:`actors.envs.action_union`; both are re-exported here.

Facts about MiniHack 1.0.2 / NLE 1.3.0 that shape this module (all checked by the tests):

- Episode outcome is ``info["end_status"]``: ``TASK_SUCCESSFUL`` (2) on reaching the goal,
  ``DEATH`` (1), ``ABORTED`` (-1) at the time limit. NLE's own ``truncated`` flag is never set
  (it is checked one step too early), and when NLE aborts it quits the game first, so the
  observation it returns for the last step is a blank screen. Here the time limit is therefore
  applied by :class:`MiniHackEnv` itself, one step before NLE's, so a truncated step returns the
  real last observation (needed to bootstrap) and ``truncated=True``; the reward of that step gets
  ``reward_lose`` added, exactly as NLE's abort would have given.
- Each NLE env owns a temporary directory (``tempfile.gettempdir()/nle*``) holding a copy of
  libnethack; :meth:`MiniHackEnv.close` removes it and is idempotent.
- Speed: where :func:`actors.envs.minihack_fast.direct_path` allows it (every paper task, every preset)
  the env steps NLE's core directly (:class:`actors.envs.minihack_fast.DirectNLE`: the same NetHack
  steps, rewards, flags and observations; NLE's part of a step about 15 us instead of 72 on
  Room-Random-5x5); ``fast=False`` or any other task keeps MiniHack's own ``step``/``reset``. The
  choice is made once, at construction.
- Resets: unless ``fast=False``, NLE's reset keeps the env's copy of libnethack loaded and restores
  NetHack's globals instead of unloading and reloading the library every episode
  (:mod:`actors.envs.nethack_image`; the same episodes, about half of a reset's CPU saved).
"""

from __future__ import annotations

import operator
import time
from collections.abc import Mapping
from contextlib import nullcontext
from typing import Any

import gymnasium as gym
import numpy as np

from actors.envs.action_union import ActionUnion
from actors.envs.minihack_fast import DirectNLE, direct_path
from actors.envs.nethack_image import KeptImage, keep_reason
from actors.envs.minihack_tasks import (
    MINIHACK_PREFIX,
    PAPER_TASKS,
    action_name,
    actions_of,
    construct_env,
    registered_minihack_ids,
    remember_task_actions,
    task_actions,
)
from actors.envs.observations import CROP_SIZE, ObservationPreset, get_preset

__all__ = [
    "MINIHACK_PREFIX",
    "PAPER_TASKS",
    "ActionUnion",
    "MiniHackEnv",
    "action_name",
    "make_minihack",
    "registered_minihack_ids",
    "task_actions",
]

# NLE StepStatus values shared by every MiniHack task (nle.env.tasks.NetHackStaircase.StepStatus).
_ABORTED = -1
_TASK_SUCCESSFUL = 2


def _next_nle_seeds(stream: np.random.Generator) -> tuple[int, int]:
    """Draw NetHack's (core, disp) RNG seeds for the next episode from an env's seed stream."""
    core, disp = stream.integers(0, 2**32, size=2, dtype=np.uint64)
    return int(core), int(disp)


class MiniHackEnv:
    """One MiniHack task behind a small actor-facing API.

    ``reset`` returns the preset's array; ``step`` takes the task's own action index and returns
    ``(obs, reward, terminated, truncated, info)`` with ``info["success"]`` True iff the episode
    ended with NLE's ``TASK_SUCCESSFUL`` end status (``info["end_status"]`` holds the raw value).
    ``terminated`` (goal, death) and ``truncated`` (time limit) are never both True; on a
    truncated step ``obs`` is the real last observation.

    Seeding: NLE's seeds only hold for the one reset after they are set (NetHack then draws
    fresh random seeds), so a seeded env keeps its own stream: a seed (constructor or ``reset``)
    restarts a generator from which every later reset draws that episode's NetHack seeds, with
    NetHack's reseeding off. Same seed + same actions = same episodes. Unseeded envs are random.

    ``cpu_seconds`` holds this thread's CPU seconds (``time.thread_time``) spent in NLE's step
    (``env_step``), in seeding and NLE's reset (``env_reset``) and in the preset's transform (``obs``),
    cumulative: the environment's part of the CPU-time ledger (:mod:`protocol.cputime`).

    ``fast_path`` says whether steps go through :class:`~actors.envs.minihack_fast.DirectNLE` (the
    default where it applies) or MiniHack's own ``step``; ``slow_reason`` says why not, if not.
    ``keep_reason`` is None when resets keep NetHack's library loaded (:mod:`actors.envs.nethack_image`),
    else why they reload it.
    """

    def __init__(
        self,
        env_id: str,
        observation: str | ObservationPreset,
        env_kwargs: Mapping[str, Any] | None = None,
        seed: int | None = None,
        max_episode_steps: int | None = None,
        fast: bool = True,
    ) -> None:
        """Build the env; see :func:`make_minihack`."""
        self._closed = True  # so close()/__del__ are safe if construction fails
        self._direct: DirectNLE | None = None
        self._image: KeptImage | None = None
        self.env_id = env_id
        if isinstance(observation, ObservationPreset):
            self.preset = observation
        else:
            self.preset = get_preset(observation)
        kwargs = dict(env_kwargs or {})
        for key in ("obs_crop_h", "obs_crop_w"):
            if key in kwargs and kwargs[key] != CROP_SIZE:
                raise ValueError(
                    f"{env_id}: {key}={kwargs[key]!r} is not supported; the observation presets "
                    f"assume MiniHack's {CROP_SIZE}x{CROP_SIZE} crop"
                )
        if max_episode_steps is not None:
            if kwargs.get("max_episode_steps", max_episode_steps) != max_episode_steps:
                raise ValueError(
                    f"{env_id}: max_episode_steps={max_episode_steps} conflicts with "
                    f"env_kwargs max_episode_steps={kwargs['max_episode_steps']}"
                )
            kwargs["max_episode_steps"] = max_episode_steps
        limit = kwargs.get("max_episode_steps")
        bad_limit = isinstance(limit, bool) or not isinstance(limit, int) or limit < 1
        if limit is not None and bad_limit:
            raise ValueError(f"{env_id}: max_episode_steps must be a positive int, got {limit!r}")

        self._env = construct_env(env_id, kwargs, self.preset.observation_keys)
        self._closed = False
        nle_env = self._env.unwrapped
        try:
            limit = int(nle_env._max_episode_steps)
            nle_env._max_episode_steps = limit + 1  # NLE aborts one step after us: module doc
        except AttributeError as exc:  # pragma: no cover - guards against an NLE API change
            self.close()
            raise RuntimeError(f"{env_id}: NLE env lacks _max_episode_steps (API change?)") from exc
        self.max_episode_steps: int = limit
        self.slow_reason: str | None = direct_path(nle_env, self.preset) if fast else "fast=False"
        self.keep_reason: str | None = keep_reason() if fast else "fast=False"
        if self.keep_reason is None:
            self._image = KeptImage(nle_env.nethack.dlpath)
        if self.slow_reason is None:
            try:
                self._direct = DirectNLE(nle_env, self.preset, quit_games=self._image is None)
            except BaseException:
                self.close()
                raise
        self.actions: tuple[int, ...] = actions_of(nle_env)
        remember_task_actions(env_id, env_kwargs, self.actions)
        self.num_actions: int = len(self.actions)
        self.observation_space: gym.spaces.Box = self.preset.space
        has_manager = getattr(nle_env, "reward_manager", None) is not None
        self._reward_lose = 0.0 if has_manager else float(getattr(nle_env, "reward_lose", 0.0))
        self._pending_seed = seed
        self._seed_stream: np.random.Generator | None = None
        self._steps = 0
        self._needs_reset = True
        self.cpu_seconds: dict[str, float] = {"env_step": 0.0, "env_reset": 0.0, "obs": 0.0}

    @property
    def gym_env(self) -> gym.Env:
        """The wrapped MiniHack env (for inspection; stepping it directly bypasses this wrapper, and on the
        direct path NLE fills only the buffers :mod:`actors.envs.minihack_fast` keeps)."""
        return self._env

    @property
    def fast_path(self) -> bool:
        """True if this env steps NLE directly (:mod:`actors.envs.minihack_fast`), False on MiniHack's path."""
        return self._direct is not None

    def glyph_map(self) -> np.ndarray | None:
        """A read-only view of NetHack's 21x79 glyph map as of the last step or reset, on the direct path
        (:attr:`fast_path`); None on MiniHack's path, which does not keep it. For analysis, not for policies."""
        if self._direct is None:
            return None
        view = self._direct.glyphs.view()
        view.flags.writeable = False
        return view

    @property
    def closed(self) -> bool:
        """True once :meth:`close` has run."""
        return self._closed

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Start a new episode and return its first observation."""
        if self._closed:
            raise RuntimeError(f"{self.env_id}: reset() on a closed env")
        c0 = time.thread_time()
        if seed is None:
            seed = self._pending_seed
        self._pending_seed = None
        if seed is not None:
            self._seed_stream = np.random.default_rng(seed)
        if self._seed_stream is not None:
            core, disp = _next_nle_seeds(self._seed_stream)
            self._env.unwrapped.seed(core, disp, reseed=False)
        with self._image.resetting() if self._image is not None else nullcontext():
            raw = self._direct.reset() if self._direct is not None else self._env.reset()[0]
        self._steps = 0
        self._needs_reset = False
        c1 = time.thread_time()
        obs = self.preset.transform(raw)
        cpu = self.cpu_seconds
        cpu["env_reset"] += c1 - c0
        cpu["obs"] += time.thread_time() - c1
        return obs

    def step(self, local_action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Take the task's action ``local_action`` (in ``[0, num_actions)``)."""
        if self._needs_reset:
            state = "closed" if self._closed else "not reset since the last episode ended"
            raise RuntimeError(f"{self.env_id}: step() on an env that is {state}")
        action = operator.index(local_action)
        if not 0 <= action < self.num_actions:
            raise ValueError(f"{self.env_id}: action {action} not in [0, {self.num_actions})")
        c0 = time.thread_time()
        if self._direct is not None:
            raw, reward, done, nle_truncated, status = self._direct.step(action)
        else:
            raw, reward, done, nle_truncated, nle_info = self._env.step(action)
            status = int(nle_info["end_status"])
        self._steps += 1
        terminated = bool(done) and status != _ABORTED
        truncated = not terminated and (
            self._steps >= self.max_episode_steps or bool(nle_truncated) or status == _ABORTED
        )
        if truncated and status != _ABORTED:
            reward += self._reward_lose  # what NLE's own abort would have paid
            status = _ABORTED  # report the time limit as NLE does
        if terminated or truncated:
            self._needs_reset = True
        info = {"success": status == _TASK_SUCCESSFUL, "end_status": status, "steps": self._steps}
        c1 = time.thread_time()
        obs = self.preset.transform(raw)
        cpu = self.cpu_seconds
        cpu["env_step"] += c1 - c0
        cpu["obs"] += time.thread_time() - c1
        return obs, float(reward), terminated, truncated, info

    def close(self) -> None:
        """Close the NLE env and remove its temporary directory; safe to call more than once."""
        if self._closed:
            return
        self._closed = True
        self._needs_reset = True
        self._env.close()
        if self._image is not None:
            self._image.release()

    def __enter__(self) -> MiniHackEnv:
        """Context-manager entry: returns the env itself."""
        return self

    def __exit__(self, *exc_info: object) -> None:
        """Context-manager exit: closes the env."""
        self.close()

    def __del__(self) -> None:
        """Close on garbage collection (NLE's own finalizer would also remove the temp dir)."""
        try:
            self.close()
        except Exception:  # noqa: BLE001 - never raise from __del__ (e.g. at interpreter exit)
            pass

    def __repr__(self) -> str:
        """Short description for logs."""
        return (
            f"MiniHackEnv({self.env_id!r}, preset={self.preset.name!r}, "
            f"actions={self.num_actions}, max_episode_steps={self.max_episode_steps}, fast={self.fast_path})"
        )


def make_minihack(
    env_id: str,
    observation: str | ObservationPreset,
    env_kwargs: Mapping[str, Any] | None = None,
    seed: int | None = None,
    max_episode_steps: int | None = None,
    fast: bool = True,
) -> MiniHackEnv:
    """Build a MiniHack task with an observation preset (``"glyph-crop"``, ``"glyph-map"`` or ``"pixel84"``).

    ``env_kwargs`` go to the MiniHack constructor (e.g. ``reward_win``, ``reward_lose``,
    ``penalty_step``, ``max_episode_steps``); an unknown key is a ValueError naming the task
    and key. ``max_episode_steps`` overrides the task's own limit (it may also be given in
    ``env_kwargs``, but not both with different values). ``seed`` makes the env's stream of
    episodes reproducible (see :class:`MiniHackEnv`). ``fast=False`` keeps MiniHack's own step and
    reset even where the direct path applies (the reference the tests compare it with).
    """
    return MiniHackEnv(
        env_id, observation, env_kwargs, seed=seed, max_episode_steps=max_episode_steps, fast=fast
    )
