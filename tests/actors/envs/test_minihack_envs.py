"""Real MiniHack envs: the paper's ten tasks, action unions, presets, errors and cleanup."""

from __future__ import annotations

import warnings
from pathlib import Path

import cv2
import gymnasium as gym
import numpy as np
import pytest

from actors.envs import make_env
from actors.envs.minihack import (
    PAPER_TASKS,
    ActionUnion,
    make_minihack,
    registered_minihack_ids,
    task_actions,
)
from actors.envs.observations import OBSERVATION_PRESETS, MAX_GLYPH, get_preset, render_glyph_crop

# The public continual-RL benchmark settings (CORA's MiniHack rewards) the paper's hyper-parameters come from.
CORA_KWARGS = {"reward_win": 1, "reward_lose": 0, "penalty_step": -0.001}
ELEVEN_ACTION_TASKS = {"MiniHack-Corridor-R2-v0", "MiniHack-Corridor-R3-v0"}


@pytest.fixture(scope="module")
def union() -> ActionUnion:
    """The action union of the paper's ten tasks with the CORA reward settings."""
    return ActionUnion.from_tasks([(env_id, CORA_KWARGS) for env_id in PAPER_TASKS])


def test_paper_tasks_are_the_ten_registered_tasks_in_paper_order() -> None:
    assert PAPER_TASKS[0] == "MiniHack-Room-Random-5x5-v0"
    assert PAPER_TASKS[-1] == "MiniHack-HideNSeek-Lava-v0"
    assert len(PAPER_TASKS) == len(set(PAPER_TASKS)) == 10
    assert set(PAPER_TASKS) <= set(registered_minihack_ids())


def test_max_glyph_matches_nle() -> None:
    from nle import nethack

    assert MAX_GLYPH == nethack.MAX_GLYPH
    assert OBSERVATION_PRESETS["glyph-crop"].space.high.max() == nethack.MAX_GLYPH


def test_union_is_deterministic_first_seen_and_named(union: ActionUnion) -> None:
    again = ActionUnion.from_tasks([(env_id, CORA_KWARGS) for env_id in PAPER_TASKS])
    assert again == union
    # The 8 compass moves come first (Room-Random), then Corridor-R2's OPEN, KICK, SEARCH.
    assert union.size == 11
    assert union.names()[:8] == tuple(
        f"CompassDirection.{d}" for d in ("N", "E", "S", "W", "NE", "SE", "SW", "NW")
    )
    assert union.names()[8:] == ("Command.OPEN", "Command.KICK", "Command.SEARCH")
    assert union.task_ids == PAPER_TASKS


@pytest.mark.parametrize("env_id", PAPER_TASKS)
def test_paper_task_glyph_crop(env_id: str, union: ActionUnion, nle_tmp: Path) -> None:
    rng = np.random.default_rng(0)
    env = make_minihack(env_id, "glyph-crop", env_kwargs=CORA_KWARGS, seed=1)
    assert len(list(nle_tmp.glob("nle*"))) == 1

    # The task's real action set, read independently from the wrapped env.
    real = tuple(int(a) for a in env.gym_env.unwrapped.actions)
    assert env.actions == real == task_actions(env_id, CORA_KWARGS)
    assert env.num_actions == (11 if env_id in ELEVEN_ACTION_TASKS else 8)
    mask = union.mask(env_id)
    assert mask.dtype == bool and mask.shape == (union.size,)
    assert mask.tolist() == [a in real for a in union.actions]
    local = np.arange(env.num_actions)
    glob = union.to_global(env_id, local)
    assert [union.actions[g] for g in glob] == list(real)  # index i means the same action
    np.testing.assert_array_equal(union.to_local(env_id, glob), local)
    illegal = np.flatnonzero(~mask)
    assert len(illegal) == union.size - env.num_actions
    if len(illegal):
        with pytest.raises(ValueError, match="not legal"):
            union.to_local(env_id, np.array([glob[0], illegal[0]]))

    obs = env.reset()
    space = env.observation_space
    assert obs.shape == space.shape == (9, 9) and obs.dtype == space.dtype == np.int16
    assert space.contains(obs)
    assert obs[4, 4] != 0  # the agent sits at the centre of its crop
    legal = np.flatnonzero(mask)
    ends = 0
    for _ in range(50):
        action = int(union.to_local(env_id, rng.choice(legal)))
        obs, reward, terminated, truncated, info = env.step(action)
        assert space.contains(obs)
        assert isinstance(reward, float) and isinstance(info["success"], bool)
        assert not (terminated and truncated)
        if terminated or truncated:
            ends += 1
            if info["success"]:
                assert terminated and info["end_status"] == 2
            obs = env.reset()

    env.close()
    env.close()  # idempotent
    assert env.closed and not any(nle_tmp.glob("nle*"))
    with pytest.raises(RuntimeError):
        env.step(0)


