"""MiniHack tasks for the actors: the paper's ten tasks, their action sets and a lean env wrapper.

Facts about MiniHack 1.0.2 / NLE 1.3.0 that shape this module (all checked by the tests):

- Action sets differ per task: the navigation tasks use the 8 compass moves; Corridor-R2/R3 add
  OPEN, KICK and SEARCH (11 actions). :class:`ActionUnion` maps a shared policy head onto them.
- Episode outcome is ``info["end_status"]``: ``TASK_SUCCESSFUL`` (2) on reaching the goal,
  ``DEATH`` (1), ``ABORTED`` (-1) at the time limit. NLE's own ``truncated`` flag is never set
  (it is checked one step too early), and when NLE aborts it quits the game first, so the
  observation it returns for the last step is a blank screen. Here the time limit is therefore
  applied by :class:`MiniHackEnv` itself, one step before NLE's, so a truncated step returns the
  real last observation (needed to bootstrap) and ``truncated=True``; the reward of that step gets
  ``reward_lose`` added, exactly as NLE's abort would have given.
- Each NLE env owns a temporary directory (``tempfile.gettempdir()/nle*``) holding a copy of
  libnethack; :meth:`MiniHackEnv.close` removes it and is idempotent.
- Envs are built from the gymnasium spec's entry point rather than ``gym.make``: ``gym.make``
  takes ``max_episode_steps`` for its own ``TimeLimit`` wrapper instead of passing it to the env,
  and its env checker adds per-step overhead. MiniHack registers no other wrappers.
"""

from __future__ import annotations

import difflib
import functools
import inspect
import operator
import threading
import types
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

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

MINIHACK_PREFIX = "MiniHack-"

PAPER_TASKS: tuple[str, ...] = (
    "MiniHack-Room-Random-5x5-v0",
    "MiniHack-Corridor-R2-v0",
    "MiniHack-Room-Dark-5x5-v0",
    "MiniHack-Corridor-R3-v0",
    "MiniHack-Room-Monster-5x5-v0",
    "MiniHack-CorridorBattle-v0",
    "MiniHack-Room-Trap-5x5-v0",
    "MiniHack-HideNSeek-v0",
    "MiniHack-Room-Ultimate-5x5-v0",
    "MiniHack-HideNSeek-Lava-v0",
)
"""The paper's ten MiniHack tasks (Appendix D), in the paper's order."""

# NLE StepStatus values shared by every MiniHack task (nle.env.tasks.NetHackStaircase.StepStatus).
_ABORTED = -1
_TASK_SUCCESSFUL = 2
# Keys the wrapper owns; a user may not set them through env_kwargs.
_RESERVED_KWARGS = ("observation_keys",)

TaskSpec = str | tuple[str, Mapping[str, Any] | None]


