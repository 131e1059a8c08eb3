"""Socket helpers on real ZeroMQ sockets over loopback TCP (and one IPC endpoint)."""
from __future__ import annotations

import time

import numpy as np
import pytest
import zmq

from protocol.endpoints import derive_endpoints, free_tcp_base
from protocol.errors import ProtocolError, TransportError
from protocol.messages import Kind, Message
from protocol.sockets import drain_latest, make_socket, make_sub, recv, recv_routed, send, send_routed, send_with_timeout

pytestmark = pytest.mark.timeout(60)


def _trajectory(seq: int, n: int = 6) -> Message:
    return Message(Kind.TRAJECTORY, sender="actor-1", incarnation=2, seq=seq, policy_version=seq,
                   meta={"task": "Room"}, arrays={"obs": np.full((n, 3), seq, dtype=np.int16),
                                                  "rewards": np.linspace(0, 1, n, dtype=np.float32)})


def _recv_within(sock: zmq.Socket, timeout_s: float = 5.0) -> Message:
    assert sock.poll(int(timeout_s * 1000), zmq.POLLIN), "nothing arrived in time"
    return recv(sock)


def _push_pull_round_trip(ctx: zmq.Context, endpoint: str) -> None:
    pull = make_socket(ctx, zmq.PULL, endpoint, bind=True, hwm=8)
    push = make_socket(ctx, zmq.PUSH, endpoint, bind=False, hwm=8)
    try:
        for seq in (1, 2, 3):
            send(push, _trajectory(seq))
        for seq in (1, 2, 3):
            got = _recv_within(pull)
            assert (got.kind, got.sender, got.incarnation, got.seq) == (Kind.TRAJECTORY, "actor-1", 2, seq)
            assert got.meta == {"task": "Room"}
            np.testing.assert_array_equal(got.arrays["obs"], np.full((6, 3), seq, dtype=np.int16))
            np.testing.assert_array_equal(got.arrays["rewards"], np.linspace(0, 1, 6, dtype=np.float32))
    finally:
        push.close(0)
        pull.close(0)


def test_push_pull_over_loopback_tcp(ctx: zmq.Context) -> None:
    _push_pull_round_trip(ctx, derive_endpoints(free_tcp_base()).trajectories)


def test_push_pull_over_ipc(ctx: zmq.Context, tmp_path) -> None:
    eps = derive_endpoints(f"ipc://{tmp_path}/learner")
    _push_pull_round_trip(ctx, eps.trajectories)
    assert (tmp_path / "learner.trajectories").exists()


def test_recv_raises_protocol_error_on_garbage(ctx: zmq.Context) -> None:
    endpoint = derive_endpoints(free_tcp_base()).trajectories
    pull = make_socket(ctx, zmq.PULL, endpoint, bind=True)
    push = make_socket(ctx, zmq.PUSH, endpoint, bind=False)
    try:
        push.send_multipart([b"\xff\x00 not msgpack", b"x"])
        assert pull.poll(5000, zmq.POLLIN)
        with pytest.raises(ProtocolError):
            recv(pull)
        send(push, _trajectory(9))  # the socket is still usable after a bad message
        assert _recv_within(pull).seq == 9
    finally:
        push.close(0)
        pull.close(0)


def test_router_keeps_the_identity_of_a_malformed_message(ctx: zmq.Context) -> None:
    endpoint = derive_endpoints(free_tcp_base()).control
    router = make_socket(ctx, zmq.ROUTER, endpoint, bind=True)
    dealer = make_socket(ctx, zmq.DEALER, endpoint, bind=False)
    try:
        dealer.send_multipart([b"garbage"])
        assert router.poll(5000, zmq.POLLIN)
        with pytest.raises(ProtocolError) as info:
            recv_routed(router)
        ident = info.value.identity  # type: ignore[attr-defined]
        send(dealer, Message(Kind.STATUS, sender="cli-x"))
        assert router.poll(5000, zmq.POLLIN)
        ident2, msg = recv_routed(router)
        assert ident2 == ident and msg.kind is Kind.STATUS
        send_routed(router, ident, Message(Kind.REPLY, sender="learner", meta={"ok": True}))
        assert _recv_within(dealer).meta == {"ok": True}
    finally:
        dealer.close(0)
        router.close(0)


