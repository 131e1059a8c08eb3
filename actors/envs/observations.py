"""Observation presets: which raw MiniHack keys an env computes and how they become one array.

A preset names the raw observation keys the environment must produce (MiniHack only computes the
keys it is asked for, so asking for fewer is the main lever on env speed), the gymnasium ``Box``
the policy sees, and a pure ``transform(raw_obs_dict) -> np.ndarray``.

- ``glyph-crop``: the agent-centred 9x9 ``glyphs_crop`` as int16 glyph ids in ``[0, MAX_GLYPH]``,
  meant for an embedding layer. Cheapest preset.
- ``pixel84``: the paper's image input (Appendix D, 3x84x84; the CORA MiniHack setting): the 9x9
  pixel crop (9 tiles of 16 px = 144x144x3 RGB), zero-padded by 2 px on each side (148x148),
  resized to 84x84 with area interpolation, channels-first uint8 ``[3, 84, 84]``.

- ``glyph-map``: the MiniHack/NLE baseline model's input, packed into ONE flat int16 vector of
  ``GLYPH_MAP_SIZE = 21*79 + 9*9 + 27 = 1767`` values (the layout below; the model reads the sizes
  from its ``glyph_map:`` block or its defaults, which must agree with these constants: the tests
  check that ``learner.models.glyph_map`` and this module agree)::

      [0, 1659)     glyphs       the full 21x79 glyph map, row-major (row y, column x), ids in [0, MAX_GLYPH]
      [1659, 1740)  glyphs_crop  the 9x9 agent-centred crop, row-major, ids in [0, MAX_GLYPH]
      [1740, 1767)  blstats      NLE's 27 bottom-line stats, each scaled to [0, 1] as below and sent
                                 as fixed point: round(BLSTATS_ONE * f), BLSTATS_ONE = 8192 (int16)

  Per-field scaling ``f`` (:data:`BLSTATS_SCALING`, NLE 1.3.0 order ``NLE_BL_X`` .. ``NLE_BL_ALIGN``):
  ``lin(lo, hi)`` is ``clip((v - lo) / (hi - lo), 0, 1)``; ``log(hi)`` is
  ``clip(log1p(max(v, 0)) / log1p(hi), 0, 1)`` for the unbounded counters (score, gold, experience
  points, turn). The condition bit mask (13 bits) is ``lin(0, 8192)``, so its wire value is the mask
  itself. Deterministic, no running statistics; the model only divides by ``BLSTATS_ONE``.

``pixel84`` asks MiniHack for ``glyphs_crop`` only and renders the tiles itself with one vectorised
lookup. The result is bit-identical to MiniHack's own ``pixel_crop`` (the tests check this) but
MiniHack's renderer concatenates 81 tiles in a Python loop, which costs more than the game step.
"""

from __future__ import annotations

import functools
import math
import types
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

__all__ = [
    "BLSTATS_ONE",
    "BLSTATS_SCALING",
    "BLSTATS_SIZE",
    "CROP_SIZE",
    "GLYPH_MAP_SIZE",
    "MAP_SHAPE",
    "MAX_GLYPH",
    "OBSERVATION_PRESETS",
    "PIXEL84_PAD",
    "PIXEL84_SIZE",
    "TILE_PIXELS",
    "ObservationPreset",
    "get_preset",
    "render_glyph_crop",
    "scale_blstats",
]

