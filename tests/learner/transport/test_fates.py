"""The real TrajectoryReceiver over a real PUSH socket on loopback gives every unroll one true fate.

The learner's side of the receiver (``take`` / ``trained`` / ``end_run``) is driven by hand here, the
way the service's loop drives it, so the order of events -- a task switch while batches are queued --
is exact and so are the expected fates.
"""
from __future__ import annotations

import queue
import time
from typing import Any, Callable

import numpy as np
import pytest
import zmq

from learner.transport.accounting import FATES, Accounting
from learner.transport.receiver import Gate, TrajectoryReceiver
from protocol.endpoints import derive_endpoints, free_tcp_base
from protocol.episodes import EpisodeStat
from protocol.sockets import make_socket, send
from protocol.trajectory import TrajectorySpec

pytestmark = pytest.mark.timeout(60)

T, A, E = 3, 4, 3
SPEC = TrajectorySpec(T, (2,), np.dtype(np.float32), "categorical", A)


def _wait_for(what: str, cond: Callable[[], Any], timeout_s: float = 20.0) -> Any:
    deadline = time.monotonic() + timeout_s
    while not (value := cond()):
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)
    return value


@pytest.fixture
def wire():
    """A started receiver for run ``r1`` (batches of 2 columns, task ``A`` trained) and a PUSH socket to it."""
    ctx = zmq.Context()
    endpoint = derive_endpoints(free_tcp_base()).trajectories
    gate = Gate(run_id="r1", spec=SPEC, active_tasks=frozenset({"A"}), version=10, max_lag=3, batch_size=2)
    acc = Accounting("r1")
    batches: queue.Queue = queue.Queue(maxsize=2)
    episodes: queue.Queue = queue.Queue()
    rx = TrajectoryReceiver(ctx, endpoint, gate, acc, batches, episodes)
    rx.start()
    push = make_socket(ctx, zmq.PUSH, endpoint, bind=False, hwm=100)
    try:
        yield rx, push
    finally:
        push.close(0)
        rx.stop()
        rx.join(5)
        ctx.term()


def test_task_switch_while_batches_are_queued(wire, make_trajectory) -> None:
    rx, push = wire
    acc = rx.acc
    def mk(sender: str, task: str = "A", version: int = 10, **kw: Any):
        return make_trajectory(SPEC, E, run_id="r1", task=task, sender=sender, version=version, **kw)

    # a0, a1: 6 columns -> b1 = a0[0:2], b2 = a0[2] + a1[0], b3 = a1[1:3]; b3 waits for room in the queue
    send(push, mk("a", seq=0, episodes=[EpisodeStat("A", 1.0, 2)]).to_message())
    send(push, mk("a", seq=1).to_message())
    _wait_for("two batches queued", lambda: rx.batches.full() and acc.totals()["received"] == 2)
    b1 = rx.take(1.0)
    assert b1 is not None and b1.sources == () and b1.tasks == ["A", "A"]
    rx.trained(b1)  # a0's first columns were trained on, but its last are in b2: b2 decides a0's fate
    _wait_for("b3 queued", lambda: rx.batches.full())
    with rx.gate.lock:  # the curriculum moved on while b2 and b3 sat in the queue
        rx.gate.active_tasks = frozenset({"B"})
    send(push, mk("b", seq=0).to_message())  # task A: no longer trained
    send(push, mk("c", task="B", seq=0).to_message())  # 3 columns: one batch, its last column waits
    send(push, mk("l", task="B", seq=0, version=6).to_message())  # 4 versions behind, max lag 3
    bad = mk("d", task="B", seq=0).to_message()
    bad.arrays["rewards"] = np.full((T, E), np.nan, np.float32)
    send(push, bad)
    send(push, make_trajectory(SPEC, E, run_id="r0", task="B", sender="e",
                               episodes=[EpisodeStat("B", 9.0, 1)] * 2).to_message())  # another run's
    assert rx.take(1.0) is None and rx.take(1.0) is None  # b2, b3: task A stopped being trained -> discarded
    c = _wait_for("the B batch", lambda: rx.take(0.1))
    assert c.tasks == ["B", "B"] and c.sources == ()
    rx.trained(c)
    _wait_for("every unroll counted", lambda: acc.totals()["received"] == 6 and acc.totals()["unrolls_other_run"])
    rx.end_run()  # c's last column is still queued: left over
    snap = acc.snapshot()
    fates = {k: {f: s[f] for f in FATES if s[f]} for k, s in snap["senders"].items()}
    assert fates == {
        "a#0": {"discarded": 2},  # by the last-columns rule: b2 (a0) and b3 (a1) were discarded
        "b#0": {"dropped_task": 1},
        "c#0": {"leftover": 1},
        "l#0": {"dropped_lag": 1},
        "d#0": {"rejected": 1},
    }
    for key, s in snap["senders"].items():
        assert s["received"] == sum(s[f] for f in FATES), (key, s)
    assert "e#0" not in snap["senders"] and snap["unrolls_other_run"] == 1 and snap["episodes_dropped_run"] == 2
    # this run's episodes went to the learner, whatever their unroll's fate; the other run's did not
    assert [rx.episodes.get_nowait() for _ in range(rx.episodes.qsize())] == [("r1", EpisodeStat("A", 1.0, 2))]
    assert rx.batches.empty()


