"""The direct NLE path (actors/envs/minihack_fast.py) against MiniHack's own step, value for value.

Each pair is one env on the direct path and one built with ``fast=False`` (MiniHack's ``step``/``reset``,
the path every env took before, with NLE's own reset, which reloads NetHack: the direct path keeps it
loaded, :mod:`actors.envs.nethack_image`), same seed, same random actions, a short time limit so episodes end by
truncation as well as by goal and death, and auto-reset as the lockstep envs do it. Observations must be
``np.array_equal`` (same dtype and shape too), rewards equal to the bit (sign of zero included), flags and
info dicts equal.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from actors.envs.minihack import PAPER_TASKS, make_minihack
from actors.envs.minihack_fast import direct_path
from actors.envs.minihack_tasks import construct_env
from actors.envs.observations import OBSERVATION_PRESETS, ObservationPreset, get_preset

CORA_KWARGS = {"reward_win": 1, "reward_lose": 0, "penalty_step": -0.001}
PRESETS = tuple(sorted(OBSERVATION_PRESETS))


def run_pair(env_id: str, preset: str | ObservationPreset, kwargs: dict, *, seed: int, steps: int,
             limit: int, outcomes: Counter) -> None:
    """Step a direct and a reference env side by side and assert every returned value is the same."""
    rng = np.random.default_rng(seed)
    fast = make_minihack(env_id, preset, kwargs, seed=seed, max_episode_steps=limit)
    ref = make_minihack(env_id, preset, kwargs, seed=seed, max_episode_steps=limit, fast=False)
    with fast, ref:
        assert fast.fast_path and fast.slow_reason is None, fast.slow_reason
        assert not ref.fast_path and ref.slow_reason == "fast=False"
        assert fast.keep_reason is None and ref.keep_reason == "fast=False"  # kept image against NLE's reload
        obs, ref_obs = fast.reset(), ref.reset()
        episode = 0
        for t in range(steps):
            assert obs.dtype == ref_obs.dtype and obs.flags.c_contiguous
            assert np.array_equal(obs, ref_obs), f"{env_id} {preset}: obs differ at step {t} (episode {episode})"
            action = int(rng.integers(fast.num_actions))
            obs, reward, term, trunc, info = fast.step(action)
            ref_obs, ref_reward, ref_term, ref_trunc, ref_info = ref.step(action)
            where = f"{env_id} {preset}: step {t} (episode {episode})"
            assert type(reward) is float and reward == ref_reward, where
            assert math.copysign(1.0, reward) == math.copysign(1.0, ref_reward), where
            assert (term, trunc) == (ref_term, ref_trunc) and type(term) is bool and type(trunc) is bool, where
            assert info == ref_info, where
            if term or trunc:
                assert np.array_equal(obs, ref_obs), where  # the episode's last frame (blank on a won game)
                outcomes["success" if info["success"] else "truncated" if trunc else "death"] += 1
                obs, ref_obs = fast.reset(), ref.reset()
                episode += 1
        assert fast.cpu_seconds["env_step"] > 0 and fast.cpu_seconds["obs"] > 0
        assert fast._image is not None and fast._image.restores == episode  # every later reset restored
        assert set(fast.cpu_seconds) == {"env_step", "env_reset", "obs"}


@pytest.fixture(scope="module")
def outcomes() -> Counter:
    """Episode endings seen over the paper-task pairs (checked by the last test)."""
    return Counter()


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("env_id", PAPER_TASKS)
def test_direct_path_equals_minihack_on_paper_tasks(env_id: str, preset: str, outcomes: Counter,
                                                    nle_tmp: Path) -> None:
    steps = 120 if preset == "pixel84" else 200
    run_pair(env_id, preset, CORA_KWARGS, seed=11, steps=steps, limit=20, outcomes=outcomes)
    assert not any(nle_tmp.glob("nle*"))


def test_the_pairs_saw_every_kind_of_ending(outcomes: Counter) -> None:
    if len(outcomes) == 0:
        pytest.skip("run with the paper-task pairs")
    assert outcomes["success"] > 0 and outcomes["truncated"] > 0 and outcomes["death"] > 0, outcomes


@pytest.mark.parametrize("mode", ["exp", "linear", "square", "always"])
def test_penalty_modes_pad_value_and_native_limit(mode: str, nle_tmp: Path) -> None:
    """Other penalty modes (their frozen-step count carries across episodes, as NLE's does), a time
    penalty, non-default rewards and pad value, and NLE's own limit (max_episode_steps in env_kwargs)."""
    kwargs = {"reward_win": 2.5, "reward_lose": -1, "penalty_mode": mode, "penalty_step": -0.01,
              "penalty_time": -0.002, "obs_crop_pad": 7, "max_episode_steps": 15}
    counts: Counter = Counter()
    for env_id in ("MiniHack-Corridor-R3-v0", "MiniHack-Room-Monster-5x5-v0"):
        run_pair(env_id, "glyph-map", kwargs, seed=3, steps=80, limit=15, outcomes=counts)
    assert counts["truncated"] > 0
    assert not any(nle_tmp.glob("nle*"))


def test_the_choice_is_made_at_construction(nle_tmp: Path) -> None:
    env_id = PAPER_TASKS[0]
    for preset in PRESETS:
        with make_minihack(env_id, preset) as env:
            assert env.fast_path and "fast=True" in repr(env)
    other_keys = ObservationPreset("chars", ("chars_crop",), get_preset("glyph-crop").space,
                                   lambda raw: raw["chars_crop"].astype(np.int16))
    with make_minihack(env_id, other_keys, seed=0) as env:
        assert not env.fast_path and "chars_crop" in env.slow_reason
        assert env.reset().shape == (9, 9)
    with make_minihack("MiniHack-Memento-Short-F2-v0", "glyph-crop", seed=0) as env:  # a reward manager
        assert not env.fast_path and "reward manager" in env.slow_reason
        env.reset()
        env.step(0)
    raw = construct_env(env_id, {}, ("glyphs_crop",))
    try:
        plain = type(raw)
        assert direct_path(raw, get_preset("glyph-crop")) is None

        class OwnReward(plain):
            def _reward_fn(self, *args):
                return 0.0

        raw.__class__ = OwnReward
        assert "_reward_fn" in direct_path(raw, get_preset("glyph-crop"))

        class Mixin:
            pass

        raw.__class__ = type("Mixed", (plain, Mixin), {})  # reaches Mixin through NLE's super() calls
        assert "not a plain MiniHack subclass" in direct_path(raw, get_preset("glyph-crop"))
        raw.__class__ = plain
        raw.reward_manager = object()
        assert "reward manager" in direct_path(raw, get_preset("glyph-crop"))
    finally:
        raw.close()
    assert not any(nle_tmp.glob("nle*"))


@pytest.mark.parametrize("pad", [0, 9])
def test_crop_equals_minihack_crop_at_every_position(pad: int, nle_tmp: Path) -> None:
    """Inside the map and within 4 cells of its edges (the padded branch), for a random glyph map."""
    with make_minihack(PAPER_TASKS[1], "glyph-map", {"obs_crop_pad": pad}) as env:
        direct, nle_env = env._direct, env.gym_env.unwrapped
        glyphs, blstats = nle_env.nethack._obs_buffers["glyphs"], nle_env.nethack._obs_buffers["blstats"]
        glyphs[...] = np.random.default_rng(pad).integers(0, 5976, size=glyphs.shape)  # before any reset
        rows, cols = glyphs.shape
        for y in range(rows):
            for x in range(cols):
                blstats[0], blstats[1] = x, y
                expected = nle_env._crop_observation(glyphs, blstats[:2])
                got = direct._observation()["glyphs_crop"]
                assert got.dtype == expected.dtype == np.int16 and np.array_equal(got, expected), (x, y)


def test_glyph_map_is_the_live_read_only_map_the_crop_is_cut_from() -> None:
    env = make_minihack("MiniHack-Corridor-R2-v0", "glyph-crop", seed=5)
    slow = make_minihack("MiniHack-Corridor-R2-v0", "glyph-crop", seed=5, fast=False)
    try:
        assert slow.glyph_map() is None
        crop = env.reset()
        rng = np.random.default_rng(0)
        for _ in range(30):
            g = env.glyph_map()
            assert g.shape == (21, 79) and not g.flags.writeable
            padded = np.pad(g, 4, constant_values=0)  # MiniHack pads the crop with 0
            windows = np.lib.stride_tricks.sliding_window_view(padded, (9, 9))
            # the 9x9 crop (out-of-map cells are 0) is one window of the map, the hero's
            assert (windows == crop.reshape(9, 9)).all(axis=(-1, -2)).any()
            crop, _, term, trunc, _ = env.step(int(rng.integers(env.num_actions)))
            if term or trunc:
                crop = env.reset()
    finally:
        env.close()
        slow.close()