def test_send_with_timeout_without_a_peer_returns_false(ctx: zmq.Context) -> None:
    push = make_socket(ctx, zmq.PUSH, derive_endpoints(free_tcp_base()).trajectories, bind=True, hwm=1)
    try:
        t0 = time.monotonic()
        assert send_with_timeout(push, _trajectory(1), timeout_ms=50) is False
        elapsed = time.monotonic() - t0
        assert 0.04 <= elapsed < 2.0  # it waited for the timeout, not forever
    finally:
        push.close(0)


def test_send_with_timeout_returns_false_when_the_high_water_mark_is_full(ctx: zmq.Context) -> None:
    endpoint = derive_endpoints(free_tcp_base()).trajectories
    pull = make_socket(ctx, zmq.PULL, endpoint, bind=False, hwm=1)
    pull.setsockopt(zmq.RCVBUF, 4096)
    push = ctx.socket(zmq.PUSH)
    push.setsockopt(zmq.LINGER, 0)
    push.setsockopt(zmq.SNDHWM, 1)
    push.setsockopt(zmq.SNDBUF, 4096)
    push.bind(endpoint)
    try:
        big = Message(Kind.TRAJECTORY, sender="a", arrays={"obs": np.zeros(256 * 1024, np.uint8)})
        assert push.poll(5000, zmq.POLLOUT), "the peer never connected"
        sent = 0
        deadline = time.monotonic() + 10
        while send_with_timeout(push, big, timeout_ms=100):
            sent += 1
            assert time.monotonic() < deadline, f"sent {sent} messages without the HWM ever filling"
        # HWM of 1 on each side plus what the small kernel buffers hold of one message
        assert 1 <= sent <= 6
        assert send_with_timeout(push, big, timeout_ms=20) is False
        assert _recv_within(pull).kind is Kind.TRAJECTORY  # the reader frees room ...
        deadline = time.monotonic() + 5
        while not send_with_timeout(push, big, timeout_ms=100):  # ... and sending resumes
            assert time.monotonic() < deadline, "sending did not resume after the reader took a message"
    finally:
        push.close(0)
        pull.close(0)


def _wait_for_subscription(pub: zmq.Socket, sub: zmq.Socket) -> None:
    """PUB drops messages until the SUB's subscription has arrived: publish probes until one lands."""
    deadline = time.monotonic() + 5
    while True:
        send(pub, Message(Kind.PARAMETERS, sender="learner", policy_version=0, meta={"probe": True}))
        if sub.poll(20, zmq.POLLIN):
            break
        assert time.monotonic() < deadline, "the subscription never reached the publisher"
    while sub.poll(50, zmq.POLLIN):  # drop every probe still in flight
        sub.recv_multipart()


def test_drain_latest_keeps_the_newest_and_counts_malformed(ctx: zmq.Context) -> None:
    endpoint = derive_endpoints(free_tcp_base()).parameters
    pub = make_socket(ctx, zmq.PUB, endpoint, bind=True, hwm=100)
    sub = make_sub(ctx, endpoint, hwm=100)
    try:
        _wait_for_subscription(pub, sub)
        assert drain_latest(sub) == (None, 0)
        weights = lambda v: Message(Kind.PARAMETERS, sender="learner", policy_version=v,  # noqa: E731
                                    arrays={"w": np.full(4, v, np.float32)})
        send(pub, weights(1))
        pub.send_multipart([b"\x93garbage"])
        send(pub, weights(2))
        send(pub, weights(3))
        pub.send_multipart([b"\x81\xa1v\x01", b"header is not complete"])
        send(pub, weights(4))
        newest, bad, returned = None, 0, 0
        deadline = time.monotonic() + 5
        assert sub.poll(5000, zmq.POLLIN)
        time.sleep(0.1)  # let the I/O thread queue the whole burst (the test works without, but proves less)
        while newest is None or newest.policy_version != 4:
            assert time.monotonic() < deadline, f"newest so far {newest}, malformed {bad}"
            got, skipped = drain_latest(sub)
            bad += skipped
            if got is not None:
                newest, returned = got, returned + 1
            sub.poll(20, zmq.POLLIN)
        assert bad == 2
        assert returned < 4, "drain_latest handed out older messages instead of skipping to the newest"
        np.testing.assert_array_equal(newest.arrays["w"], np.full(4, 4, np.float32))
        assert drain_latest(sub) == (None, 0)  # everything was consumed
    finally:
        sub.close(0)
        pub.close(0)