def _import_minihack() -> None:
    """Import minihack (registering its gymnasium ids) without its pkg_resources warning."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import minihack  # noqa: F401


def registered_minihack_ids() -> tuple[str, ...]:
    """Return every gymnasium id registered by MiniHack, sorted."""
    _import_minihack()
    return tuple(sorted(i for i in gym.registry if i.startswith(MINIHACK_PREFIX)))


def _spec(env_id: str) -> gym.envs.registration.EnvSpec:
    """Return the gymnasium spec of a MiniHack id, or raise ValueError naming close matches."""
    ids = registered_minihack_ids()
    if env_id not in ids:
        close = difflib.get_close_matches(env_id, ids, n=5, cutoff=0.5)
        hint = f"; did you mean: {', '.join(close)}" if close else ""
        raise ValueError(f"unknown MiniHack env id {env_id!r} ({len(ids)} registered){hint}")
    return gym.spec(env_id)


def _freeze(value: Any) -> Any:
    """Turn nested dicts/lists into a hashable, order-independent form for cache keys."""
    if isinstance(value, Mapping):
        return tuple(sorted((str(k), _freeze(v)) for k, v in value.items()))
    if isinstance(value, (list, tuple)):
        return tuple(_freeze(v) for v in value)
    if isinstance(value, (set, frozenset)):
        return tuple(sorted(repr(v) for v in value))
    try:
        hash(value)
    except TypeError:
        return repr(value)
    return value


def _cache_key(env_id: str, env_kwargs: Mapping[str, Any] | None) -> tuple[str, Any]:
    """Cache key of one (id, kwargs) task."""
    return env_id, _freeze(dict(env_kwargs or {}))


def _accepted_kwargs(creator: Any) -> set[str] | None:
    """Keyword names the env constructor chain accepts, or None if it cannot be determined."""
    if not isinstance(creator, type):
        return None
    names: set[str] = set()
    for cls in creator.__mro__:
        init = cls.__dict__.get("__init__")
        if init is None:
            continue
        try:
            params = inspect.signature(init).parameters.values()
        except (TypeError, ValueError):
            return None
        names.update(
            p.name
            for p in params
            if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and p.name != "self"
        )
        if not any(p.kind is p.VAR_KEYWORD for p in params):
            return names
    return None


def _construct(
    env_id: str, env_kwargs: Mapping[str, Any], observation_keys: Sequence[str]
) -> gym.Env:
    """Build the raw MiniHack env from its spec's entry point; bad kwargs -> ValueError."""
    spec = _spec(env_id)
    for key in _RESERVED_KWARGS:
        if key in env_kwargs:
            raise ValueError(f"{env_id}: env_kwargs may not set {key!r}; the preset sets it")
    creator = gym.envs.registration.load_env_creator(spec.entry_point)
    accepted = _accepted_kwargs(creator)
    if accepted is not None:
        unknown = sorted(set(env_kwargs) - accepted)
        if unknown:
            key = unknown[0]
            close = difflib.get_close_matches(key, sorted(accepted), n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise ValueError(
                f"{env_id}: unknown env_kwargs key {key!r}{hint} "
                f"(accepted: {', '.join(sorted(accepted - set(_RESERVED_KWARGS)))})"
            )
    kwargs = {**spec.kwargs, **env_kwargs, "observation_keys": tuple(observation_keys)}
    try:
        return creator(**kwargs)
    except TypeError as exc:
        raise ValueError(f"{env_id}: invalid env_kwargs {sorted(env_kwargs)}: {exc}") from exc


_ACTIONS_CACHE: dict[tuple[str, Any], tuple[int, ...]] = {}
_ACTIONS_LOCK = threading.Lock()


def _actions_of(raw_env: gym.Env) -> tuple[int, ...]:
    """The env's action set as NLE action values, in the env's own index order."""
    return tuple(int(a) for a in raw_env.unwrapped.actions)


def task_actions(env_id: str, env_kwargs: Mapping[str, Any] | None = None) -> tuple[int, ...]:
    """Return the task's action set as NLE action enum values, in the env's own order.

    The first call for an (id, kwargs) pair builds the env once to read its ``actions``
    attribute (~20 ms, no reset); the answer is cached for the process.
    """
    key = _cache_key(env_id, env_kwargs)
    with _ACTIONS_LOCK:
        cached = _ACTIONS_CACHE.get(key)
    if cached is not None:
        return cached
    raw = _construct(env_id, dict(env_kwargs or {}), ("glyphs_crop",))
    try:
        actions = _actions_of(raw)
    finally:
        raw.close()
    with _ACTIONS_LOCK:
        _ACTIONS_CACHE[key] = actions
    return actions


@functools.cache
def _action_names() -> Mapping[int, str]:
    """NLE action value -> ``"EnumClass.MEMBER"`` over ``nle.nethack.ACTIONS`` (first wins)."""
    from nle import nethack

    names: dict[int, str] = {}
    for action in nethack.ACTIONS:
        names.setdefault(int(action), f"{type(action).__name__}.{action.name}")
    return types.MappingProxyType(names)


def action_name(value: int) -> str:
    """Readable name of an NLE action value, e.g. ``107 -> "CompassDirection.N"``."""
    return _action_names().get(int(value), f"action({int(value)})")


def _task_list(tasks: Iterable[TaskSpec]) -> list[tuple[str, dict[str, Any]]]:
    """Normalise ``[id | (id, kwargs), ...]`` to ``[(id, kwargs), ...]``."""
    out = []
    for task in tasks:
        if isinstance(task, str):
            out.append((task, {}))
        else:
            env_id, env_kwargs = task
            out.append((env_id, dict(env_kwargs or {})))
    return out


@dataclass(frozen=True)
class ActionUnion:
    """The ordered union of several tasks' action sets, for one policy head shared by all tasks.

    ``actions`` holds NLE action values in first-seen order across the tasks (deterministic for
    a given task list). A policy samples a union index; :meth:`mask` says which indices a task
    allows and :meth:`to_local` maps them to the task's own action indices for ``env.step``.
    Tasks are keyed by env id, so one id must not appear with two different action sets.
    """

    actions: tuple[int, ...]
    tasks: tuple[tuple[str, tuple[int, ...]], ...]
    _local: Mapping[str, np.ndarray] = field(init=False, repr=False, compare=False)
    _global: Mapping[str, np.ndarray] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        """Validate the union and build the per-task lookup tables."""
        actions = tuple(int(a) for a in self.actions)
        if len(set(actions)) != len(actions):
            raise ValueError(f"ActionUnion.actions has duplicates: {list(actions)}")
        position = {a: i for i, a in enumerate(actions)}
        local: dict[str, np.ndarray] = {}
        to_global: dict[str, np.ndarray] = {}
        tasks = []
        for env_id, task_acts in self.tasks:
            task_acts = tuple(int(a) for a in task_acts)
            if env_id in local:
                raise ValueError(f"ActionUnion: task {env_id!r} listed twice")
            missing = [a for a in task_acts if a not in position]
            if missing:
                raise ValueError(f"ActionUnion: {env_id} actions {missing} are not in the union")
            table = np.full(len(actions), -1, dtype=np.int64)
            glob = np.array([position[a] for a in task_acts], dtype=np.int64)
            table[glob] = np.arange(len(task_acts))
            table.setflags(write=False)
            glob.setflags(write=False)
            local[env_id], to_global[env_id] = table, glob
            tasks.append((str(env_id), task_acts))
        object.__setattr__(self, "actions", actions)
        object.__setattr__(self, "tasks", tuple(tasks))
        object.__setattr__(self, "_local", types.MappingProxyType(local))
        object.__setattr__(self, "_global", types.MappingProxyType(to_global))

    @classmethod
    def from_tasks(cls, tasks: Iterable[TaskSpec]) -> ActionUnion:
        """Build the union from ``[(env_id, env_kwargs), ...]`` (a bare id means no kwargs)."""
        union: dict[int, None] = {}
        per_task: dict[str, tuple[int, ...]] = {}
        for env_id, env_kwargs in _task_list(tasks):
            acts = task_actions(env_id, env_kwargs)
            if env_id in per_task:
                if per_task[env_id] != acts:
                    raise ValueError(
                        f"ActionUnion: {env_id} appears with two different action sets "
                        f"({list(per_task[env_id])} and {list(acts)}); tasks are keyed by id"
                    )
                continue
            per_task[env_id] = acts
            union.update(dict.fromkeys(acts))
        return cls(actions=tuple(union), tasks=tuple(per_task.items()))

    @property
    def size(self) -> int:
        """Number of actions in the union (the policy head's width)."""
        return len(self.actions)

    @property
    def task_ids(self) -> tuple[str, ...]:
        """The env ids this union covers, in the order given."""
        return tuple(env_id for env_id, _ in self.tasks)

    def _table(self, env_id: str, tables: Mapping[str, np.ndarray]) -> np.ndarray:
        """Look up a per-task table, with a clear error for an unknown task."""
        try:
            return tables[env_id]
        except KeyError:
            raise ValueError(
                f"ActionUnion has no task {env_id!r}; tasks: {', '.join(self.task_ids)}"
            ) from None

    def local_actions(self, env_id: str) -> tuple[int, ...]:
        """The task's own action set (NLE values, env order)."""
        self._table(env_id, self._local)
        return dict(self.tasks)[env_id]

    def mask(self, env_id: str) -> np.ndarray:
        """Boolean ``[size]`` array: True where the union action is legal for the task."""
        return self._table(env_id, self._local) >= 0

    def global_indices(self, env_id: str) -> np.ndarray:
        """Union index of each of the task's local actions, in local order (``[n_local]``)."""
        return self._table(env_id, self._global).copy()

    def to_local(self, env_id: str, global_actions: np.ndarray | int) -> np.ndarray:
        """Map union indices to the task's own action indices; raise ValueError if illegal."""
        table = self._table(env_id, self._local)
        g = np.asarray(global_actions)
        if g.dtype.kind not in "iu":
            raise ValueError(f"{env_id}: actions must be integers, got dtype {g.dtype}")
        if g.size and (g.min() < 0 or g.max() >= self.size):
            raise ValueError(f"{env_id}: action index out of range [0, {self.size}): {g}")
        local = table[g]
        if g.size and local.min() < 0:
            bad = sorted({int(x) for x in np.atleast_1d(g)[np.atleast_1d(local) < 0]})
            names = ", ".join(f"{i} ({action_name(self.actions[i])})" for i in bad)
            raise ValueError(f"{env_id}: union actions not legal for this task: {names}")
        return local

    def to_global(self, env_id: str, local_actions: np.ndarray | int) -> np.ndarray:
        """Map the task's own action indices to union indices (the inverse of :meth:`to_local`)."""
        glob = self._table(env_id, self._global)
        loc = np.asarray(local_actions)
        if loc.dtype.kind not in "iu" or (loc.size and (loc.min() < 0 or loc.max() >= len(glob))):
            raise ValueError(f"{env_id}: local actions must be integers in [0, {len(glob)})")
        return glob[loc]

    def names(self) -> tuple[str, ...]:
        """Readable union action names, e.g. ``"CompassDirection.N"``, ``"Command.KICK"``."""
        return tuple(action_name(a) for a in self.actions)

    def to_dict(self) -> dict[str, Any]:
        """Plain lists and strings only (msgpack/JSON/YAML safe); inverse of :meth:`from_dict`."""
        return {
            "actions": list(self.actions),
            "tasks": [[env_id, list(acts)] for env_id, acts in self.tasks],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ActionUnion:
        """Rebuild from :meth:`to_dict` output; raise ValueError on a malformed mapping."""
        try:
            actions = tuple(_as_int(a) for a in data["actions"])
            tasks = tuple((_as_str(t[0]), tuple(_as_int(a) for a in t[1])) for t in data["tasks"])
        except (KeyError, IndexError, TypeError) as exc:
            raise ValueError(f"malformed ActionUnion mapping: {exc!r}") from exc
        return cls(actions=actions, tasks=tasks)


def _as_int(value: Any) -> int:
    """Strict int conversion for decoded data (bools and floats are rejected)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"expected an int, got {value!r}")
    return int(value)


def _as_str(value: Any) -> str:
    """Strict str conversion for decoded data (msgpack may hand back bytes)."""
    if isinstance(value, bytes):
        return value.decode()
    if not isinstance(value, str):
        raise TypeError(f"expected a str, got {value!r}")
    return value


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
    """

    def __init__(
        self,
        env_id: str,
        observation: str | ObservationPreset,
        env_kwargs: Mapping[str, Any] | None = None,
        seed: int | None = None,
        max_episode_steps: int | None = None,
    ) -> None:
        """Build the env; see :func:`make_minihack`."""
        self._closed = True  # so close()/__del__ are safe if construction fails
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

        self._env = _construct(env_id, kwargs, self.preset.observation_keys)
        self._closed = False
        nle_env = self._env.unwrapped
        try:
            limit = int(nle_env._max_episode_steps)
            nle_env._max_episode_steps = limit + 1  # NLE aborts one step after us: module doc
        except AttributeError as exc:  # pragma: no cover - guards against an NLE API change
            self.close()
            raise RuntimeError(f"{env_id}: NLE env lacks _max_episode_steps (API change?)") from exc
        self.max_episode_steps: int = limit
        self.actions: tuple[int, ...] = _actions_of(nle_env)
        with _ACTIONS_LOCK:
            _ACTIONS_CACHE.setdefault(_cache_key(env_id, env_kwargs), self.actions)
        self.num_actions: int = len(self.actions)
        self.observation_space: gym.spaces.Box = self.preset.space
        has_manager = getattr(nle_env, "reward_manager", None) is not None
        self._reward_lose = 0.0 if has_manager else float(getattr(nle_env, "reward_lose", 0.0))
        self._pending_seed = seed
        self._seed_stream: np.random.Generator | None = None
        self._steps = 0
        self._needs_reset = True

    @property
    def gym_env(self) -> gym.Env:
        """The wrapped MiniHack env (for inspection; stepping it directly bypasses this wrapper)."""
        return self._env

    @property
    def closed(self) -> bool:
        """True once :meth:`close` has run."""
        return self._closed

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Start a new episode and return its first observation."""
        if self._closed:
            raise RuntimeError(f"{self.env_id}: reset() on a closed env")
        if seed is None:
            seed = self._pending_seed
        self._pending_seed = None
        if seed is not None:
            self._seed_stream = np.random.default_rng(seed)
        if self._seed_stream is not None:
            core, disp = _next_nle_seeds(self._seed_stream)
            self._env.unwrapped.seed(core, disp, reseed=False)
        raw, _ = self._env.reset()
        self._steps = 0
        self._needs_reset = False
        return self.preset.transform(raw)

    def step(self, local_action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Take the task's action ``local_action`` (in ``[0, num_actions)``)."""
        if self._needs_reset:
            state = "closed" if self._closed else "not reset since the last episode ended"
            raise RuntimeError(f"{self.env_id}: step() on an env that is {state}")
        action = operator.index(local_action)
        if not 0 <= action < self.num_actions:
            raise ValueError(f"{self.env_id}: action {action} not in [0, {self.num_actions})")
        raw, reward, done, nle_truncated, info = self._env.step(action)
        self._steps += 1
        status = int(info["end_status"])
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
        return self.preset.transform(raw), float(reward), terminated, truncated, info

    def close(self) -> None:
        """Close the NLE env and remove its temporary directory; safe to call more than once."""
        if self._closed:
            return
        self._closed = True
        self._needs_reset = True
        self._env.close()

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
            f"actions={self.num_actions}, max_episode_steps={self.max_episode_steps})"
        )


def make_minihack(
    env_id: str,
    observation: str | ObservationPreset,
    env_kwargs: Mapping[str, Any] | None = None,
    seed: int | None = None,
    max_episode_steps: int | None = None,
) -> MiniHackEnv:
    """Build a MiniHack task with an observation preset (``"glyph-crop"`` or ``"pixel84"``).

    ``env_kwargs`` go to the MiniHack constructor (e.g. ``reward_win``, ``reward_lose``,
    ``penalty_step``, ``max_episode_steps``); an unknown key is a ValueError naming the task
    and key. ``max_episode_steps`` overrides the task's own limit (it may also be given in
    ``env_kwargs``, but not both with different values). ``seed`` makes the env's stream of
    episodes reproducible (see :class:`MiniHackEnv`).
    """
    return MiniHackEnv(
        env_id, observation, env_kwargs, seed=seed, max_episode_steps=max_episode_steps
    )
