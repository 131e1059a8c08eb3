"""Socket helpers: every send and receive of a dpnet message goes through here.

- PUSH/PULL for trajectories with a bounded high-water mark, so a slow learner slows actors down
  instead of growing memory.
- PUB/SUB for parameters and metrics; subscribers keep only the newest message (``drain_latest``).
- ROUTER/DEALER for control: identities, a version handshake and heartbeats with a liveness count
  live in :mod:`protocol.control`.
"""
from __future__ import annotations

import errno
from typing import TYPE_CHECKING, Optional

import zmq

from protocol.codec import decode, encode
from protocol.errors import ProtocolError, TransportError
from protocol.messages import DEFAULT_MAX_MESSAGE_BYTES, Message

if TYPE_CHECKING:
    from protocol.auth import Security

DEFAULT_TRAJECTORY_HWM = 8
DEFAULT_PARAMETER_HWM = 2


def send(sock: zmq.Socket, msg: Message, flags: int = 0) -> None:
    """Encode and send ``msg`` without copying array buffers."""
    sock.send_multipart(encode(msg), flags=flags, copy=False)


def send_routed(sock: zmq.Socket, identity: bytes, msg: Message) -> None:
    """Send ``msg`` from a ROUTER socket to the peer with ``identity``."""
    sock.send_multipart([identity, *encode(msg)], copy=False)


def recv(sock: zmq.Socket, flags: int = 0, max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES) -> Message:
    """Receive and decode one message (raises :class:`ProtocolError` on malformed input)."""
    return decode(sock.recv_multipart(flags=flags, copy=False), max_bytes=max_bytes)


def recv_routed(sock: zmq.Socket, max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES) -> tuple[bytes, Message]:
    """Receive on a ROUTER socket: returns ``(identity, message)``; the identity survives a ProtocolError
    as the ``identity`` attribute of the raised exception so the caller can answer with an ERROR."""
    identity, _role, msg = recv_routed_with_role(sock, max_bytes)
    return identity, msg


def recv_routed_with_role(sock: zmq.Socket,
                          max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES) -> tuple[bytes, Optional[str], Message]:
    """Like :func:`recv_routed`, also returning the sender's role (``"actor"``, ``"admin"``) on a
    CURVE-secured socket, None on a plain one; a ProtocolError carries ``identity`` and ``role``."""
    from protocol.auth import peer_role

    frames = sock.recv_multipart(copy=False)
    identity = bytes(frames[0].buffer)
    role = peer_role(frames[-1])  # content frames carry the connection's metadata
    try:
        return identity, role, decode(frames[1:], max_bytes=max_bytes)
    except ProtocolError as exc:
        exc.identity = identity  # type: ignore[attr-defined]
        exc.role = role  # type: ignore[attr-defined]
        raise


def _secure(sock: zmq.Socket, security: Optional["Security"]) -> None:
    """Apply ``security`` before bind/connect; a failure closes the socket and propagates."""
    if security is None:
        return
    try:
        security.apply(sock)
    except Exception:
        sock.close(0)
        raise


def make_socket(ctx: zmq.Context, kind: int, endpoint: str, bind: bool, hwm: Optional[int] = None,
                linger_ms: int = 0, security: Optional["Security"] = None,
                max_frame_bytes: Optional[int] = None) -> zmq.Socket:
    """Create a socket of ``kind``, set its high-water marks and linger, and bind or connect it.

    ``security`` (see :mod:`protocol.auth`) makes it a CURVE server or client; None is plain TCP.
    ``max_frame_bytes`` sets ``ZMQ_MAXMSGSIZE``: a peer sending a larger frame is disconnected before
    the frame is read (see :mod:`protocol.limits`); None: no cap.

    Raises:
        TransportError: if the endpoint cannot be bound (in use, bad address) or connected.
        AuthError: if ``security`` is a server side whose authenticator is not running.
    """
    sock = ctx.socket(kind)
    _secure(sock, security)
    sock.setsockopt(zmq.LINGER, linger_ms)
    if max_frame_bytes is not None:
        sock.setsockopt(zmq.MAXMSGSIZE, int(max_frame_bytes))
    if hwm is not None:
        sock.setsockopt(zmq.SNDHWM, hwm)
        sock.setsockopt(zmq.RCVHWM, hwm)
    if kind in (zmq.DEALER, zmq.PUSH, zmq.SUB):
        sock.setsockopt(zmq.RECONNECT_IVL, 100)
        sock.setsockopt(zmq.RECONNECT_IVL_MAX, 5000)
    try:
        if bind:
            sock.bind(endpoint)
        else:
            sock.connect(endpoint)
    except zmq.ZMQError as exc:
        sock.close(0)
        verb = "bind" if bind else "connect"
        raise TransportError(f"cannot {verb} {endpoint}: {exc}{_hint(exc.errno, bind)}") from exc
    return sock


def make_sub(ctx: zmq.Context, endpoint: str, hwm: int = DEFAULT_PARAMETER_HWM,
             security: Optional["Security"] = None, max_frame_bytes: Optional[int] = None) -> zmq.Socket:
    """A SUB socket subscribed to everything, keeping at most ``hwm`` queued messages
    (``security``: a CURVE client, see :mod:`protocol.auth`; None is plain TCP; ``max_frame_bytes``:
    ``ZMQ_MAXMSGSIZE``, None: no cap)."""
    sock = ctx.socket(zmq.SUB)
    _secure(sock, security)
    sock.setsockopt(zmq.LINGER, 0)
    if max_frame_bytes is not None:
        sock.setsockopt(zmq.MAXMSGSIZE, int(max_frame_bytes))
    sock.setsockopt(zmq.RCVHWM, hwm)
    sock.setsockopt(zmq.SUBSCRIBE, b"")
    sock.setsockopt(zmq.RECONNECT_IVL, 100)
    sock.setsockopt(zmq.RECONNECT_IVL_MAX, 5000)
    sock.connect(endpoint)
    return sock


def drain_latest(sock: zmq.Socket, max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES) -> tuple[Optional[Message], int]:
    """Read everything queued on ``sock`` without blocking and keep only the newest valid message.

    Returns:
        ``(newest message or None, number of malformed messages skipped)``.
    """
    newest: Optional[Message] = None
    bad = 0
    while True:
        try:
            frames = sock.recv_multipart(flags=zmq.NOBLOCK, copy=False)
        except zmq.Again:
            return newest, bad
        try:
            newest = decode(frames, max_bytes=max_bytes)
        except ProtocolError:
            bad += 1


def send_with_timeout(sock: zmq.Socket, msg: Message, timeout_ms: int) -> bool:
    """Send ``msg`` if the socket can take it within ``timeout_ms``; return whether it was sent.

    Used by actors on the PUSH socket: a full high-water mark (slow or absent learner) blocks here
    for at most the timeout so the caller can check its liveness and shutdown flags.
    """
    if sock.poll(timeout_ms, zmq.POLLOUT) & zmq.POLLOUT:
        try:
            send(sock, msg, flags=zmq.NOBLOCK)
            return True
        except zmq.Again:
            return False
    return False


def _hint(errno_: int, bind: bool) -> str:
    """What a failed bind most likely means: a port in use, or an address that is not this host's."""
    if errno_ == errno.EADDRINUSE:
        return " (is another learner using this address?)"
    if bind and errno_ in (errno.ENODEV, errno.EADDRNOTAVAIL, errno.EINVAL):
        return " (a learner binds an address of this host: an interface IP, a host name that resolves to one, or 0.0.0.0)"
    return ""