@pytest.mark.filterwarnings("ignore::ResourceWarning")  # MiniHack's GlyphMapper leaves a file open
@pytest.mark.parametrize(
    "env_id",
    ["MiniHack-Room-Random-5x5-v0", "MiniHack-Corridor-R3-v0", "MiniHack-HideNSeek-Lava-v0"],
)
def test_pixel84_matches_minihack_pixel_crop(env_id: str, nle_tmp: Path) -> None:
    """Our pixel84 equals pad(2) + INTER_AREA resize of MiniHack's own pixel_crop, step by step."""
    seed, actions = 5, np.random.default_rng(1).integers(0, 8, size=25)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        spec = gym.spec(env_id)
        reference = gym.envs.registration.load_env_creator(spec.entry_point)(
            observation_keys=("pixel_crop",), **CORA_KWARGS
        )

    def expected(raw: dict) -> np.ndarray:
        padded = np.pad(raw["pixel_crop"], ((2, 2), (2, 2), (0, 0)))
        return cv2.resize(padded, (84, 84), interpolation=cv2.INTER_AREA).transpose(2, 0, 1)

    with make_minihack(env_id, "pixel84", env_kwargs=CORA_KWARGS, seed=seed) as env:
        assert env.observation_space.shape == (3, 84, 84)
        obs = env.reset()
        core, disp, _, _ = env.gym_env.unwrapped.get_seeds()
        reference.unwrapped.seed(core, disp, reseed=False)
        raw, _ = reference.reset()
        assert obs.dtype == np.uint8 and obs.flags.c_contiguous
        assert env.observation_space.contains(obs)
        np.testing.assert_array_equal(obs, expected(raw))
        for action in actions:
            obs, reward, terminated, truncated, _ = env.step(int(action))
            raw, ref_reward, ref_done, _, _ = reference.step(int(action))
            assert reward == ref_reward
            if terminated or truncated:
                break  # NLE blanks the screen of the final step; compared in the next test
            np.testing.assert_array_equal(obs, expected(raw))
    reference.close()
    assert not any(nle_tmp.glob("nle*"))


@pytest.mark.filterwarnings("ignore::ResourceWarning")
def test_tile_renderer_is_bit_identical_to_minihack() -> None:
    from minihack.tiles import GlyphMapper

    mapper = GlyphMapper()
    rng = np.random.default_rng(0)
    for _ in range(5):
        glyphs = rng.integers(0, MAX_GLYPH, size=(9, 9)).astype(np.int16)
        np.testing.assert_array_equal(render_glyph_crop(glyphs), mapper.to_rgb(glyphs))


def test_custom_id_kwargs_and_truncation_match_native_nle(nle_tmp: Path) -> None:
    """A non-paper id with kwargs; the time limit truncates with NLE's own reward_lose."""
    kwargs = {"reward_win": 2.0, "reward_lose": -3.0, "penalty_mode": "always",
              "penalty_step": -0.5, "max_episode_steps": 7}
    env_id = "MiniHack-Room-15x15-v0"  # fixed start/goal 14 diagonal steps apart: cannot win in 7
    env = make_env(env_id, "glyph-crop", env_kwargs=kwargs, seed=3)
    native = gym.envs.registration.load_env_creator(gym.spec(env_id).entry_point)(
        observation_keys=("glyphs_crop",), **kwargs
    )
    assert env.max_episode_steps == 7 and env.num_actions == 8
    first = env.reset()
    native.reset()
    rewards, native_rewards = [], []
    for t in range(1, 8):
        obs, reward, terminated, truncated, info = env.step(5)  # SE, toward the goal
        _, native_reward, native_done, _, native_info = native.step(5)
        rewards.append(reward)
        native_rewards.append(native_reward)
        assert not terminated and truncated == (t == 7) and not info["success"]
        assert info["end_status"] == (-1 if t == 7 else 0)
    assert native_done and int(native_info["end_status"]) == -1  # NLE: ABORTED at the limit
    assert rewards == native_rewards == [-0.5] * 6 + [-3.5]
    assert obs[4, 4] == first[4, 4]  # the real last frame (agent at the centre), not NLE's blank
    with pytest.raises(RuntimeError, match="not reset"):
        env.step(0)
    env.close()
    native.close()
    assert not any(nle_tmp.glob("nle*"))