def test_run_end_while_the_receiver_waits_for_room(wire, make_trajectory) -> None:
    rx, push = wire
    for seq in range(4):  # 12 columns: 6 batches, 2 fit the queue, the third waits in the receiver
        send(push, make_trajectory(SPEC, E, run_id="r1", task="A", sender="a", seq=seq, version=10).to_message())
    _wait_for("a full queue", lambda: rx.batches.full() and rx.acc.totals()["received"] >= 2)
    rx.end_run()
    _wait_for("the rest counted", lambda: rx.acc.totals()["received"] + rx.acc.totals()["unrolls_other_run"] == 4)
    time.sleep(0.2)  # nothing more may arrive for r1 once the run ended
    s = rx.acc.snapshot()["senders"]["a#0"]
    assert s["received"] == sum(s[f] for f in FATES) and s["leftover"] == s["received"]
    assert rx.batches.empty()


def test_a_batch_that_went_stale_in_the_queue_is_dropped_for_lag(wire, make_trajectory) -> None:
    """A backlog queued while the learner was slow is dropped once it is more than max_policy_lag behind,
    instead of being trained late forever (on-policy actors would keep it at that depth)."""
    rx, push = wire
    acc = rx.acc
    for seq, version in enumerate((10, 9)):  # 6 columns -> b1 = u0[0:2] (v10), b2 = u0[2] + u1[0] (v10, v9)
        send(push, make_trajectory(SPEC, E, run_id="r1", task="A", sender="a", seq=seq, version=version).to_message())
    _wait_for("two batches queued", lambda: rx.batches.full() and acc.totals()["received"] == 2)
    with rx.gate.lock:  # the learner trained on: b1's columns are 3 versions behind (allowed), b2's oldest 4
        rx.gate.version = 13
    b1 = rx.take(1.0)
    assert b1 is not None and b1.versions.tolist() == [10, 10]
    rx.trained(b1)
    assert rx.take(1.0) is None  # b2 (u0's last column): dropped for lag
    _wait_for("b3 queued", lambda: not rx.batches.empty())
    assert rx.take(1.0) is None  # b3 = u1[1:3], version 9: 4 behind as well
    rx.end_run()
    s = acc.snapshot()["senders"]["a#0"]
    assert s["received"] == sum(s[f] for f in FATES) == 2
    assert s["dropped_lag"] == 2 and s["batched"] == 0  # both unrolls' last columns were in stale batches


def test_standing_names_the_senders_with_untrained_unrolls_and_their_newest_seq(wire, make_trajectory) -> None:
    """What the learner tells on-policy actors (learner.run.on_policy.needed_actors) rests on this: a
    sender is held from the moment its unroll is queued until the fate of the batch with its last columns
    is settled."""
    rx, push = wire

    def mk(sender: str, seq: int, task: str = "A"):
        return make_trajectory(SPEC, E, run_id="r1", task=task, sender=sender, seq=seq, version=10).to_message()

    assert rx.standing("r1") == (frozenset(), {})
    send(push, mk("a", 0))  # 3 columns: b1 = a0[0:2] is cut, a0[2] waits
    _wait_for("b1", lambda: not rx.batches.empty())
    assert rx.standing("r1") == ({"a"}, {"a": 0})
    b1 = rx.take(1.0)
    rx.trained(b1)
    assert rx.standing("r1")[0] == {"a"}  # its last column is not trained yet
    send(push, mk("b", 4))  # b2 = a0[2] + b4[0], b3 = b4[1:3]
    _wait_for("b2 and b3", lambda: rx.batches.full())
    assert rx.standing("r1") == ({"a", "b"}, {"a": 0, "b": 4})
    rx.trained(rx.take(1.0))
    assert rx.standing("r1")[0] == {"b"}
    rx.settle(rx.take(1.0), "discarded")  # any fate releases the sender
    assert rx.standing("r1")[0] == frozenset()
    send(push, mk("c", 2, task="B"))  # task B is not trained: dropped, never held, but seen
    send(push, mk("a", 1))  # 3 columns: b4 = a1[0:2], a1[2] waits
    _wait_for("a1", lambda: rx.standing("r1")[1].get("a") == 1 and rx.standing("r1")[1].get("c") == 2)
    assert rx.standing("r1")[0] == {"a"}
    assert rx.standing("r0") == (frozenset(), {})  # another run's
    # actors that lead (actors.lead_unrolls) are told how many: a second unroll of a before its first is trained
    send(push, mk("a", 2))
    _wait_for("a2", lambda: rx.standing_counts("r1")[1].get("a") == 2)
    assert rx.standing_counts("r1") == ({"a": 2}, {"a": 2, "b": 4, "c": 2})
    assert rx.standing("r1")[0] == {"a"}
    rx.end_run()  # a1's columns are left over: nothing is held, and the run's sequence numbers are gone
    _wait_for("the run closed", lambda: rx.standing("r1") == (frozenset(), {}))
