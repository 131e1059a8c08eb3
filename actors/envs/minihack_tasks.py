"""MiniHack's task registry as the actors see it: ids, construction from the spec, action sets.

- :data:`PAPER_TASKS` are the paper's ten tasks; :func:`registered_minihack_ids` all MiniHack ids.
- Action sets differ per task: the navigation tasks use the 8 compass moves; Corridor-R2/R3 add
  OPEN, KICK and SEARCH (11 actions). :func:`task_actions` reads (and caches) a task's set.
- Envs are built from the gymnasium spec's entry point rather than ``gym.make``: ``gym.make``
  takes ``max_episode_steps`` for its own ``TimeLimit`` wrapper instead of passing it to the env,
  and its env checker adds per-step overhead. MiniHack registers no other wrappers. Unknown ids
  and kwargs are ValueErrors naming close matches.
"""

from __future__ import annotations

import contextlib
import difflib
import functools
import inspect
import threading
import types
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym

__all__ = ["MINIHACK_PREFIX", "PAPER_TASKS", "TaskSpec", "action_name", "actions_of", "construct_env",
           "registered_minihack_ids", "remember_task_actions", "task_actions"]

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


def construct_env(
    env_id: str, env_kwargs: Mapping[str, Any], observation_keys: Sequence[str]
) -> gym.Env:
    """Build the raw MiniHack env from its spec's entry point (the wrapper owns ``observation_keys``);
    an unknown id or kwarg is a ValueError naming close matches."""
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
        if "options" in kwargs:  # the user's own NetHack options, as given
            return creator(**kwargs)
        with _quiet_episode_end():
            return creator(**kwargs)
    except TypeError as exc:
        raise ValueError(f"{env_id}: invalid env_kwargs {sorted(env_kwargs)}: {exc}") from exc


# NetHack's end-of-game disclosure: MiniHack sets "disclose:+i +a +v +g +c +o", so at every episode end NLE
# pages through six disclosure windows (inventory, attributes, vanquished, genocided, conduct, overview)
# while it quits the game: about 0.3 ms of CPU per episode, a sixth of an episode's cost once episodes are
# a few steps long. "-" answers "no" without asking. Observations, rewards, flags and end statuses are
# unchanged on every step (the windows come after the last observation; tests/actors/envs/
# test_episode_end.py checks all ten paper tasks, deaths included, against MiniHack's own options).
QUIET_DISCLOSE = "disclose:-i -a -v -g -c -o"
_OPTIONS_LOCK = threading.Lock()


@contextlib.contextmanager
def _quiet_episode_end() -> Any:
    """Build MiniHack envs with :data:`QUIET_DISCLOSE` in place of MiniHack's disclose option, keeping the
    rest of MiniHack's own option logic (autopickup, pet): MiniHack reads the module-level default
    ``minihack.base.MH_NETHACKOPTIONS`` when an env is constructed, so it is swapped for the construction
    only (under a lock; restored even on error)."""
    import minihack.base as mh_base

    with _OPTIONS_LOCK:
        original = mh_base.MH_NETHACKOPTIONS
        mh_base.MH_NETHACKOPTIONS = tuple(
            QUIET_DISCLOSE if str(o).startswith("disclose:") else o for o in original)
        try:
            yield
        finally:
            mh_base.MH_NETHACKOPTIONS = original


_ACTIONS_CACHE: dict[tuple[str, Any], tuple[int, ...]] = {}
_ACTIONS_LOCK = threading.Lock()


def actions_of(raw_env: gym.Env) -> tuple[int, ...]:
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
    raw = construct_env(env_id, dict(env_kwargs or {}), ("glyphs_crop",))
    try:
        actions = actions_of(raw)
    finally:
        raw.close()
    with _ACTIONS_LOCK:
        _ACTIONS_CACHE[key] = actions
    return actions


def remember_task_actions(env_id: str, env_kwargs: Mapping[str, Any] | None, actions: tuple[int, ...]) -> None:
    """Cache the action set of an env built elsewhere, so :func:`task_actions` need not build one."""
    with _ACTIONS_LOCK:
        _ACTIONS_CACHE.setdefault(_cache_key(env_id, env_kwargs), actions)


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