def test_unknown_id_lists_close_matches() -> None:
    with pytest.raises(ValueError, match="MiniHack-Room-Random-5x5-v0"):
        make_minihack("MiniHack-Room-Randm-5x5-v0", "glyph-crop")
    with pytest.raises(ValueError, match="no environment family"):
        make_env("Atari-Pong-v5", "glyph-crop")


def test_bad_kwargs_name_the_task_and_key(nle_tmp: Path) -> None:
    env_id = "MiniHack-Corridor-R2-v0"
    with pytest.raises(ValueError, match=r"MiniHack-Corridor-R2-v0.*'rewrd_win'.*reward_win"):
        make_minihack(env_id, "glyph-crop", env_kwargs={"rewrd_win": 1})
    with pytest.raises(ValueError, match=r"MiniHack-Room-Random-5x5-v0.*size"):
        make_minihack("MiniHack-Room-Random-5x5-v0", "glyph-crop", env_kwargs={"size": 7})
    with pytest.raises(ValueError, match="observation_keys"):
        make_minihack(env_id, "glyph-crop", env_kwargs={"observation_keys": ("glyphs",)})
    with pytest.raises(ValueError, match="conflicts"):
        make_minihack(env_id, "glyph-crop", {"max_episode_steps": 5}, max_episode_steps=6)
    with pytest.raises(ValueError, match="obs_crop_h"):
        make_minihack(env_id, "glyph-crop", {"obs_crop_h": 5})
    with pytest.raises(ValueError, match="glyph-crop, glyph-map, pixel84"):
        make_minihack(env_id, "pixels")
    with pytest.raises(ValueError, match="glyph-crop, glyph-map, pixel84"):
        get_preset("rgb")
    assert not any(nle_tmp.glob("nle*"))


def test_union_serialises_and_rejects_bad_input(union: ActionUnion) -> None:
    msgpack = pytest.importorskip("msgpack")
    data = msgpack.unpackb(msgpack.packb(union.to_dict()))
    assert ActionUnion.from_dict(data) == union
    assert ActionUnion.from_dict(data).mask("MiniHack-HideNSeek-v0").tolist() == (
        union.mask("MiniHack-HideNSeek-v0").tolist()
    )
    with pytest.raises(ValueError, match="malformed"):
        ActionUnion.from_dict({"actions": [1, 2]})
    with pytest.raises(ValueError, match="not in the union"):
        ActionUnion.from_dict({"actions": [1], "tasks": [["t", [1, 2]]]})
    with pytest.raises(ValueError, match="no task"):
        union.mask("MiniHack-Room-5x5-v0")
    with pytest.raises(ValueError, match="integers"):
        union.to_local(PAPER_TASKS[0], np.array([0.0]))
    with pytest.raises(ValueError, match="out of range"):
        union.to_local(PAPER_TASKS[0], np.array([11]))
    # Order of first appearance decides the union order.
    reverse = ActionUnion.from_tasks(["MiniHack-Corridor-R2-v0", "MiniHack-Room-Random-5x5-v0"])
    assert reverse.actions == task_actions("MiniHack-Corridor-R2-v0")


def test_union_rejects_one_id_with_two_action_sets() -> None:
    from nle import nethack

    moves = tuple(nethack.CompassDirection)[:4]
    with pytest.raises(ValueError, match="two different action sets"):
        ActionUnion.from_tasks(
            ["MiniHack-Room-Random-5x5-v0", ("MiniHack-Room-Random-5x5-v0", {"actions": moves})]
        )


def test_seed_makes_the_episode_stream_reproducible(nle_tmp: Path) -> None:
    env_id = "MiniHack-Room-Random-5x5-v0"  # random layout, start and goal every episode
    with make_minihack(env_id, "glyph-crop", seed=7) as a, make_minihack(
        env_id, "glyph-crop", seed=7
    ) as b, make_minihack(env_id, "glyph-crop", seed=8) as c:
        stream_a = [a.reset() for _ in range(4)]
        stream_b = [b.reset() for _ in range(4)]
        stream_c = [c.reset() for _ in range(4)]
        for x, y in zip(stream_a, stream_b):
            np.testing.assert_array_equal(x, y)
        assert any(not np.array_equal(x, z) for x, z in zip(stream_a, stream_c))
        assert not all(np.array_equal(stream_a[0], x) for x in stream_a[1:])  # episodes vary
        np.testing.assert_array_equal(a.reset(seed=7), stream_a[0])  # reset(seed) restarts
    assert not any(nle_tmp.glob("nle*"))
