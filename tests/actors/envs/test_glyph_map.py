"""The ``glyph-map`` preset: its space, its layout on real MiniHack observations, the blstats scaling."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from actors.envs import make_env
from actors.envs.minihack_tasks import construct_env
from actors.envs.observations import (
    BLSTATS_ONE,
    BLSTATS_SCALING,
    BLSTATS_SIZE,
    CROP_SIZE,
    GLYPH_MAP_SIZE,
    MAP_SHAPE,
    MAX_GLYPH,
    get_preset,
    scale_blstats,
)

TASKS = ("MiniHack-Room-Random-5x5-v0", "MiniHack-Corridor-R2-v0")
MAP_END = MAP_SHAPE[0] * MAP_SHAPE[1]
CROP_END = MAP_END + CROP_SIZE * CROP_SIZE


def test_constants_match_nle() -> None:
    from nle import nethack

    assert MAP_SHAPE == tuple(nethack.DUNGEON_SHAPE) and (BLSTATS_SIZE,) == tuple(nethack.BLSTATS_SHAPE)
    assert GLYPH_MAP_SIZE == 21 * 79 + 81 + 27 == 1767
    names = [n for n in dir(nethack) if n.startswith("NLE_BL_")]
    assert sorted(getattr(nethack, n) for n in names) == list(range(BLSTATS_SIZE)) == list(range(len(BLSTATS_SCALING)))
    # our field names follow NLE's order (spot checks of the fields whose scaling matters most)
    fields = [f for f, *_ in BLSTATS_SCALING]
    for ours, nle_name in [("x", "X"), ("y", "Y"), ("hp", "HP"), ("hpmax", "HPMAX"), ("ac", "AC"), ("time", "TIME"),
                           ("condition", "CONDITION"), ("alignment", "ALIGN"), ("score", "SCORE"), ("gold", "GOLD")]:
        assert fields.index(ours) == getattr(nethack, f"NLE_BL_{nle_name}")
    assert 2 ** nethack.BL_MASK_BITS == BLSTATS_SCALING[nethack.NLE_BL_CONDITION][3]


def test_space_and_keys() -> None:
    preset = get_preset("glyph-map")
    assert preset.observation_keys == ("glyphs", "glyphs_crop", "blstats")
    space = preset.space
    assert space.shape == (GLYPH_MAP_SIZE,) and space.dtype == np.int16
    assert (space.low == 0).all()
    assert (space.high[:CROP_END] == MAX_GLYPH).all() and (space.high[CROP_END:] == BLSTATS_ONE).all()
    assert BLSTATS_ONE <= np.iinfo(np.int16).max


def test_blstats_scaling_is_the_documented_one() -> None:
    raw = np.zeros(BLSTATS_SIZE, dtype=np.int64)
    raw[0], raw[1], raw[10], raw[11] = 37, 13, 12, 16  # x, y, hp, hpmax
    raw[16], raw[20], raw[25], raw[26] = -30, 99, 5, 1  # ac (clipped at -20), time, condition mask, alignment
    raw[9] = 10 ** 9  # score beyond its log scale: clipped to 1
    out = scale_blstats(raw)
    assert out.dtype == np.int16 and out.shape == (BLSTATS_SIZE,)
    assert out[0] == round(37 / 78 * BLSTATS_ONE) and out[1] == round(13 / 20 * BLSTATS_ONE)
    assert out[10] == round(12 / 100 * BLSTATS_ONE) and out[11] == round(16 / 100 * BLSTATS_ONE)
    assert out[16] == 0 and out[26] == BLSTATS_ONE and out[9] == BLSTATS_ONE
    assert out[20] == round(math.log1p(99) / math.log1p(1e5) * BLSTATS_ONE)
    assert out[25] == 5  # the condition bit mask travels as itself
    for mask in (1, 2, 4, 4096, 8191):  # every mask stays distinct on the wire
        raw[25] = mask
        assert scale_blstats(raw)[25] == mask
    assert ((0 <= out) & (out <= BLSTATS_ONE)).all()


@pytest.mark.parametrize("env_id", TASKS)
def test_transform_packs_map_crop_and_blstats(env_id: str, nle_tmp: Path) -> None:
    preset = get_preset("glyph-map")
    env = construct_env(env_id, {}, preset.observation_keys)
    rng = np.random.default_rng(0)
    try:
        raw, _ = env.reset(seed=1)
        for _ in range(12):
            obs = preset.transform(raw)
            assert obs.shape == (GLYPH_MAP_SIZE,) and obs.dtype == np.int16 and preset.space.contains(obs)
            np.testing.assert_array_equal(obs[:MAP_END].reshape(MAP_SHAPE), raw["glyphs"])
            np.testing.assert_array_equal(obs[MAP_END:CROP_END].reshape(CROP_SIZE, CROP_SIZE), raw["glyphs_crop"])
            np.testing.assert_array_equal(obs[CROP_END:], scale_blstats(raw["blstats"]))
            assert obs.base is None  # a fresh array, not a view of NLE's reused buffers
            raw, _, done, _, _ = env.step(int(rng.integers(env.action_space.n)))
            if done:
                raw, _ = env.reset()
    finally:
        env.close()
    assert not any(nle_tmp.glob("nle*"))


@pytest.mark.parametrize("env_id", TASKS)
def test_the_env_serves_glyph_map_observations(env_id: str, nle_tmp: Path) -> None:
    """From the packed vector alone: the agent's (x, y) in the blstats points at the crop's centre glyph."""
    with make_env(env_id, "glyph-map", {}, seed=2) as env:
        assert env.observation_space.shape == (GLYPH_MAP_SIZE,)
        obs = env.reset()
        for _ in range(10):
            assert env.observation_space.contains(obs)
            grid = obs[:MAP_END].reshape(MAP_SHAPE)
            crop = obs[MAP_END:CROP_END].reshape(CROP_SIZE, CROP_SIZE)
            x = round(int(obs[CROP_END]) * 78 / BLSTATS_ONE)
            y = round(int(obs[CROP_END + 1]) * 20 / BLSTATS_ONE)
            assert grid[y, x] == crop[CROP_SIZE // 2, CROP_SIZE // 2]
            obs, _, terminated, truncated, _ = env.step(0)
            if terminated or truncated:
                obs = env.reset()
    assert not any(nle_tmp.glob("nle*"))
