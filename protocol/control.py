"""The control channel: ROUTER (learner) / DEALER (actors, CLIs).

The client side is :class:`ControlClient`, a background thread that owns the DEALER socket: it says
HELLO, waits for WELCOME, sends a HEARTBEAT every ``heartbeat_s`` and counts down a liveness counter
that any message from the learner resets (the Paranoid Pirate pattern). When the counter reaches
zero the learner is presumed gone: the client closes the socket, backs off (doubling, capped) and
says HELLO again on a fresh socket, with the same process ``token`` as before: to the learner that is
a reconnect of the same incarnation, not a restart. Messages for the owner (WELCOME, TASK_ASSIGNMENT, SHUTDOWN, ...)
are put on ``events``.

:func:`request` is the one-shot form for command-line clients (submit, status, cancel).
"""
from __future__ import annotations

import logging
import queue
import threading
import time
import uuid
from typing import TYPE_CHECKING, Any, Callable, Optional

import zmq

from protocol.errors import ProtocolError, TransportError
from protocol.messages import Kind, Message
from protocol.sockets import make_socket, recv, send, send_with_timeout

if TYPE_CHECKING:
    from protocol.auth import Security

log = logging.getLogger(__name__)


class ControlClient:
    """Handshake, heartbeats and reconnection for one actor (runs in its own thread).

    Args:
        endpoint: the learner's control endpoint.
        role: ``"actor"`` or ``"cli"``.
        name: a stable name for this client (the learner keeps ids per name and counts incarnations).
        hello_meta: extra fields for HELLO.
        status_fn: called before each heartbeat; its mapping rides in the heartbeat's meta.
        heartbeat_s: heartbeat interval.
        liveness: heartbeats without an answer before the learner is presumed gone.
        backoff_s: ``(initial, maximum)`` reconnect delay.
        security: CURVE client keys (``Security.client(keys)``, see :mod:`protocol.auth`); None is plain TCP.
    """

    def __init__(self, ctx: zmq.Context, endpoint: str, role: str, name: str,
                 hello_meta: Optional[dict[str, Any]] = None,
                 status_fn: Optional[Callable[[], dict[str, Any]]] = None,
                 heartbeat_s: float = 1.0, liveness: int = 5, backoff_s: tuple[float, float] = (0.5, 8.0),
                 security: Optional["Security"] = None) -> None:
        self._ctx = ctx
        self._security = security
        self.endpoint = endpoint
        self.role = role
        self.name = name
        # token: this process (client object); a reconnect says HELLO with it again, so the learner knows the
        # same process came back (same incarnation), where a new process gets the next incarnation
        self.token = uuid.uuid4().hex[:16]
        self._hello_meta = {"token": self.token, **(hello_meta or {})}
        self._status_fn = status_fn
        self.heartbeat_s = heartbeat_s
        self.liveness_max = liveness
        self.backoff_s = backoff_s
        self.events: "queue.Queue[Message]" = queue.Queue()
        self.connected = threading.Event()
        self.reconnects = 0
        self.bad_messages = 0
        self._outbox: "queue.Queue[Message]" = queue.Queue()
        self._pending: Optional[Message] = None  # posted, not yet sent
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"control-{name}", daemon=True)
        self._seq = 0

    # -- owner API -----------------------------------------------------------------------------
    def start(self) -> None:
        """Start the background thread (connects and says HELLO)."""
        self._thread.start()

    def post(self, msg: Message) -> None:
        """Queue ``msg`` for sending to the learner from the control thread."""
        self._outbox.put(msg)

    def stop(self, goodbye: Optional[dict[str, Any]] = None, timeout_s: float = 2.0) -> None:
        """Say GOODBYE (with ``goodbye`` as meta) if connected, then stop the thread."""
        if goodbye is not None:
            self.post(Message(Kind.GOODBYE, sender=self.name, meta=goodbye))
        self._stop.set()
        self._thread.join(timeout_s)

    # -- thread --------------------------------------------------------------------------------
    def _message(self, kind: Kind, meta: Optional[dict[str, Any]] = None) -> Message:
        self._seq += 1
        return Message(kind, sender=self.name, seq=self._seq, meta=meta or {})

    def _run(self) -> None:
        delay = self.backoff_s[0]
        while not self._stop.is_set():
            sock = make_socket(self._ctx, zmq.DEALER, self.endpoint, bind=False, linger_ms=500,
                               security=self._security)
            try:
                got_welcome = self._session(sock)
            finally:
                sock.close(linger=500 if self._stop.is_set() else 0)
            self.connected.clear()
            if self._stop.is_set():
                return
            self.reconnects += 1
            if got_welcome:
                delay = self.backoff_s[0]
            log.warning("learner at %s not answering; reconnecting in %.1fs", self.endpoint, delay)
            self._stop.wait(delay)
            delay = min(delay * 2, self.backoff_s[1])

    def _session(self, sock: zmq.Socket) -> bool:
        """One connection: HELLO, then heartbeats until liveness runs out or stop. Returns whether
        a WELCOME arrived.

        Every send is bounded (a DEALER whose handshake was refused, e.g. by a CURVE learner that
        does not know these keys, blocks in a plain send): a send that cannot leave counts as a missed
        heartbeat, and a posted message that could not leave waits for the next connection."""
        send_ms = max(1, int(self.heartbeat_s * 1000))
        liveness = self.liveness_max
        welcomed = False
        if not send_with_timeout(sock, self._hello(), send_ms):
            return False
        next_beat = time.monotonic() + self.heartbeat_s
        while not self._stop.is_set() or self._pending is not None or not self._outbox.empty():
            # stopping: one bounded try; a message the learner cannot take then is given up on
            self._flush_outbox(sock, send_ms if self._stop.is_set() else 0)
            if self._stop.is_set():
                break
            timeout = max(0.0, next_beat - time.monotonic())
            if sock.poll(int(min(timeout, 0.1) * 1000), zmq.POLLIN):
                try:
                    msg = recv(sock)
                except ProtocolError as exc:
                    self.bad_messages += 1
                    log.warning("control: dropped a malformed message from the learner: %s", exc)
                    continue
                liveness = self.liveness_max
                if msg.kind == Kind.WELCOME:
                    welcomed = True
                    self.connected.set()
                if msg.kind != Kind.HEARTBEAT:
                    self.events.put(msg)
                continue
            if time.monotonic() >= next_beat:
                liveness -= 1
                if liveness <= 0:
                    return welcomed
                if not welcomed:
                    # the HELLO may have gone to a learner that is not up yet: say it again
                    beat = self._hello()
                else:
                    beat = self._message(Kind.HEARTBEAT, self._status_fn() if self._status_fn else {})
                send_with_timeout(sock, beat, 0)  # one that cannot leave is a missed beat
                next_beat = time.monotonic() + self.heartbeat_s
        return welcomed

    def _hello(self) -> Message:
        return self._message(Kind.HELLO, {"role": self.role, "name": self.name, **self._hello_meta})

    def _flush_outbox(self, sock: zmq.Socket, timeout_ms: int) -> None:
        """Send posted messages in order; one that cannot leave within ``timeout_ms`` stays pending
        (sent first on this or the next connection)."""
        while self._pending is not None or not self._outbox.empty():
            if self._pending is None:
                self._pending = self._outbox.get_nowait()
            if not send_with_timeout(sock, self._pending, timeout_ms):
                return
            self._pending = None


