"""Observation presets: which raw MiniHack keys an env computes and how they become one array.

A preset names the raw observation keys the environment must produce (MiniHack only computes the
keys it is asked for, so asking for fewer is the main lever on env speed), the gymnasium ``Box``
the policy sees, and a pure ``transform(raw_obs_dict) -> np.ndarray``.

- ``glyph-crop``: the agent-centred 9x9 ``glyphs_crop`` as int16 glyph ids in ``[0, MAX_GLYPH]``,
  meant for an embedding layer. Cheapest preset.
- ``pixel84``: the paper's image input (Appendix D, 3x84x84; the CORA MiniHack setting): the 9x9
  pixel crop (9 tiles of 16 px = 144x144x3 RGB), zero-padded by 2 px on each side (148x148),
  resized to 84x84 with area interpolation, channels-first uint8 ``[3, 84, 84]``.

``pixel84`` asks MiniHack for ``glyphs_crop`` only and renders the tiles itself with one vectorised
lookup. The result is bit-identical to MiniHack's own ``pixel_crop`` (the tests check this) but
MiniHack's renderer concatenates 81 tiles in a Python loop, which costs more than the game step.
"""

from __future__ import annotations

import functools
import types
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

__all__ = [
    "CROP_SIZE",
    "MAX_GLYPH",
    "OBSERVATION_PRESETS",
    "PIXEL84_PAD",
    "PIXEL84_SIZE",
    "TILE_PIXELS",
    "ObservationPreset",
    "get_preset",
    "render_glyph_crop",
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