CROP_SIZE = 9
"""Side of MiniHack's agent-centred crop (its default ``obs_crop_h``/``obs_crop_w``)."""
MAX_GLYPH = 5976
"""``nle.nethack.MAX_GLYPH`` for nle 1.3.0 (checked in the tests); real glyph ids are below it."""
TILE_PIXELS = 16
"""Side of one MiniHack tile in pixels."""
PIXEL84_PAD = 2
"""Zero padding in pixels added on each side of the 144x144 crop before resizing."""
PIXEL84_SIZE = 84
"""Output side of the ``pixel84`` preset."""
MAP_SHAPE = (21, 79)
"""NLE's glyph map (``nle.nethack.DUNGEON_SHAPE``, checked in the tests)."""
BLSTATS_SIZE = 27
"""``nle.nethack.BLSTATS_SHAPE[0]`` for nle 1.3.0 (checked in the tests)."""
GLYPH_MAP_SIZE = MAP_SHAPE[0] * MAP_SHAPE[1] + CROP_SIZE * CROP_SIZE + BLSTATS_SIZE
"""Length of a ``glyph-map`` observation (1767): map, then crop, then scaled blstats."""
BLSTATS_ONE = 8192
"""The wire value of a scaled blstat of 1.0 (fixed point, 13 fractional bits; int16-safe)."""
BLSTATS_SCALING: tuple[tuple[str, str, float, float], ...] = (
    # (NLE field, kind, lo, hi): "lin" -> (v - lo) / (hi - lo); "log" -> log1p(v) / log1p(hi); clipped to [0, 1]
    ("x", "lin", 0, 78), ("y", "lin", 0, 20), ("str25", "lin", 0, 25), ("str125", "lin", 0, 125),
    ("dex", "lin", 0, 25), ("con", "lin", 0, 25), ("int", "lin", 0, 25), ("wis", "lin", 0, 25),
    ("cha", "lin", 0, 25), ("score", "log", 0, 1e5), ("hp", "lin", 0, 100), ("hpmax", "lin", 0, 100),
    ("depth", "lin", 0, 50), ("gold", "log", 0, 1e4), ("energy", "lin", 0, 100), ("energymax", "lin", 0, 100),
    ("ac", "lin", -20, 20), ("hit_dice", "lin", 0, 30), ("xp_level", "lin", 0, 30), ("exp_points", "log", 0, 1e6),
    ("time", "log", 0, 1e5), ("hunger", "lin", 0, 6), ("capacity", "lin", 0, 5), ("dungeon", "lin", 0, 10),
    ("level", "lin", 0, 50), ("condition", "lin", 0, 8192), ("alignment", "lin", -1, 1),
)
"""How each of the 27 blstats becomes a value in [0, 1] (see the module docstring)."""

RawObservation = Mapping[str, np.ndarray]


@dataclass(frozen=True)
class ObservationPreset:
    """A named observation pipeline: the raw keys to request, the output space and the transform."""

    name: str
    observation_keys: tuple[str, ...]
    space: gym.spaces.Box = field(compare=False)
    transform: Callable[[RawObservation], np.ndarray] = field(compare=False, repr=False)
    description: str = field(default="", compare=False)


def _glyph_crop(raw: RawObservation) -> np.ndarray:
    """Return a C-contiguous int16 copy of ``raw["glyphs_crop"]`` (NLE may reuse its buffers)."""
    return np.array(raw["glyphs_crop"], dtype=np.int16, order="C", copy=True)


@functools.cache
def _tile_tables() -> tuple[np.ndarray, np.ndarray]:
    """Build (glyph id -> tile index, tile index -> 16x16x3 RGB) from MiniHack's tile set, once.

    One extra all-black tile backs ``MAX_GLYPH`` (NLE's "no glyph" value) so the lookup never
    goes out of range; MiniHack itself would assert on it.
    """
    import os
    import pickle
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # minihack imports the deprecated pkg_resources
        import minihack.tiles
        from minihack.tiles import glyph2tile

    # The tile set MiniHack's GlyphMapper loads (a file of the installed package, not wire
    # data); read here so the file is closed promptly.
    path = os.path.join(os.path.dirname(minihack.tiles.__file__), "tiles.pkl")
    with open(path, "rb") as f:
        tiles = pickle.load(f)  # dict tile index -> (16, 16, 3) uint8
    n_tiles = max(tiles) + 1
    tile_rgb = np.zeros((n_tiles + 1, TILE_PIXELS, TILE_PIXELS, 3), dtype=np.uint8)
    for index, rgb in tiles.items():
        tile_rgb[index] = rgb
    glyph_to_tile = np.full(MAX_GLYPH + 1, n_tiles, dtype=np.int32)
    glyph_to_tile[: len(glyph2tile)] = np.asarray(glyph2tile, dtype=np.int32)
    tile_rgb.setflags(write=False)
    glyph_to_tile.setflags(write=False)
    return glyph_to_tile, tile_rgb


def render_glyph_crop(glyphs: np.ndarray) -> np.ndarray:
    """Render an ``[h, w]`` glyph array to ``[16h, 16w, 3]`` uint8 RGB, as MiniHack's pixel_crop."""
    glyph_to_tile, tile_rgb = _tile_tables()
    h, w = glyphs.shape
    tiles = tile_rgb[glyph_to_tile[glyphs]]  # [h, w, 16, 16, 3]
    return tiles.transpose(0, 2, 1, 3, 4).reshape(h * TILE_PIXELS, w * TILE_PIXELS, 3)


