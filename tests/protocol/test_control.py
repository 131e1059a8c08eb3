"""The control channel client against a minimal ROUTER server written here, on loopback TCP."""
from __future__ import annotations

import itertools
import queue
import threading
import time
from dataclasses import dataclass
from typing import Iterator, Optional

import pytest
import zmq

from protocol.codec import encode
from protocol.control import ControlClient, request
from protocol.endpoints import derive_endpoints, free_tcp_base
from protocol.errors import ProtocolError, TransportError
from protocol.messages import Kind, Message
from protocol.sockets import make_socket, recv_routed, send_routed

pytestmark = pytest.mark.timeout(60)

HEARTBEAT_S = 0.05
LIVENESS = 3


@dataclass
class Received:
    identity: bytes
    msg: Message
    at: float


class MiniServer:
    """A ROUTER socket owned by one thread: logs what arrives, sends what the test queues, and answers
    heartbeats (and STATUS requests) while ``answering`` is set."""

    def __init__(self, ctx: zmq.Context, endpoint: str) -> None:
        self.sock = make_socket(ctx, zmq.ROUTER, endpoint, bind=True)
        self.inbox: "queue.Queue[Received]" = queue.Queue()
        self.outbox: "queue.Queue[tuple[bytes, list]]" = queue.Queue()
        self.answering = threading.Event()
        self.answering.set()
        self.errors: list[ProtocolError] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="mini-router", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        try:
            while not self._stop.is_set():
                while not self.outbox.empty():
                    ident, frames = self.outbox.get_nowait()
                    self.sock.send_multipart([ident, *frames])
                if not self.sock.poll(10, zmq.POLLIN):
                    continue
                try:
                    ident, msg = recv_routed(self.sock)
                except ProtocolError as exc:
                    self.errors.append(exc)
                    continue
                self.inbox.put(Received(ident, msg, time.monotonic()))
                if self.answering.is_set() and msg.kind == Kind.HEARTBEAT:
                    send_routed(self.sock, ident, Message(Kind.HEARTBEAT, sender="learner"))
                if self.answering.is_set() and msg.kind == Kind.STATUS:
                    send_routed(self.sock, ident, Message(Kind.REPLY, sender="learner", meta={"asked": msg.sender}))
        finally:
            self.sock.close(0)

    def reply(self, identity: bytes, msg: Message) -> None:
        self.outbox.put((identity, [bytes(f) for f in encode(msg)]))

    def send_raw(self, identity: bytes, frames: list) -> None:
        self.outbox.put((identity, frames))

    def expect(self, kind: Kind, timeout_s: float = 3.0, identity: Optional[bytes] = None,
               not_identity: Optional[bytes] = None) -> Received:
        """The next message of ``kind`` (matching the identity filters); others are skipped."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            assert left > 0, f"no {kind.name} arrived within {timeout_s}s"
            try:
                got = self.inbox.get(timeout=left)
            except queue.Empty:
                continue
            if got.msg.kind != kind:
                continue
            if identity is not None and got.identity != identity:
                continue
            if not_identity is not None and got.identity == not_identity:
                continue
            return got

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        assert not self._thread.is_alive()


@pytest.fixture
def endpoint() -> str:
    return derive_endpoints(free_tcp_base()).control


@pytest.fixture
def server(ctx: zmq.Context, endpoint: str) -> Iterator[MiniServer]:
    srv = MiniServer(ctx, endpoint)
    yield srv
    srv.close()


class Clients:
    """Starts ControlClients and makes sure every one is stopped at the end of the test."""

    def __init__(self) -> None:
        self.started: list[ControlClient] = []

    def start(self, ctx: zmq.Context, endpoint: str, **kwargs) -> ControlClient:
        kwargs.setdefault("heartbeat_s", HEARTBEAT_S)
        kwargs.setdefault("liveness", LIVENESS)
        kwargs.setdefault("backoff_s", (0.05, 0.4))
        client = ControlClient(ctx, endpoint, **kwargs)
        client.start()
        self.started.append(client)
        return client


@pytest.fixture
def clients() -> Iterator[Clients]:
    c = Clients()
    yield c
    for client in c.started:
        client.stop(timeout_s=2)
        assert not client._thread.is_alive()


def _welcome(server: MiniServer, hello: Received, **meta) -> None:
    server.reply(hello.identity, Message(Kind.WELCOME, sender="learner", policy_version=3, meta=meta))


def test_hello_then_welcome_connects_and_reaches_events(ctx, endpoint, server, clients) -> None:
    client = clients.start(ctx, endpoint, role="actor", name="actor-3", hello_meta={"pid": 4242, "envs": 16})
    hello = server.expect(Kind.HELLO)
    assert hello.msg.sender == "actor-3"
    assert hello.msg.meta == {"role": "actor", "name": "actor-3", "pid": 4242, "envs": 16, "token": client.token}
    assert not client.connected.is_set()
    _welcome(server, hello, actor_id=7, incarnation=0)
    assert client.connected.wait(3)
    ev = client.events.get(timeout=3)
    assert ev.kind is Kind.WELCOME and ev.meta == {"actor_id": 7, "incarnation": 0} and ev.policy_version == 3
    assert client.reconnects == 0


def test_heartbeats_carry_status_and_are_periodic(ctx, endpoint, server, clients) -> None:
    counter = itertools.count(1)
    client = clients.start(ctx, endpoint, role="actor", name="actor-1",
                           status_fn=lambda: {"unrolls_sent": next(counter), "task": "Room"})
    hello = server.expect(Kind.HELLO)
    _welcome(server, hello)
    assert client.connected.wait(3)
    beats = [server.expect(Kind.HEARTBEAT, identity=hello.identity) for _ in range(6)]
    for b in beats:
        assert b.msg.sender == "actor-1" and b.msg.meta["task"] == "Room"
    sent = [b.msg.meta["unrolls_sent"] for b in beats]
    assert sent == sorted(sent) and len(set(sent)) == 6  # status_fn is asked before every heartbeat
    seqs = [b.msg.seq for b in beats]
    assert seqs == sorted(seqs) and len(set(seqs)) == 6
    gaps = [b.at - a.at for a, b in zip(beats, beats[1:])]
    assert min(gaps) >= HEARTBEAT_S * 0.5, gaps  # not a busy loop
    assert sum(gaps) / len(gaps) < HEARTBEAT_S * 6, gaps  # and not stalled
    # answered heartbeats keep the session alive and are not handed to the owner
    assert client.reconnects == 0 and client.connected.is_set()
    assert [client.events.get_nowait().kind for _ in range(client.events.qsize())] == [Kind.WELCOME]


def test_silent_server_causes_reconnect_on_a_fresh_identity_with_backoff(ctx, endpoint, server, clients) -> None:
    client = clients.start(ctx, endpoint, role="actor", name="actor-2", backoff_s=(0.1, 1.0))
    first = server.expect(Kind.HELLO)
    _welcome(server, first)
    assert client.connected.wait(3)
    server.expect(Kind.HEARTBEAT, identity=first.identity)
    server.answering.clear()
    t_silent = time.monotonic()

    # liveness runs out after LIVENESS unanswered heartbeats: a new socket says HELLO again
    second = server.expect(Kind.HELLO, not_identity=first.identity)
    assert second.identity != first.identity
    assert second.msg.meta["name"] == "actor-2"
    assert second.msg.meta["token"] == first.msg.meta["token"] == client.token  # the same process: same token
    assert second.at - t_silent >= LIVENESS * HEARTBEAT_S * 0.8
    assert client.reconnects >= 1
    assert not client.connected.is_set()  # cleared until a new WELCOME

    # nobody welcomes it: each new session starts later than the previous one (doubling back-off)
    starts = [second.at]
    seen = {first.identity, second.identity}
    while len(starts) < 4:
        got = server.expect(Kind.HELLO, timeout_s=5)
        if got.identity not in seen:
            seen.add(got.identity)
            starts.append(got.at)
    gaps = [b - a for a, b in zip(starts, starts[1:])]
    # expected about 0.15 + 0.2, 0.15 + 0.4, 0.15 + 0.8 s
    assert gaps[1] > gaps[0] + 0.1 and gaps[2] > gaps[1] + 0.2, gaps
    assert client.reconnects >= 4

    # a WELCOME on the current identity connects it again, and its heartbeats come from that socket
    server.answering.set()
    deadline = time.monotonic() + 5
    while not client.connected.is_set():  # a HELLO may come from a session that is just ending: retry
        assert time.monotonic() < deadline, "the client never took a WELCOME after reconnecting"
        newest = server.expect(Kind.HELLO, timeout_s=5)
        _welcome(server, newest)
        client.connected.wait(LIVENESS * HEARTBEAT_S * 2)
    server.expect(Kind.HEARTBEAT, not_identity=first.identity)


def test_stop_with_goodbye_delivers_it(ctx, endpoint, server, clients) -> None:
    client = clients.start(ctx, endpoint, role="actor", name="actor-9")
    hello = server.expect(Kind.HELLO)
    _welcome(server, hello)
    assert client.connected.wait(3)
    client.stop(goodbye={"sent": 17, "reason": "done"})
    assert not client._thread.is_alive()
    bye = server.expect(Kind.GOODBYE, identity=hello.identity)
    assert bye.msg.sender == "actor-9" and bye.msg.meta == {"sent": 17, "reason": "done"}


def test_malformed_message_from_the_server_is_counted_not_fatal(ctx, endpoint, server, clients) -> None:
    client = clients.start(ctx, endpoint, role="actor", name="actor-5")
    hello = server.expect(Kind.HELLO)
    server.send_raw(hello.identity, [b"\xc1 not a header"])
    deadline = time.monotonic() + 3
    while client.bad_messages < 1:
        assert time.monotonic() < deadline, "the malformed message was not counted"
        time.sleep(0.01)
    _welcome(server, hello)
    assert client.connected.wait(3)
    assert client.events.get(timeout=3).kind is Kind.WELCOME


def test_request_gets_the_answer(endpoint, server) -> None:
    answer = request(endpoint, Message(Kind.STATUS, sender="cli-test"), timeout_s=3)
    assert answer.kind is Kind.REPLY and answer.meta == {"asked": "cli-test"}
    asked = server.expect(Kind.STATUS)
    assert asked.msg.sender == "cli-test"


def test_request_names_a_sender_when_none_is_given(endpoint, server) -> None:
    answer = request(endpoint, Message(Kind.STATUS), timeout_s=3)
    assert answer.meta["asked"].startswith("cli-")


def test_request_without_a_listener_raises_a_helpful_transport_error() -> None:
    endpoint = derive_endpoints(free_tcp_base()).control
    t0 = time.monotonic()
    with pytest.raises(TransportError) as info:
        request(endpoint, Message(Kind.STATUS), timeout_s=0.3)
    assert time.monotonic() - t0 < 3
    text = str(info.value)
    assert endpoint in text and "0.3s" in text
    assert "dpnet learner" in text and "address" in text
