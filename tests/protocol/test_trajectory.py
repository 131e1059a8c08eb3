"""A Trajectory survives the wire unchanged, and every way an unroll can fail to fit its run is named."""
from __future__ import annotations

import numpy as np
import pytest

from protocol.codec import decode, encode
from protocol.episodes import EpisodeStat, EvalReport
from protocol.errors import ProtocolError
from protocol.messages import Kind
from protocol.trajectory import REQUIRED, Trajectory, TrajectoryError, TrajectorySpec

T, A = 4, 5
SPEC = TrajectorySpec(T, (2, 2), np.dtype(np.int16), "categorical", A)
GAUSS = TrajectorySpec(T, (3,), np.dtype(np.float32), "gaussian", 2)


def _wire(traj: Trajectory):
    """The message as the receiver sees it: encoded to frames and decoded (read-only arrays)."""
    return decode([bytes(f) for f in encode(traj.to_message())])


def test_round_trip_through_the_codec_keeps_every_field(make_trajectory) -> None:
    eps = (EpisodeStat("t", 1.5, 7, True, "train", {"reward/x": 0.25, "progress": 2.0}),
           EpisodeStat("t", -1.0, 3))
    core = {"h": np.arange(6, dtype=np.float32).reshape(3, 2), "c": np.ones((3, 1, 4), np.float32)}
    sent = make_trajectory(SPEC, 3, run_id="r1", task="t", sender="a", incarnation=2, seq=11, version=5,
                           trunc_at=[(1, 2), (3, 0)], legal=[0, 2, 4], episodes=eps, core_state=core)
    msg = _wire(sent)
    assert msg.kind is Kind.TRAJECTORY
    got = Trajectory.from_message(msg, SPEC)
    assert (got.run_id, got.task, got.sender, got.incarnation, got.seq, got.policy_version) == ("r1", "t", "a", 2, 11, 5)
    assert got.num_columns == 3 and got.source == ("a", 2)
    for key in (*REQUIRED, "mask"):
        a, b = getattr(sent, key), getattr(got, key)
        assert a.dtype == b.dtype and a.shape == b.shape, key
        np.testing.assert_array_equal(a, b, err_msg=key)
    assert got.episodes == eps
    assert sorted(got.core_state) == ["c", "h"]
    np.testing.assert_array_equal(got.core_state["h"], core["h"])
    assert got.core_state["c"].shape == (3, 1, 4)


def test_gaussian_unroll_round_trip(make_trajectory) -> None:
    sent = make_trajectory(GAUSS, 2, trunc_at=[(0, 1)])
    got = Trajectory.from_message(_wire(sent), GAUSS)
    assert got.mask is None and got.core_state is None and got.actions.shape == (T, 2, 2)
    np.testing.assert_array_equal(got.actions, sent.actions)


@pytest.mark.parametrize("breaker, text", [
    (lambda a: a.pop("rewards"), "missing arrays \\['rewards'\\]"),
    (lambda a: a.__setitem__("extra", np.zeros(1, np.float32)), "unknown arrays \\['extra'\\]"),
    (lambda a: a.__setitem__("obs", a["obs"][:-1]), "obs: expected shape"),
    (lambda a: a.__setitem__("obs", a["obs"][:, :0]), "at least one environment column"),
    (lambda a: a.__setitem__("obs", a["obs"].astype(np.int32)), "obs: expected dtype"),
    (lambda a: a.__setitem__("actions", a["actions"].astype(np.int32)), "actions: expected dtype"),
    (lambda a: a.__setitem__("actions", a["actions"][:, :2]), "actions: expected shape"),
    (lambda a: a.__setitem__("actions", a["actions"] + 10), "actions: values must be"),
    (lambda a: a.__setitem__("actions", np.full_like(a["actions"], 4)), "outside the task's legal set"),
    (lambda a: a.__setitem__("behaviour_logp", a["behaviour_logp"].astype(np.float64)), "behaviour_logp: expected dtype"),
    (lambda a: a["rewards"].__setitem__((0, 0), np.nan), "rewards: contains NaN"),
    (lambda a: a["behaviour_logp"].__setitem__((0, 0), -np.inf), "behaviour_logp: contains NaN"),
    (lambda a: a.__setitem__("terminated", a["terminated"].astype(np.uint8)), "terminated: expected dtype"),
    (lambda a: a["terminated"].__setitem__((1, 2), True), "both set"),
    (lambda a: a.update(trunc_index=np.zeros((0, 2), np.int32), trunc_obs=np.zeros((0, 2, 2), np.int16)),
     "exactly the truncated steps"),
    (lambda a: a.__setitem__("trunc_index", np.array([[1, 1]], np.int32)), "exactly the truncated steps"),
    (lambda a: a.__setitem__("trunc_index", np.array([[9, 0]], np.int32)), "outside the unroll"),
    (lambda a: a.__setitem__("trunc_index", a["trunc_index"].astype(np.int64)), "trunc_index: expected int32"),
    (lambda a: a.__setitem__("trunc_obs", np.zeros((1, 3, 2), np.int16)), "trunc_obs: expected"),
    (lambda a: a.__setitem__("mask", np.zeros(A, bool)), "no legal action"),
    (lambda a: a.__setitem__("mask", np.ones(A + 1, bool)), "mask: expected shape"),
    (lambda a: a.pop("mask"), "legal-action mask"),
])
def test_unroll_that_does_not_fit_is_rejected(make_trajectory, breaker, text) -> None:
    msg = make_trajectory(SPEC, 3, trunc_at=[(1, 2)], legal=[0, 1, 2]).to_message()
    msg.arrays = {k: np.array(v) for k, v in msg.arrays.items()}  # writable copies to break
    breaker(msg.arrays)
    with pytest.raises(TrajectoryError, match=text):
        Trajectory.from_message(msg, SPEC)


