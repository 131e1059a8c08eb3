"""The wire of the two evaluation modes: an evaluation job's ``both`` flag and the episodes' mode tag."""
from __future__ import annotations

import msgpack
import pytest

from protocol.assignment import EvalSpec, TaskAssignment
from protocol.episodes import EVAL_GREEDY, EpisodeStat, EvalReport
from protocol.errors import ProtocolError
BOTH = TaskAssignment(
    run="r1", task="Room-5x5", env_id="MiniHack-Room-5x5-v0", env_kwargs={}, max_episode_steps=100,
    observation="glyph-crop", envs=4, unroll_length=20, threads=1, model={"arch": "cnn"}, model_rev=0,
    spaces={"obs": {"shape": [9, 9], "dtype": "<i2"}, "action": {"type": "discrete", "n": 8}}, union=None,
    mode="eval", seed=3, smoothness_weight=0.0, param_wait_s=0.0, eval=EvalSpec(round=0, episodes=20, both=True))


def _wire(data):
    return msgpack.unpackb(msgpack.packb(data, use_bin_type=True), raw=False)


def test_both_round_trips_and_an_old_job_without_it_reads_as_one_mode() -> None:
    assert TaskAssignment.from_wire(_wire(BOTH.to_wire())) == BOTH
    old = BOTH.to_wire()
    del old["eval"]["both"]
    assert TaskAssignment.from_wire(old).eval == EvalSpec(0, 20, False, False)
    bad = BOTH.to_wire()
    bad["eval"]["both"] = 1
    with pytest.raises(ProtocolError, match="eval 'both' must be a boolean"):
        TaskAssignment.from_wire(bad)


def test_eval_reports_carry_the_mode_of_each_episode_and_nothing_else() -> None:
    rep = EvalReport("r", 0, "t", (EpisodeStat("t", 1.0, 3, True, EVAL_GREEDY), EpisodeStat("t", 0.0, 9, False, "eval")))
    assert EvalReport.from_wire(_wire(rep.to_wire())) == rep
    train = EvalReport("r", 0, "t", (EpisodeStat("t", 1.0, 3, True, "train"),)).to_wire()
    with pytest.raises(ProtocolError, match="episodes\\[0\\]: 'mode' must be 'eval' or 'eval-greedy'"):
        EvalReport.from_wire(train)
    odd = rep.to_wire()
    odd["episodes"][0]["mode"] = "greedy"
    with pytest.raises(ProtocolError, match="'mode' must be one of"):
        EvalReport.from_wire(odd)
