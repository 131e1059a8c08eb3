"""EpisodeTracker's batched bookkeeping against a per-env, per-step reference loop."""
from __future__ import annotations

import numpy as np

from actors.episodes import EpisodeRecord, EpisodeTracker


def reference(rewards, terms, done, trunc, success, progress) -> list[list[EpisodeRecord]]:
    """Plain Python sums per env, restarted after each ended episode."""
    T, E = rewards.shape
    ret, length, sums = [0.0] * E, [0] * E, [{} for _ in range(E)]
    out = []
    for t in range(T):
        step = []
        for i in range(E):
            ret[i] += float(rewards[t, i])
            length[i] += 1
            for k, v in terms[t].items():
                sums[i][k] = sums[i].get(k, 0.0) + float(v[i])
            if done[t, i]:
                extras = {f"reward/{k}": s / length[i] for k, s in sums[i].items()}
                extras["progress"] = float(progress[t, i])
                step.append(EpisodeRecord(i, ret[i], length[i], bool(success[t, i]), bool(trunc[t, i]), extras))
                ret[i], length[i], sums[i] = 0.0, 0, {k: 0.0 for k in sums[i]}
        out.append(step)
    return out


def test_tracker_matches_reference() -> None:
    rng = np.random.default_rng(3)
    T, E = 200, 5
    rewards = rng.normal(size=(T, E)).astype(np.float32)
    done = rng.random((T, E)) < 0.1
    trunc = done & (rng.random((T, E)) < 0.5)
    success = rng.random((T, E)) < 0.3
    progress = rng.random((T, E))
    # a term that first shows up mid-run (the quadruped adds terms lazily)
    terms = [{"a": rng.normal(size=E), **({"b": rng.normal(size=E)} if t >= 50 else {})} for t in range(T)]
    expected = reference(rewards, terms, done, trunc, success, progress)
    tracker = EpisodeTracker(E)
    for t in range(T):
        tracker.add(rewards[t], terms[t])
        got = tracker.finish(done[t], trunc[t], success[t], progress[t])
        assert [(r.env_index, r.length, r.success, r.truncated) for r in got] == \
            [(r.env_index, r.length, r.success, r.truncated) for r in expected[t]]
        for g, e in zip(got, expected[t]):
            assert np.isclose(g.episode_return, e.episode_return, rtol=1e-12)
            assert g.extras.keys() == e.extras.keys()
            assert all(np.isclose(g.extras[k], e.extras[k], rtol=1e-12) for k in e.extras)


def test_reset_and_plain_envs_have_no_extras() -> None:
    tracker = EpisodeTracker(2)
    tracker.add(np.array([1.0, 2.0]))
    tracker.reset()
    tracker.add(np.array([0.5, 0.25]))
    got = tracker.finish(np.array([True, False]), np.array([False, False]), np.array([True, False]))
    assert got == [EpisodeRecord(0, 0.5, 1, True, False)]
    assert tracker.returns.tolist() == [0.0, 0.25] and tracker.lengths.tolist() == [0, 1]