def test_gaussian_specific_checks(make_trajectory) -> None:
    msg = make_trajectory(GAUSS, 2).to_message()
    msg.arrays["actions"] = np.array(msg.arrays["actions"])
    msg.arrays["actions"][0, 0, 0] = np.nan
    with pytest.raises(TrajectoryError, match="actions: contains NaN"):
        Trajectory.from_message(msg, GAUSS)
    msg = make_trajectory(GAUSS, 2).to_message()
    msg.arrays["mask"] = np.ones(2, bool)
    with pytest.raises(TrajectoryError, match="only categorical unrolls carry"):
        Trajectory.from_message(msg, GAUSS)


@pytest.mark.parametrize("meta, text", [
    ({"run": ""}, "meta 'run'"),
    ({"run": 5}, "meta 'run'"),
    ({"task": None}, "meta 'task'"),
    ({"actor_id": "one"}, "meta 'actor_id'"),
    ({"episodes": {"task": "t"}}, "meta 'episodes': expected a list"),
    ({"episodes": ["not an episode"]}, "meta 'episodes'\\[0\\]: episode: expected a map"),
    ({"episodes": [{"task": "t", "return": 1.0}]}, "\\[0\\]: episode: missing field 'length'"),
    ({"episodes": [{"task": "t", "return": 1.0, "length": float("inf")}]}, "'length' must be a non-negative"),
    ({"episodes": [{"task": "t", "return": float("nan"), "length": 3}]}, "'return' must be a finite"),
    ({"episodes": [{"task": "t", "return": 1.0, "length": 3, "mode": "test"}]}, "'mode' must be one of"),
    ({"episodes": [{"task": "t", "return": 1.0, "length": 3, "extras": {"speed": 1.0}}]}, "extras key 'speed'"),
    ({"episodes": [{"task": "t", "return": 1.0, "length": 3, "color": 1}]}, "unknown fields \\['color'\\]"),
])
def test_bad_meta_is_rejected_by_name(make_trajectory, meta, text) -> None:
    msg = make_trajectory(SPEC, 2).to_message()
    msg.meta.update(meta)
    with pytest.raises(TrajectoryError, match=text):
        Trajectory.from_message(msg, SPEC)


def test_not_a_trajectory_message(make_trajectory) -> None:
    msg = make_trajectory(SPEC, 2).to_message()
    msg.kind = Kind.METRICS
    with pytest.raises(TrajectoryError, match="expected a TRAJECTORY"):
        Trajectory.from_message(msg, SPEC)
    assert issubclass(TrajectoryError, ProtocolError)  # receivers catch one type for anything on the wire


@pytest.mark.parametrize("core, spec_shapes, text", [
    ({"h": np.zeros((2, 8), np.float32)}, None, None),  # any [E, ...] float32 when the spec does not say
    ({"h": np.zeros((2, 8), np.float32)}, {"h": (8,)}, None),
    ({"h": np.zeros((3, 8), np.float32)}, None, "core/h: expected shape \\[2, ...\\], got \\[3, 8\\]"),
    ({"h": np.zeros((2, 7), np.float32)}, {"h": (8,)}, "core/h: expected shape \\[2, 8\\], got \\[2, 7\\]"),
    ({"h": np.zeros((), np.float32)}, None, "core/h: expected shape"),
    ({"h": np.zeros((2, 8), np.float64)}, None, "core/h: expected dtype float32"),
    ({"h": np.full((2, 8), np.nan, np.float32)}, None, "core/h: contains NaN"),
    ({"h": np.zeros((2, 8), np.float32)}, {"h": (8,), "c": (8,)}, "core state: expected \\['c', 'h'\\]"),
    ({"h": np.zeros((2, 8), np.float32)}, {}, "core state: expected \\[\\], got \\['h'\\]"),
    ({"": np.zeros((2, 8), np.float32)}, None, "a core state needs a name"),
])
def test_core_state_is_checked(make_trajectory, core, spec_shapes, text) -> None:
    spec = TrajectorySpec(*[getattr(SPEC, f) for f in ("unroll_length", "obs_shape", "obs_dtype", "head",
                                                       "num_actions")], core_shapes=spec_shapes)
    msg = _wire(make_trajectory(spec, 2, core_state=core))
    if text is None:
        got = Trajectory.from_message(msg, spec)
        assert got.core_state["h"].shape == (2, 8)
    else:
        with pytest.raises(TrajectoryError, match=text):
            Trajectory.from_message(msg, spec)


def test_eval_report_round_trip_and_errors() -> None:
    rep = EvalReport("r1", 3000, "t", (EpisodeStat("t", 2.0, 9, True, "eval"),))
    assert EvalReport.from_wire(rep.to_wire()) == rep
    for data, text in [
        (None, "expected a map"),
        ({"round": 1, "task": "t"}, "missing field 'run'"),
        ({"run": "r", "round": "1", "task": "t"}, "'round' must be an integer"),
        ({"run": "r", "round": True, "task": "t"}, "'round' must be an integer"),
        ({"run": "r", "round": 1, "task": "t", "episodes": [{"task": "t"}]}, "episodes\\[0\\]: episode: missing"),
    ]:
        with pytest.raises(ProtocolError, match=text):
            EvalReport.from_wire(data)
