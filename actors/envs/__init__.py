"""Environment families for the actors, dispatched by env-id prefix.

``make_env("MiniHack-Room-Random-5x5-v0", "pixel84")`` builds a MiniHack task. Other families
plug in through :func:`register_family` (see the HOOK below); factories given as
``"module:function"`` strings are imported on first use, so importing this package stays cheap.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

__all__ = ["ActorEnv", "EnvFactory", "make_env", "register_family", "registered_families"]


class ActorEnv(Protocol):
    """What the actor loop needs from an environment (MiniHackEnv is the reference)."""

    observation_space: gym.spaces.Box

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Start an episode and return its first observation."""
        ...

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Return ``(obs, reward, terminated, truncated, info)``; ``info["success"]`` is a bool."""
        ...

    def close(self) -> None:
        """Release resources; idempotent."""
        ...


EnvFactory = Callable[..., ActorEnv]
"""``factory(env_id, observation, env_kwargs=None, seed=None, max_episode_steps=None)``."""

_FAMILIES: dict[str, EnvFactory | str] = {
    "MiniHack-": "actors.envs.minihack:make_minihack",
    "dpnet/Go1-": "actors.envs.quadruped:make_quadruped",
    # HOOK: other families register here or via register_family(), e.g.
    # "dpnet/Go1-": "actors.envs.<quadruped module>:<factory>",
}


def register_family(prefix: str, factory: EnvFactory | str) -> None:
    """Route env ids starting with ``prefix`` to ``factory`` (a callable or "module:function").

    Registering the same factory again is a no-op; a different factory for a taken prefix is a
    ValueError. The longest matching prefix wins in :func:`make_env`.
    """
    if not prefix:
        raise ValueError("register_family: prefix must be a non-empty string")
    if isinstance(factory, str) and ":" not in factory:
        raise ValueError(f"register_family: {factory!r} is not of the form 'module:function'")
    existing = _FAMILIES.get(prefix)
    if existing is not None and existing != factory:
        raise ValueError(f"register_family: prefix {prefix!r} is already bound to {existing!r}")
    _FAMILIES[prefix] = factory


def registered_families() -> Mapping[str, EnvFactory | str]:
    """A snapshot of prefix -> factory."""
    return dict(_FAMILIES)


def _resolve(factory: EnvFactory | str) -> EnvFactory:
    """Import a "module:function" factory; pass callables through."""
    if not isinstance(factory, str):
        return factory
    module, _, name = factory.partition(":")
    return getattr(importlib.import_module(module), name)


def make_env(
    env_id: str,
    observation: str,
    env_kwargs: Mapping[str, Any] | None = None,
    seed: int | None = None,
    max_episode_steps: int | None = None,
) -> ActorEnv:
    """Build ``env_id`` with the family registered for its prefix; unknown prefix -> ValueError."""
    matches = [p for p in _FAMILIES if env_id.startswith(p)]
    if not matches:
        known = ", ".join(repr(p) for p in sorted(_FAMILIES))
        raise ValueError(f"no environment family for {env_id!r}; known id prefixes: {known}")
    factory = _resolve(_FAMILIES[max(matches, key=len)])
    return factory(
        env_id, observation, env_kwargs=env_kwargs, seed=seed, max_episode_steps=max_episode_steps
    )