def _pixel84(raw: RawObservation) -> np.ndarray:
    """Render the glyph crop, pad 2 px with black, area-resize to 84x84, return ``[3, 84, 84]``."""
    try:
        import cv2
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError(
            "the 'pixel84' observation preset needs OpenCV: pip install opencv-python-headless"
        ) from exc
    image = render_glyph_crop(raw["glyphs_crop"])
    pad = PIXEL84_PAD
    padded = cv2.copyMakeBorder(image, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=(0, 0, 0))
    small = cv2.resize(padded, (PIXEL84_SIZE, PIXEL84_SIZE), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(small.transpose(2, 0, 1))


_BL_LO = np.array([0.0 if kind == "log" else lo for _, kind, lo, _ in BLSTATS_SCALING])
_BL_MUL = BLSTATS_ONE / np.array([np.log1p(hi) if kind == "log" else hi - lo for _, kind, lo, hi in BLSTATS_SCALING])
_BL_OFF = _BL_LO * _BL_MUL
_BL_LOGS = tuple((i, float(_BL_MUL[i])) for i, (_, kind, _, _) in enumerate(BLSTATS_SCALING) if kind == "log")


def scale_blstats(blstats: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """NLE's 27 raw blstats -> int16 fixed point ``round(BLSTATS_ONE * f)`` with ``f`` in [0, 1] (into
    ``out`` if given). Few numpy calls (about 3 us; ``np.clip`` alone costs 2): it runs on every step."""
    raw = np.asarray(blstats)
    v = raw * _BL_MUL  # a fresh float64 array
    v -= _BL_OFF
    for i, mul in _BL_LOGS:  # 4 counters: scalar math is cheaper than 4 numpy calls
        x = raw.item(i)
        v[i] = math.log1p(x) * mul if x > 0 else 0.0
    np.maximum(v, 0.0, out=v)
    np.minimum(v, BLSTATS_ONE, out=v)
    np.rint(v, out=v)
    if out is None:
        return v.astype(np.int16)
    out[...] = v
    return out


_MAP_END = MAP_SHAPE[0] * MAP_SHAPE[1]
_CROP_END = _MAP_END + CROP_SIZE * CROP_SIZE


def _glyph_map(raw: RawObservation) -> np.ndarray:
    """Pack ``glyphs``, ``glyphs_crop`` and scaled ``blstats`` into one int16 vector (module docstring)."""
    out = np.empty(GLYPH_MAP_SIZE, dtype=np.int16)
    out[:_MAP_END] = raw["glyphs"].reshape(-1)
    out[_MAP_END:_CROP_END] = raw["glyphs_crop"].reshape(-1)
    scale_blstats(raw["blstats"], out[_CROP_END:])
    return out


def _glyph_map_space() -> gym.spaces.Box:
    low = np.zeros(GLYPH_MAP_SIZE, dtype=np.int16)
    high = np.full(GLYPH_MAP_SIZE, MAX_GLYPH, dtype=np.int16)
    high[_CROP_END:] = BLSTATS_ONE
    return gym.spaces.Box(low=low, high=high, dtype=np.int16)


OBSERVATION_PRESETS: Mapping[str, ObservationPreset] = types.MappingProxyType(
    {
        "glyph-crop": ObservationPreset(
            name="glyph-crop",
            observation_keys=("glyphs_crop",),
            space=gym.spaces.Box(
                low=0, high=MAX_GLYPH, shape=(CROP_SIZE, CROP_SIZE), dtype=np.int16
            ),
            transform=_glyph_crop,
            description="9x9 agent-centred glyph ids (int16), for an embedding layer",
        ),
        "pixel84": ObservationPreset(
            name="pixel84",
            observation_keys=("glyphs_crop",),
            space=gym.spaces.Box(
                low=0, high=255, shape=(3, PIXEL84_SIZE, PIXEL84_SIZE), dtype=np.uint8
            ),
            transform=_pixel84,
            description="9x9 pixel crop padded 2 px, area-resized to 3x84x84 uint8 (the paper's)",
        ),
        "glyph-map": ObservationPreset(
            name="glyph-map",
            observation_keys=("glyphs", "glyphs_crop", "blstats"),
            space=_glyph_map_space(),
            transform=_glyph_map,
            description="21x79 glyph map + 9x9 crop + 27 scaled blstats, packed in one int16 vector of 1767",
        ),
    }
)
"""Preset name -> :class:`ObservationPreset` (read-only)."""


def get_preset(name: str) -> ObservationPreset:
    """Return the preset called ``name``; raise ValueError listing the valid names otherwise."""
    try:
        return OBSERVATION_PRESETS[name]
    except (KeyError, TypeError):
        valid = ", ".join(sorted(OBSERVATION_PRESETS))
        raise ValueError(f"unknown observation preset {name!r}; valid presets: {valid}") from None
