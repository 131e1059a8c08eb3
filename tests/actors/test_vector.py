"""LockstepEnvs on real MiniHack envs: auto-reset, episode records, truncation vs termination."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import actors.envs
from actors.envs.minihack import make_minihack
from actors.vector import LockstepEnvs

TASK = "MiniHack-Room-Random-5x5-v0"
LIMIT = 6  # short enough that random play both reaches the goal and runs out of time
SEEDS = [11, 12, 13]


def test_lockstep_matches_independent_envs_step_by_step(nle_tmp: Path) -> None:
    """Replay the same seeds and actions on plain envs and check every field of every step."""
    rng = np.random.default_rng(0)
    vec = LockstepEnvs.from_task(TASK, "glyph-crop", 3, seed=SEEDS[0], max_episode_steps=LIMIT)
    replicas = [make_minihack(TASK, "glyph-crop", seed=s, max_episode_steps=LIMIT) for s in SEEDS]
    assert len(list(nle_tmp.glob("nle*"))) == 6
    with vec:
        obs = vec.reset()
        assert obs.shape == (3, 9, 9) and obs.dtype == np.int16
        for i, replica in enumerate(replicas):
            np.testing.assert_array_equal(obs[i], replica.reset())
        first_centre = obs[:, 4, 4].copy()  # the agent's glyph
        running = [[] for _ in SEEDS]
        n_terminated = n_truncated = 0
        for _ in range(120):
            actions = rng.integers(0, 8, size=3)
            result = vec.step(actions)
            assert result.reward.dtype == np.float32 and result.reward.shape == (3,)
            assert not (result.terminated & result.truncated).any()
            assert set(result.final_obs) == set(np.flatnonzero(result.truncated).tolist())
            records = {r.env_index: r for r in result.episodes}
            assert set(records) == set(np.flatnonzero(result.terminated | result.truncated))
            for i, replica in enumerate(replicas):
                r_obs, r_rew, r_term, r_trunc, r_info = replica.step(int(actions[i]))
                assert result.reward[i] == np.float32(r_rew)
                assert (result.terminated[i], result.truncated[i]) == (r_term, r_trunc)
                running[i].append(r_rew)
                if r_term or r_trunc:
                    record = records[i]
                    assert record.episode_return == pytest.approx(sum(running[i]))
                    assert record.length == len(running[i])
                    assert record.success == r_info["success"] and record.truncated == r_trunc
                    running[i] = []
                    if r_trunc:
                        n_truncated += 1
                        assert record.length == LIMIT and not record.success
                        np.testing.assert_array_equal(result.final_obs[i], r_obs)
                        assert result.final_obs[i][4, 4] == first_centre[i]  # a real frame
                    else:
                        n_terminated += 1
                        assert record.success and record.length <= LIMIT  # no deaths here
                    r_obs = replica.reset()  # auto-reset: obs is the next episode's first
                np.testing.assert_array_equal(result.obs[i], r_obs)
        assert n_terminated > 0 and n_truncated > 0
    for replica in replicas:
        replica.close()
    assert not any(nle_tmp.glob("nle*"))


def test_out_buffer_and_returned_arrays_are_not_reused(nle_tmp: Path) -> None:
    with LockstepEnvs.from_task(TASK, "pixel84", 2, seed=0) as vec:
        buf = np.zeros((2, 3, 84, 84), dtype=np.uint8)
        assert vec.reset(out=buf) is buf
        kept = vec.step(np.array([0, 1])).obs
        snapshot = kept.copy()
        into = np.zeros_like(buf)
        assert vec.step(np.array([2, 3]), out=into).obs is into
        vec.step(np.array([4, 5]))
        np.testing.assert_array_equal(kept, snapshot)  # earlier results stay intact
        with pytest.raises(ValueError, match="out must be"):
            vec.step(np.array([0, 0]), out=np.zeros((2, 9, 9), np.int16))
        with pytest.raises(ValueError, match="2 envs"):
            vec.step(np.array([0]))
    assert not any(nle_tmp.glob("nle*"))


def test_close_on_every_exit_path(nle_tmp: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(RuntimeError, match="boom"):
        with LockstepEnvs.from_task(TASK, "glyph-crop", 2) as vec:
            vec.reset()
            raise RuntimeError("boom")
    assert not any(nle_tmp.glob("nle*"))
    vec.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        vec.reset()

    fresh = LockstepEnvs.from_task(TASK, "glyph-crop", 1)
    with pytest.raises(RuntimeError, match="before reset"):
        fresh.step(np.array([0]))
    fresh.close()

    # Mismatched observation spaces: rejected, and the given envs are closed.
    envs = [make_minihack(TASK, "glyph-crop"), make_minihack(TASK, "pixel84")]
    with pytest.raises(ValueError, match="observes"):
        LockstepEnvs(envs)
    assert all(env.closed for env in envs) and not any(nle_tmp.glob("nle*"))

    # A factory failing on the 3rd env: the two built before it are closed.
    calls = []

    def flaky(env_id: str, observation: str, **kwargs: object) -> object:
        calls.append(env_id)
        if len(calls) == 3:
            raise OSError("no more envs")
        return make_minihack(TASK, observation, **kwargs)

    monkeypatch.setitem(actors.envs._FAMILIES, "flaky-", flaky)
    with pytest.raises(OSError, match="no more envs"):
        LockstepEnvs.from_task("flaky-task", "glyph-crop", 4)
    assert len(calls) == 3 and not any(nle_tmp.glob("nle*"))


def test_register_family_rejects_a_second_factory() -> None:
    actors.envs.register_family("MiniHack-", "actors.envs.minihack:make_minihack")  # same: ok
    with pytest.raises(ValueError, match="already bound"):
        actors.envs.register_family("MiniHack-", lambda *a, **k: None)
    with pytest.raises(ValueError, match="module:function"):
        actors.envs.register_family("dpnet/Other-", "not_a_path")