def request(endpoint: str, msg: Message, timeout_s: float = 10.0, ctx: Optional[zmq.Context] = None,
            security: Optional["Security"] = None) -> Message:
    """Send one request on a fresh DEALER socket and wait for the answer (``security``: CURVE
    client keys, see :mod:`protocol.auth`; None is plain TCP).

    Raises:
        TransportError: if no answer arrives within ``timeout_s`` (the learner is not running at
            ``endpoint``, or is not reachable from here).
        ProtocolError: if the answer is malformed.
    """
    own = ctx is None
    ctx = ctx or zmq.Context()
    sock = None
    try:
        sock = make_socket(ctx, zmq.DEALER, endpoint, bind=False, security=security)
        if not msg.sender:
            msg.sender = f"cli-{uuid.uuid4().hex[:8]}"
        deadline = time.monotonic() + timeout_s
        # a DEALER blocks in send while it has no usable connection (a refused CURVE handshake
        # tears it down): bound the send by the same timeout instead of hanging
        sent = send_with_timeout(sock, msg, int(timeout_s * 1000))
        left_ms = max(0, int((deadline - time.monotonic()) * 1000))
        if not sent or not sock.poll(left_ms, zmq.POLLIN):
            keys = ("; are these the learner's keys? it refuses unknown ones" if security is not None
                    else "; does it require CURVE keys?")
            raise TransportError(f"no answer from a learner at {endpoint} within {timeout_s:g}s "
                                 f"(is `dpnet learner` running there, and is the address right{keys})")
        return recv(sock)
    finally:
        if sock is not None:
            sock.close(0)
        if own:
            ctx.destroy(linger=0)
