"""benchmarks/fanin.py's pieces, tiny, against real parts: counts and byte totals, never wall-clock times.

Fan-in: a real ``dpnet learner`` process (the paper run's pixel84 spec with a small model, two tasks) and two
synthetic actors sending five canned unrolls each, with CURVE on; the learner must count exactly those ten,
each with the fate ``dropped_task`` (their task is not trained now), and its accounting.json must show five
per actor. Fan-out: a small run's PARAMETERS message published on the learner's PUB path to three raw ZMTP
subscribers and to three actor-style SUB sockets, plain and CURVE; every subscriber must receive the
message's full byte count.
"""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.fanin_actors import (SyntheticActors, canned_unroll, drain, learner_config, run_spec,  # noqa: E402
                                     start_learner)
from benchmarks.fanin_broadcast import (Publisher, RawSub, SubscriberProcess, broadcast, payload_bytes,  # noqa: E402
                                        wait_ready)
from protocol.auth import generate_keys  # noqa: E402
from protocol.endpoints import derive_endpoints, free_tcp_base  # noqa: E402


def test_fan_in_counts_every_unroll_sent(tmp_path: Path) -> None:
    cfg = learner_config(small_model=True, tasks=2)
    spec, masks = run_spec(cfg)
    keys = generate_keys(str(tmp_path / "keys")).path
    lrn = start_learner(cfg, str(tmp_path / "learner"), keys)
    try:
        cur = lrn.status()["current"]
        task = next(label for label in masks if label != cur["curriculum/task"])
        actors = SyntheticActors(lrn.endpoints.trajectories, canned_unroll(spec, masks[task], cur["run_id"], task),
                                 2, name="t", security=lrn.actor, per_actor=5).start()
        actors.join()
        assert actors.sent == [5, 5]
        tot = drain(lrn, 10)
        assert tot["received"] == 10 and tot["dropped_task"] == 10
        assert tot["rejected"] == tot["malformed"] == tot["batched"] == 0
    finally:
        acc = lrn.stop()
    assert acc is not None
    assert {k: v["received"] for k, v in acc["senders"].items()} == {"t-0#1": 5, "t-1#1": 5}
    assert all(v["dropped_task"] == 5 for v in acc["senders"].values())


def test_raw_subscriber_parses_split_frames() -> None:
    sub = RawSub.__new__(RawSub)  # the parser alone: no connection
    sub.skip, sub.head, sub.body_left, sub.flags, sub.msg_bytes, sub.wire_bytes = 0, bytearray(), 0, 0, 0, 0
    sub.subscribed = True
    long_body = 300
    wire = (b"\x01\x03abc"  # frame 1 of a message (MORE), 3 bytes
            + b"\x02" + long_body.to_bytes(8, "big") + b"x" * long_body  # last frame, long form
            + b"\x00\x00")  # a one-frame message of 0 bytes
    done = []
    for i in range(len(wire)):  # one byte at a time: every header and body split
        done += sub.feed(memoryview(wire)[i:i + 1])
    assert done == [3 + long_body, 0]


@pytest.mark.parametrize("kind,curve", [("raw", False), ("zmq", False), ("zmq", True)])
def test_fan_out_every_subscriber_gets_every_byte(tmp_path: Path, kind: str, curve: bool) -> None:
    import torch

    from benchmarks.fanin_broadcast import learner_run

    torch.manual_seed(0)
    run = learner_run(learner_config(small_model=True, tasks=2))
    msg = run.parameters_message()
    nbytes = payload_bytes(msg)
    keys = generate_keys(str(tmp_path / "keys")).path if curve else None
    endpoint = derive_endpoints(free_tcp_base()).parameters
    pub = Publisher(endpoint, keys)
    subs = SubscriberProcess(endpoint, 3, kind, nbytes // 2, keys)
    try:
        wait_ready(pub, subs, timeout_s=60)
        for _ in range(2):
            got = broadcast(pub, subs, run.parameters_message, timeout_s=60)
            assert got["complete"] == 3 and got["bytes_each"] == [nbytes]
    finally:
        subs.stop()
        pub.close()
