"""Incarnations and unrolls lost in flight.

The accounting counts ``lost = last_seq + 1 - received`` for an incarnation once it ends (replaced, said
GOODBYE, or the run ended); the real control server on a real socket keeps the incarnation of a process
that reconnects (same token) and gives a new process under the same name the next one, ending the old.
"""
from __future__ import annotations

import time
from typing import Iterator

import pytest
import zmq

from learner.transport.accounting import Accounting
from learner.transport.control_server import ControlServer
from protocol.endpoints import derive_endpoints, free_tcp_base
from protocol.messages import Kind, Message
from protocol.sockets import make_socket, recv, send

pytestmark = pytest.mark.timeout(60)


def test_lost_unrolls_are_counted_from_sequence_numbers_when_an_incarnation_ends() -> None:
    acc = Accounting("r1")
    for seq in (0, 1, 3, 5):  # 2 and 4 never arrive
        assert acc.received("r1", "a", 0, seq)
    for seq in (0, 1, 2):
        acc.received("r1", "b", 0, seq)
    acc.received("r2", "a", 0, 9)  # another run's unroll is not this incarnation's
    snap = acc.snapshot()["senders"]
    assert snap["a#0"]["lost"] is None and acc.totals()["lost"] == 0  # alive: not counted yet

    acc.end_incarnation("a", 0)  # replaced by a new process (or its GOODBYE)
    assert acc.snapshot()["senders"]["a#0"]["lost"] == 2 and acc.totals()["lost"] == 2
    acc.received("r1", "a", 0, 4)  # an unroll still in flight arrives after the end
    assert acc.snapshot()["senders"]["a#0"]["lost"] == 1 and acc.totals()["lost"] == 1
    acc.end_incarnation("c", 3)  # sent nothing to this run: no entry appears
    assert "c#3" not in acc.snapshot()["senders"]

    acc.end_incarnations()  # the run ends: every incarnation has ended
    snap = acc.snapshot()["senders"]
    assert snap["b#0"]["lost"] == 0 and snap["a#0"]["lost"] == 1 and acc.totals()["lost"] == 1
    acc.begin("r2")
    assert acc.totals()["lost"] == 0


class _Dealer:
    """A raw DEALER socket that says HELLO as an actor process would (one socket = one connection)."""

    def __init__(self, ctx: zmq.Context, endpoint: str) -> None:
        self.sock = make_socket(ctx, zmq.DEALER, endpoint, bind=False, linger_ms=0)

    def hello(self, name: str, token: str) -> Message:
        send(self.sock, Message(Kind.HELLO, sender=name, meta={"role": "actor", "name": name, "token": token}))
        assert self.sock.poll(5000, zmq.POLLIN), "no WELCOME"
        msg = recv(self.sock)
        assert msg.kind == Kind.WELCOME
        return msg

    def close(self) -> None:
        self.sock.close(0)


@pytest.fixture
def control() -> Iterator[tuple[zmq.Context, ControlServer, list]]:
    ctx = zmq.Context()
    endpoint = derive_endpoints(free_tcp_base()).control
    srv = ControlServer(ctx, endpoint, lambda m: Message(Kind.REPLY, sender="learner"), lambda name: None,
                        lambda: 0, liveness_s=5.0)
    ended: list = []
    srv.on_incarnation_end = lambda name, inc: ended.append((name, inc))
    srv.start()
    try:
        yield ctx, srv, ended
    finally:
        srv.stop()
        srv.join(5)
        ctx.destroy(linger=0)


def test_a_reconnect_keeps_the_incarnation_and_a_new_process_gets_the_next(control) -> None:
    ctx, srv, ended = control
    endpoint = srv.sock.getsockopt_string(zmq.LAST_ENDPOINT)
    first = _Dealer(ctx, endpoint)
    w = first.hello("actor-0", "process-A")
    assert (w.meta["actor_id"], w.meta["incarnation"]) == (0, 0) and w.meta["learner"] == srv.token
    first.close()

    again = _Dealer(ctx, endpoint)  # the same process on a fresh socket (its liveness ran out)
    w = again.hello("actor-0", "process-A")
    assert (w.meta["actor_id"], w.meta["incarnation"]) == (0, 0) and ended == []
    assert w.meta["learner"] == srv.token  # the same learner: the actor keeps counting its unrolls
    again.close()

    new = _Dealer(ctx, endpoint)  # a new process under the same name (a supervisor restart)
    w = new.hello("actor-0", "process-B")
    assert (w.meta["actor_id"], w.meta["incarnation"]) == (0, 1) and ended == [("actor-0", 0)]
    deadline = time.monotonic() + 2
    while srv.snapshot()[0]["incarnation"] != 1:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    assert sum(a["incarnation"] for a in srv.snapshot()) == 1  # actors/restarts counts the restart only
    new.close()
