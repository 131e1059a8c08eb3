"""E environments of one task stepped in lockstep, with auto-reset and episode bookkeeping.

Conventions (what the actor's unrolls and the V-trace learner rely on):
- After an episode ends at a step, the ``obs`` returned for that env is the first observation
  of its next episode; ``terminated``/``truncated`` say the *previous* episode ended. So the
  unroll row ``t`` holds (obs_t, action_t, reward_t, done_t) where done_t ends the episode that
  obs_t belongs to, and the learner cuts the return there.
- ``terminated`` (goal, death: the learner zeroes the discount) and ``truncated`` (time limit:
  the learner bootstraps) are kept apart and never both true (termination wins). For a truncated
  env, ``final_obs[i]`` is the real last observation of the episode so the learner can bootstrap
  from it; terminated episodes need none and get none.

CPU time: :meth:`LockstepEnvs.cpu_seconds` is this object's part of the CPU-time ledger
(:mod:`protocol.cputime`): its environments' own ``cpu_seconds`` summed, and ``env_loop``, the rest of
the thread CPU time spent inside ``reset``/``step``.

Exploration bonus (``exploration_bonus`` > 0, :mod:`actors.envs.exploration`): the rewards ``step`` returns
add the bonus for newly seen map cells; the episode returns it tallies stay the task's own, and each
episode's per-step mean bonus is its extra ``reward/exploration``.

Buffers: ``reset``/``step`` write the batch into ``out`` when given (e.g. the slot of an unroll
buffer, saving a copy) and otherwise into a fresh array. A returned array is never written
again by this class, so callers may keep it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from actors.envs import ActorEnv, make_env
from actors.envs.exploration import NewCellsBonus
from actors.episodes import EpisodeRecord, EpisodeTracker

__all__ = ["EpisodeRecord", "LockstepEnvs", "StepResult"]


@dataclass(frozen=True)
class StepResult:
    """The outcome of one lockstep step over E envs."""

    obs: np.ndarray
    """``[E, *obs_shape]``: next observation (first of a new episode where one ended)."""
    reward: np.ndarray
    """``[E]`` float32."""
    terminated: np.ndarray
    """``[E]`` bool: episode ended in a terminal state (goal reached, death)."""
    truncated: np.ndarray
    """``[E]`` bool: episode cut by the time limit (bootstrap from ``final_obs``)."""
    final_obs: dict[int, np.ndarray]
    """env index -> last observation of an episode truncated at this step."""
    episodes: list[EpisodeRecord]
    """Episodes that finished at this step."""


class LockstepEnvs:
    """Step a list of envs (all running one task) together; owns and closes them."""

    def __init__(self, envs: Sequence[ActorEnv], exploration_bonus: float = 0.0,
                 exploration_stop: str = "never") -> None:
        """Take ownership of ``envs`` (non-empty, all with the same observation space). ``exploration_bonus``
        > 0 adds :mod:`actors.envs.exploration`'s reward for newly seen map cells to the rewards ``step``
        returns (not to the episode returns it tallies), ended per episode as ``exploration_stop`` says; it
        needs MiniHack's direct path (a glyph map)."""
        self._envs = list(envs)
        self._closed = False
        if not self._envs:
            raise ValueError("LockstepEnvs needs at least one env")
        space = self._envs[0].observation_space
        for i, env in enumerate(self._envs[1:], start=1):
            other = env.observation_space
            if other.shape != space.shape or other.dtype != space.dtype:
                self.close()
                raise ValueError(
                    f"LockstepEnvs: env {i} observes {other.shape}/{other.dtype}, "
                    f"env 0 observes {space.shape}/{space.dtype}"
                )
        self.observation_space = space
        self._bonus = None
        if exploration_bonus:
            maps = [getattr(env, "glyph_map", lambda: None)() for env in self._envs]
            if any(m is None for m in maps):
                why = getattr(self._envs[0], "slow_reason", None) or "it has no glyph map"
                self.close()
                raise ValueError(f"exploration_bonus {exploration_bonus} needs MiniHack's direct path with a "
                                 f"glyph map; {self._envs[0]!r} has none ({why})")
            try:
                self._bonus = NewCellsBonus(maps, exploration_bonus, exploration_stop)
            except ValueError:
                self.close()
                raise
        self._episodes = EpisodeTracker(len(self._envs))
        self._started = False
        self._cpu_total = 0.0  # thread CPU seconds inside reset() and step()

    @classmethod
    def from_task(
        cls,
        env_id: str,
        observation: str,
        num_envs: int,
        env_kwargs: Mapping[str, Any] | None = None,
        seed: int | None = None,
        max_episode_steps: int | None = None,
        exploration_bonus: float = 0.0,
        exploration_stop: str = "never",
    ) -> LockstepEnvs:
        """Build ``num_envs`` copies of one task via ``make_env``; env i is seeded ``seed + i``.

        If building one env fails, those already built are closed before the error propagates.
        """
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        envs: list[ActorEnv] = []
        try:
            for i in range(num_envs):
                env_seed = None if seed is None else seed + i
                envs.append(make_env(env_id, observation, env_kwargs, env_seed, max_episode_steps))
        except BaseException:
            for env in envs:
                env.close()
            raise
        return cls(envs, exploration_bonus, exploration_stop)

    @property
    def num_envs(self) -> int:
        """E, the number of envs."""
        return len(self._envs)

    @property
    def envs(self) -> tuple[ActorEnv, ...]:
        """The owned envs (read-only view)."""
        return tuple(self._envs)

    def _buffer(self, out: np.ndarray | None) -> np.ndarray:
        """Validate a caller buffer or allocate a fresh ``[E, *shape]`` one."""
        shape = (self.num_envs, *self.observation_space.shape)
        if out is None:
            return np.empty(shape, dtype=self.observation_space.dtype)
        if out.shape != shape or out.dtype != self.observation_space.dtype:
            raise ValueError(
                f"out must be {shape} {self.observation_space.dtype}, got {out.shape} {out.dtype}"
            )
        return out

    def _check_open(self) -> None:
        """Raise if closed."""
        if self._closed:
            raise RuntimeError("LockstepEnvs is closed")

    def reset(
        self, seeds: Sequence[int | None] | None = None, out: np.ndarray | None = None
    ) -> np.ndarray:
        """Reset every env (``seeds[i]`` for env i, None = unseeded) and return obs ``[E, ...]``."""
        self._check_open()
        if seeds is not None and len(seeds) != self.num_envs:
            raise ValueError(f"got {len(seeds)} seeds for {self.num_envs} envs")
        c0 = time.thread_time()
        obs = self._buffer(out)
        for i, env in enumerate(self._envs):
            obs[i] = env.reset(seed=None if seeds is None else seeds[i])
        if self._bonus is not None:
            self._bonus.restart_all()
        self._episodes.reset()
        self._started = True
        self._cpu_total += time.thread_time() - c0
        return obs

    def step(
        self, local_actions: np.ndarray | Sequence[Any], out: np.ndarray | None = None
    ) -> StepResult:
        """Step env i with ``local_actions[i]`` (the task's own action); auto-reset ended envs."""
        self._check_open()
        if not self._started:
            raise RuntimeError("LockstepEnvs.step() before reset()")
        if len(local_actions) != self.num_envs:
            raise ValueError(f"got {len(local_actions)} actions for {self.num_envs} envs")
        c0 = time.thread_time()
        obs = self._buffer(out)
        raw_reward = np.empty(self.num_envs, dtype=np.float64)  # returns sum the envs' own rewards
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        success = np.zeros(self.num_envs, dtype=bool)
        final_obs: dict[int, np.ndarray] = {}
        bonus_of = self._bonus
        bonus = None if bonus_of is None else np.zeros(self.num_envs, dtype=np.float64)
        for i, env in enumerate(self._envs):
            o, r, term, trunc, info = env.step(local_actions[i])
            raw_reward[i] = r
            if bonus_of is not None:
                bonus[i] = bonus_of.reward(i)  # from the map this step made, before a reset replaces it
            if term or trunc:
                terminated[i], truncated[i] = bool(term), bool(trunc) and not term
                success[i] = bool(info.get("success", False))
                if truncated[i]:
                    final_obs[i] = np.array(o, copy=True)  # the env may reuse o
                o = env.reset()
                if bonus_of is not None:
                    bonus_of.restart(i)
            obs[i] = o
        self._episodes.add(raw_reward, None if bonus is None else {"exploration": bonus})
        episodes = self._episodes.finish(terminated | truncated, truncated, success)
        reward = (raw_reward if bonus is None else raw_reward + bonus).astype(np.float32)
        self._cpu_total += time.thread_time() - c0
        return StepResult(obs, reward, terminated, truncated, final_obs, episodes)

    def cpu_seconds(self) -> dict[str, float]:
        """Thread CPU seconds since construction: the envs' own components summed (``env_step``,
        ``env_reset``, ``obs``: whatever their ``cpu_seconds`` hold) and ``env_loop``, the time inside
        :meth:`reset` and :meth:`step` outside those. Safe to call from another thread."""
        out: dict[str, float] = {}
        for env in self._envs:
            for k, v in dict(getattr(env, "cpu_seconds", None) or {}).items():
                out[k] = out.get(k, 0.0) + v
        out["env_loop"] = max(0.0, self._cpu_total - sum(out.values()))
        return out

    def close(self) -> None:
        """Close every env, even if some raise (the first error is re-raised); idempotent."""
        if self._closed:
            return
        self._closed = True
        error: BaseException | None = None
        for env in self._envs:
            try:
                env.close()
            except Exception as exc:  # noqa: BLE001 - keep closing the others
                error = error or exc
        if error is not None:
            raise error

    def __enter__(self) -> LockstepEnvs:
        """Context-manager entry: returns self."""
        return self

    def __exit__(self, *exc_info: object) -> None:
        """Context-manager exit: closes every env."""
        self.close()
