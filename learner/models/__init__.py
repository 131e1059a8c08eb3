"""Policy networks, built from the ``model:`` block of a config file.

``parse_model_config(mapping)`` validates a block into a typed, frozen :class:`ModelConfig` (config
loading does this, so a bad ``model:`` key fails at load with its key path);
``build_model(config, obs_space, action_space)`` builds the network from a ``ModelConfig`` or a plain
mapping (parsed first), adding the checks that need the spaces. Errors are :class:`ModelConfigError`
and name the key that is wrong.

Importing the package (or :mod:`learner.models.config`, which the config loader uses to check a
``model:`` block) does not import torch: :class:`ActorCritic` and :class:`ModelOutput` load from
:mod:`learner.models.base` on first access, and :func:`build_model` imports the builders when called, so
that validating a config (``dpnet run``'s supervisor, ``dpnet submit``) stays light.
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any, Mapping, Union

from learner.models.config import ARCHS, ModelConfig, available_archs, load_function, parse_model_config
from learner.models.errors import ModelConfigError

if TYPE_CHECKING:
    import gymnasium as gym

    from learner.models.base import ActorCritic, ModelOutput

#: public names loaded from their module on first access (PEP 562): they need torch
_LAZY = {"ActorCritic": "learner.models.base", "ModelOutput": "learner.models.base"}


def __getattr__(name: str) -> Any:
    """Load ``ActorCritic`` / ``ModelOutput`` (and torch) on first access."""
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(_LAZY[name]), name)
    globals()[name] = value
    return value


def build_model(config: Union[ModelConfig, Mapping[str, Any]], obs_space: gym.Space,
                action_space: gym.Space) -> ActorCritic:
    """Build the actor-critic network that ``config`` (a ``model:`` block) describes.

    Args:
        config: a :class:`ModelConfig`, or a plain mapping with at least ``arch`` (validated by
            :func:`parse_model_config`); ``normalize_obs: true`` (and ``normalize_clip``) wraps the network
            in running observation normalisation; the other keys belong to the architecture.
        obs_space: a ``gymnasium.spaces.Box`` (integer dtype for glyph ids, uint8 for pixels, float for vectors).
        action_space: ``Discrete(A)`` (categorical head over the task set's union action space) or
            ``Box(shape=(A,))`` (diagonal Gaussian head).
    """
    cfg = parse_model_config(config)
    model = load_function(ARCHS[cfg.arch][1])(cfg.arch_params(), obs_space, action_space)
    if cfg.normalize_obs:
        import numpy as np

        from learner.models.normalize import NormalizedActorCritic

        if not np.issubdtype(np.dtype(obs_space.dtype), np.floating):
            raise ModelConfigError("model.normalize_obs: only float observations can be normalised")
        model = NormalizedActorCritic(model, tuple(obs_space.shape), cfg.normalize_clip)
    return model


__all__ = ["ActorCritic", "ModelConfig", "ModelOutput", "ModelConfigError", "available_archs", "build_model",
           "parse_model_config"]
