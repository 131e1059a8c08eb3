"""Policy networks, built from the plain ``model:`` mapping of a config file.

``build_model(config, obs_space, action_space)`` looks up ``config["arch"]`` in a registry of
builders. Each builder validates its own keys and raises :class:`ModelConfigError` naming the key
that is wrong, so a bad ``model:`` block fails at load, not mid-run.
"""
from __future__ import annotations

import importlib
from typing import Any, Callable, Mapping

import gymnasium as gym

from learner.models.base import ActorCritic, ModelOutput
from learner.models.errors import ModelConfigError


# arch name -> "module:function"; imported lazily so that importing learner.models stays cheap.
_BUILDERS: dict[str, str] = {
    "cnn": "learner.models.plain:build_cnn",
    "mlp": "learner.models.plain:build_mlp",
    "dpnet-mlp": "learner.models.dpnet:build_dpnet_mlp",
    "dpnet-cnn": "learner.models.dpnet:build_dpnet_cnn",
}


def available_archs() -> list[str]:
    """The architecture names ``build_model`` accepts."""
    return sorted(_BUILDERS)


def _resolve(arch: str) -> Callable[..., ActorCritic]:
    if arch not in _BUILDERS:
        raise ModelConfigError(f"model.arch: unknown architecture {arch!r}; expected one of {available_archs()}")
    module, func = _BUILDERS[arch].split(":")
    return getattr(importlib.import_module(module), func)


def build_model(config: Mapping[str, Any], obs_space: gym.Space, action_space: gym.Space) -> ActorCritic:
    """Build the actor-critic network that ``config`` (a ``model:`` block) describes.

    Args:
        config: plain mapping with at least ``arch``; ``normalize_obs: true`` (and ``normalize_clip``) wraps
            the network in running observation normalisation; the other keys belong to the architecture.
        obs_space: a ``gymnasium.spaces.Box`` (integer dtype for glyph ids, uint8 for pixels, float for vectors).
        action_space: ``Discrete(A)`` (categorical head over the task set's union action space) or
            ``Box(shape=(A,))`` (diagonal Gaussian head).
    """
    if not isinstance(config, Mapping) or "arch" not in config:
        raise ModelConfigError("model: expected a mapping with an 'arch' key")
    builder = _resolve(str(config["arch"]))
    params = {k: v for k, v in config.items() if k not in ("arch", "normalize_obs", "normalize_clip")}
    model = builder(params, obs_space, action_space)
    if config.get("normalize_obs", False):
        import numpy as np

        from learner.models.normalize import NormalizedActorCritic

        if not np.issubdtype(np.dtype(obs_space.dtype), np.floating):
            raise ModelConfigError("model.normalize_obs: only float observations can be normalised")
        model = NormalizedActorCritic(model, tuple(obs_space.shape), float(config.get("normalize_clip", 10.0)))
    return model


__all__ = ["ActorCritic", "ModelOutput", "ModelConfigError", "available_archs", "build_model"]
