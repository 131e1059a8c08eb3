"""The ``model:`` keys of the plain ``cnn`` and ``mlp`` baselines, validated into frozen dataclasses.

The defaults (:data:`CNN_DEFAULTS`, :data:`MLP_DEFAULTS`) live here and nowhere else; the builders in
:mod:`learner.models.plain` merge a block over them. Everything that does not depend on the
observation space is checked here, at config load; the builders check the rest (``actor_obs`` ranges
within the observation, ``mean_limit`` only with a Gaussian head).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Optional

from learner.models.dpnet_config import ACTIVATIONS
from learner.models.errors import ModelConfigError
from learner.models.keys import KeyReader
from learner.models.obs_ranges import ObsRanges, check_obs_trunks, parse_obs_ranges
from learner.models.settings import NO_CORE, NUM_GLYPHS, CoreConfig, GlyphMapConfig, check_head_gain, parse_glyph_map, read_core

CNN_DEFAULTS: dict[str, Any] = {
    "embedding_dim": 16, "num_embeddings": NUM_GLYPHS, "channels": [32, 32], "kernel": 3, "stride": 1,
    "padding": 0, "pool": None, "hidden": [128], "activation": "elu", "shared_trunk": True, "init_log_std": 0.0,
    "policy_head_gain": "default", "value_head_gain": "default", "core": None, "glyph_map": None}
"""The plain CNN: the peers' 213k-parameter glyph model (see :mod:`learner.models.plain`)."""

MLP_DEFAULTS: dict[str, Any] = {
    "hidden": [256, 256], "activation": "elu", "shared_trunk": False, "init_log_std": 0.0, "mean_limit": None,
    "policy_head_gain": "default", "value_head_gain": "default", "actor_obs": None, "critic_obs": None,
    "core": None}
"""The plain MLP (see :mod:`learner.models.plain`)."""


@dataclass(frozen=True)
class PlainCNNConfig:
    """A valid ``cnn`` block (every key spelled out)."""

    embedding_dim: int
    num_embeddings: int
    channels: tuple[int, ...]
    kernel: int
    stride: int
    padding: int
    pool: Optional[tuple[int, int]]
    hidden: tuple[int, ...]
    activation: str
    shared_trunk: bool
    init_log_std: float
    policy_head_gain: float | str | None
    value_head_gain: float | str | None
    core: CoreConfig = NO_CORE
    glyph_map: Optional[GlyphMapConfig] = None  # the glyph-map encoders (learner.models.glyph_map)


@dataclass(frozen=True)
class PlainMLPConfig:
    """A valid ``mlp`` block (every key spelled out; ``actor_obs`` / ``critic_obs`` as ranges)."""

    hidden: tuple[int, ...]
    activation: str
    shared_trunk: bool
    init_log_std: float
    mean_limit: Optional[float]
    policy_head_gain: float | str | None
    value_head_gain: float | str | None
    actor_obs: ObsRanges
    critic_obs: ObsRanges
    core: CoreConfig = NO_CORE


def _common(r: KeyReader, defaults: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "activation": r.choice("activation", defaults["activation"], ACTIVATIONS),
        "shared_trunk": r.boolean("shared_trunk", defaults["shared_trunk"]),
        "init_log_std": r.number("init_log_std", defaults["init_log_std"], math.isfinite, "a finite number"),
        "policy_head_gain": check_head_gain(r.raw("policy_head_gain", "default"), r.key("policy_head_gain")),
        "value_head_gain": check_head_gain(r.raw("value_head_gain", "default"), r.key("value_head_gain")),
        "core": read_core(r),
    }


def _pool(r: KeyReader) -> Optional[tuple[int, int]]:
    pool = r.raw("pool", None)
    if pool is None:
        return None
    if not (isinstance(pool, (list, tuple)) and len(pool) == 2
            and all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in pool)):
        raise ModelConfigError(f"{r.key('pool')}: expected null or [kernel, stride], got {pool!r}")
    return int(pool[0]), int(pool[1])


def parse_plain_cnn(params: Mapping[str, Any], path: str = "model") -> PlainCNNConfig:
    """Validate a ``cnn`` block found at key path ``path``."""
    r, d = KeyReader(params, path), CNN_DEFAULTS
    cfg = PlainCNNConfig(
        embedding_dim=int(r.integer("embedding_dim", d["embedding_dim"], minimum=1)),  # type: ignore[arg-type]
        num_embeddings=int(r.integer("num_embeddings", d["num_embeddings"], minimum=1)),  # type: ignore[arg-type]
        channels=r.int_list("channels", d["channels"], allow_empty=True),
        kernel=int(r.integer("kernel", d["kernel"], minimum=1)),  # type: ignore[arg-type]
        stride=int(r.integer("stride", d["stride"], minimum=1)),  # type: ignore[arg-type]
        padding=int(r.integer("padding", d["padding"], minimum=0)),  # type: ignore[arg-type]
        pool=_pool(r), hidden=r.int_list("hidden", d["hidden"], allow_empty=True),
        glyph_map=parse_glyph_map(r.raw("glyph_map", None), r.key("glyph_map")), **_common(r, d))
    r.finish()
    return cfg


def parse_plain_mlp(params: Mapping[str, Any], path: str = "model") -> PlainMLPConfig:
    """Validate an ``mlp`` block found at key path ``path``."""
    r, d = KeyReader(params, path), MLP_DEFAULTS
    limit = r.raw("mean_limit", None)
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, (int, float))
                              or not 0 < limit < math.inf):
        raise ModelConfigError(f"{r.key('mean_limit')}: expected null or a positive number, got {limit!r}")
    cfg = PlainMLPConfig(
        hidden=r.int_list("hidden", d["hidden"], allow_empty=True),
        mean_limit=None if limit is None else float(limit),
        actor_obs=parse_obs_ranges(r.raw("actor_obs", None), r.key("actor_obs")),
        critic_obs=parse_obs_ranges(r.raw("critic_obs", None), r.key("critic_obs")), **_common(r, d))
    r.finish()
    check_obs_trunks(cfg.actor_obs, cfg.critic_obs, cfg.shared_trunk, path)
    if cfg.actor_obs is not None or cfg.critic_obs is not None:
        if not cfg.hidden:
            raise ModelConfigError(f"{r.key('hidden')}: actor_obs / critic_obs need at least one hidden layer")
    return cfg
