"""The torch-free parts of the ``model:`` block's parsing, shared by the architecture parsers.

Config loading validates a ``model:`` block (:mod:`learner.models.config`) in processes that never build a
network: ``dpnet run``'s supervisor, ``dpnet submit``, ``dpnet check`` before it builds. Everything those
parsers need lives here, without torch, so that validating a config does not import it:

- :func:`check_head_gain`: a ``policy_head_gain`` / ``value_head_gain`` value;
- :class:`CoreConfig`, :data:`NO_CORE`, :func:`parse_core`, :func:`read_core`: the ``core:`` block
  (the LSTM itself is :mod:`learner.models.core`, which re-exports these names);
- :class:`GlyphMapConfig`, :func:`parse_glyph_map` and the glyph-map layout's default sizes: the
  ``glyph_map:`` block (its encoders are :mod:`learner.models.glyph_map`, which re-exports them);
- :data:`NUM_GLYPHS`: the glyph embedding's table size (re-exported by :mod:`learner.models.inputs`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from learner.models.errors import ModelConfigError
from learner.models.keys import KeyReader

NUM_GLYPHS = 5977  # nle.nethack.MAX_GLYPH + 1


def check_head_gain(value: Any, key: str) -> float | str | None:
    """Validate a ``policy_head_gain`` / ``value_head_gain`` value: "default", null, or a number >= 0.

    ``key`` is the key path used in the error message.
    """
    if value == "default" or value is None:
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0:
        raise ModelConfigError(f"{key}: expected a number >= 0 or null, got {value!r}")
    return float(value)


# -- model.core -------------------------------------------------------------------------------------------
CORE_KINDS = ("none", "lstm")
DEFAULT_HIDDEN = 256


@dataclass(frozen=True)
class CoreConfig:
    """A valid ``model.core`` block: ``kind`` ``"none"`` or ``"lstm"`` with ``hidden`` units."""

    kind: str = "none"
    hidden: int = 0

    @property
    def recurrent(self) -> bool:
        return self.kind != "none"


NO_CORE = CoreConfig()


def parse_core(value: Any, key: str = "model.core") -> CoreConfig:
    """Validate a ``core`` value (None: no core) found at key path ``key``."""
    if value is None:
        return NO_CORE
    r = KeyReader(value, key)
    kind = r.choice("kind", "none", CORE_KINDS)
    if kind == "none":
        r.finish()  # a `hidden` without a core is a mistake worth naming
        return NO_CORE
    hidden = int(r.integer("hidden", DEFAULT_HIDDEN, minimum=1))  # type: ignore[arg-type]
    r.finish()
    return CoreConfig(kind, hidden)


def read_core(r: KeyReader) -> CoreConfig:
    """The ``core`` key of the block ``r`` reads."""
    return parse_core(r.raw("core", None), r.key("core"))


# -- glyph_map: (see learner.models.glyph_map) ------------------------------------------------------------
MAP_SHAPE = (21, 79)
CROP_SHAPE = (9, 9)
BLSTATS_SIZE = 27
BLSTATS_ONE = 8192
"""The wire value of a scaled blstat of 1.0 (``actors.envs.observations.BLSTATS_ONE``)."""


@dataclass(frozen=True)
class GlyphMapConfig:
    """A valid ``glyph_map:`` block (see :mod:`learner.models.glyph_map`)."""

    map: tuple[int, int] = MAP_SHAPE
    crop: tuple[int, int] = CROP_SHAPE
    blstats: int = BLSTATS_SIZE
    crop_channels: tuple[int, ...] = (16, 16)
    crop_out: int | None = None
    blstats_hidden: tuple[int, ...] = (32, 32)
    map_pool: tuple[int, int] | None = None
    map_input_pool: tuple[int, int] | None = None

    @property
    def size(self) -> int:
        """Length of the packed observation."""
        return self.map[0] * self.map[1] + self.crop[0] * self.crop[1] + self.blstats


def _pair(r: KeyReader, name: str, default: tuple[int, int] | None, what: str) -> tuple[int, int] | None:
    value = r.raw(name, default)
    if value is None and default is None:
        return None
    if not (isinstance(value, (list, tuple)) and len(value) == 2
            and all(isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 4096 for v in value)):
        raise ModelConfigError(f"{r.key(name)}: expected {what}, got {value!r}")
    return int(value[0]), int(value[1])


def parse_glyph_map(value: Any, path: str) -> GlyphMapConfig | None:
    """Validate a ``glyph_map:`` block (None stays None: the defaults apply if the observation is one)."""
    if value is None:
        return None
    r, d = KeyReader(value, path), GlyphMapConfig()
    r.used.discard("arch")
    cfg = GlyphMapConfig(
        map=_pair(r, "map", d.map, "[height, width]"),  # type: ignore[arg-type]
        crop=_pair(r, "crop", d.crop, "[height, width]"),  # type: ignore[arg-type]
        blstats=int(r.integer("blstats", d.blstats, minimum=0)),  # type: ignore[arg-type]
        crop_channels=r.int_list("crop_channels", d.crop_channels, allow_empty=True),
        crop_out=r.integer("crop_out", None, minimum=1),
        blstats_hidden=r.int_list("blstats_hidden", d.blstats_hidden, allow_empty=True),
        map_pool=_pair(r, "map_pool", None, "null or [kernel, stride]"),
        map_input_pool=_pair(r, "map_input_pool", None, "null or [kernel, stride]"))
    r.finish()
    if 2 * len(cfg.crop_channels) >= min(cfg.crop):
        raise ModelConfigError(f"{r.key('crop_channels')}: {len(cfg.crop_channels)} valid 3x3 convolutions "
                               f"leave nothing of a {list(cfg.crop)} crop")
    return cfg
