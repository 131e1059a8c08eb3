"""The quiet episode end (``actors.envs.minihack_tasks.QUIET_DISCLOSE``) changes nothing an agent sees.

Our envs are built with NetHack's end-of-game disclosure answered "no" instead of MiniHack's "yes to all",
which saves NLE paging through six windows at every episode end. These tests step each of the paper's ten
tasks with the same seeds and the same random actions in an env built our way and in one built with
MiniHack's own options, over episodes that end every way (goal, death, time limit), and require every
observation, reward, flag and end status to be identical.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from actors.envs.minihack_tasks import PAPER_TASKS, QUIET_DISCLOSE, construct_env

KEYS = ("glyphs", "glyphs_crop", "blstats")


def _options(env: gym.Env) -> list[str]:
    return list(env.unwrapped.nethack.options)


def _minihack_options(env_id: str) -> tuple[str, ...]:
    """The NetHack options MiniHack itself gives ``env_id`` (NLE appends the player name)."""
    env = gym.make(env_id, observation_keys=KEYS)
    try:
        return tuple(o for o in _options(env) if not o.startswith("name:"))
    finally:
        env.close()


def _trace(env: gym.Env, episodes: int, seed: int) -> list[tuple]:
    """(observation bytes, reward, terminated, truncated, end_status) per step, and each reset's observation."""
    raw = env.unwrapped
    actions = np.random.default_rng(seed)
    seeds = np.random.default_rng(seed + 1)

    def reseed() -> None:
        core, disp = seeds.integers(0, 2**32, size=2, dtype=np.uint64)
        raw.seed(int(core), int(disp), reseed=False)

    reseed()
    obs, _ = raw.reset()
    out: list[tuple] = [("reset", *(obs[k].tobytes() for k in KEYS))]
    done = 0
    while done < episodes:
        obs, reward, term, trunc, info = raw.step(int(actions.integers(raw.action_space.n)))
        out.append((*(obs[k].tobytes() for k in KEYS), float(reward), bool(term), bool(trunc),
                    int(info["end_status"])))
        if term or trunc:
            done += 1
            reseed()
            obs, _ = raw.reset()
            out.append(("reset", *(obs[k].tobytes() for k in KEYS)))
    return out


@pytest.mark.parametrize("env_id", list(PAPER_TASKS))
def test_quiet_episode_end_is_observation_exact(env_id: str) -> None:
    ours = construct_env(env_id, {"max_episode_steps": 50}, KEYS)
    reference = construct_env(env_id, {"max_episode_steps": 50, "options": _minihack_options(env_id)}, KEYS)
    try:
        assert QUIET_DISCLOSE in _options(ours)
        assert QUIET_DISCLOSE not in _options(reference)
        assert any(o.startswith("disclose:+") for o in _options(reference))
        # everything else MiniHack chose (autopickup, pet, ...) is kept
        rest = [o for o in _options(reference) if not o.startswith("disclose:")]
        assert [o for o in _options(ours) if not o.startswith("disclose:")] == rest
        a, b = _trace(ours, 12, seed=7), _trace(reference, 12, seed=7)
        assert len(a) == len(b)
        for k, (x, y) in enumerate(zip(a, b)):
            assert x == y, f"{env_id}: step {k} differs"
    finally:
        ours.close()
        reference.close()


def test_user_options_are_kept() -> None:
    """A user who sets NetHack's options gets exactly those."""
    mine = _minihack_options("MiniHack-Room-5x5-v0")
    env = construct_env("MiniHack-Room-5x5-v0", {"options": mine}, KEYS)
    try:
        assert QUIET_DISCLOSE not in _options(env)
        assert [o for o in _options(env) if not o.startswith("name:")] == list(mine)
    finally:
        env.close()


def test_the_module_default_is_restored() -> None:
    import minihack.base as mh_base

    before = mh_base.MH_NETHACKOPTIONS
    construct_env("MiniHack-Room-5x5-v0", {}, KEYS).close()
    assert mh_base.MH_NETHACKOPTIONS is before
    assert not any(str(o) == QUIET_DISCLOSE for o in before)