def test_make_socket_turns_an_address_in_use_into_transport_error(ctx: zmq.Context) -> None:
    endpoint = derive_endpoints(free_tcp_base()).control
    first = make_socket(ctx, zmq.ROUTER, endpoint, bind=True)
    try:
        with pytest.raises(TransportError, match=f"cannot bind {endpoint}") as err:
            make_socket(ctx, zmq.ROUTER, endpoint, bind=True)
        assert str(err.value).endswith("(is another learner using this address?)")
    finally:
        first.close(0)


@pytest.mark.parametrize("endpoint", ["tcp://nohost.invalid:5000", "tcp://192.0.2.1:5000"])  # 192.0.2.0/24: TEST-NET
def test_binding_an_address_that_is_not_this_hosts_says_so(ctx: zmq.Context, endpoint: str) -> None:
    """Not "is another learner using this address?": nothing can be, the address is not one of this host's."""
    with pytest.raises(TransportError, match=f"cannot bind {endpoint}") as err:
        make_socket(ctx, zmq.ROUTER, endpoint, bind=True)
    assert str(err.value).endswith("(a learner binds an address of this host: an interface IP, a host name that "
                                   "resolves to one, or 0.0.0.0)"), str(err.value)


# -- endpoints -------------------------------------------------------------------------------------

def test_derive_endpoints_tcp() -> None:
    eps = derive_endpoints("tcp://127.0.0.1:5550")
    assert (eps.control, eps.trajectories, eps.parameters, eps.metrics) == (
        "tcp://127.0.0.1:5550", "tcp://127.0.0.1:5551", "tcp://127.0.0.1:5552", "tcp://127.0.0.1:5553")
    assert derive_endpoints("tcp://[::1]:7000").metrics == "tcp://[::1]:7003"
    assert derive_endpoints("tcp://learner-host:65532").metrics == "tcp://learner-host:65535"


def test_derive_endpoints_ipc() -> None:
    eps = derive_endpoints("ipc:///tmp/dpnet/run")
    assert (eps.control, eps.trajectories, eps.parameters, eps.metrics) == (
        "ipc:///tmp/dpnet/run.control", "ipc:///tmp/dpnet/run.trajectories", "ipc:///tmp/dpnet/run.parameters",
        "ipc:///tmp/dpnet/run.metrics")


@pytest.mark.parametrize("address", ["udp://127.0.0.1:5000", "127.0.0.1:5000", "tcp://127.0.0.1", "tcp://:5000",
                                     "ipc://", "inproc://learner", "tcp://127.0.0.1:50x0", ""])
def test_derive_endpoints_rejects_bad_addresses(address: str) -> None:
    with pytest.raises(ValueError, match="expected tcp://HOST:PORT or ipc://PATH"):
        derive_endpoints(address)


@pytest.mark.parametrize("port", [0, 65533, 65535, 70000])
def test_derive_endpoints_rejects_ports_without_room_for_the_offsets(port: int) -> None:
    with pytest.raises(ValueError, match="port must be in 1..65532"):
        derive_endpoints(f"tcp://127.0.0.1:{port}")


def test_free_tcp_base_gives_four_bindable_ports(ctx: zmq.Context) -> None:
    base = free_tcp_base()
    assert base.startswith("tcp://127.0.0.1:")
    eps = derive_endpoints(base)
    socks = [make_socket(ctx, zmq.PULL, e, bind=True) for e in (eps.control, eps.trajectories, eps.parameters,
                                                                 eps.metrics)]
    for s in socks:
        s.close(0)
