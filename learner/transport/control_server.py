"""The learner's control thread: ROUTER socket, actor registry, requests from the command line.

Actors say HELLO and get WELCOME (their id, incarnation, current task assignment and parameter
version); they send HEARTBEATs (answered, so both sides can count liveness) and a GOODBYE with their
final sent count. Command-line clients send SUBMIT / STATUS / CANCEL, answered through a handler the
learner service provides. With CURVE (``auth``) every message carries its key's role, and a request
the role may not make (an actor key's SUBMIT or CANCEL) is answered with ERROR and counted
(:func:`learner.transport.security.denied`). Anything malformed is answered with ERROR and counted;
nothing here can stop the learner.
"""
from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Optional

import zmq

from protocol.errors import ProtocolError
from protocol.messages import Kind, Message
from learner.transport.security import LearnerAuth, denied
from protocol.sockets import make_socket, recv_routed_with_role, send_routed

log = logging.getLogger(__name__)

RequestHandler = Callable[[Message], Message]
AssignmentFn = Callable[[str], Optional[dict[str, Any]]]


@dataclass
class ActorRecord:
    """What the learner knows of one actor (by name)."""

    name: str
    actor_id: int
    incarnation: int
    identity: bytes
    last_seen: float
    status: dict[str, Any] = field(default_factory=dict)
    gone: bool = False


class ControlServer(threading.Thread):
    """Runs the ROUTER socket in its own thread; other threads talk to it through thread-safe methods."""

    def __init__(self, ctx: zmq.Context, endpoint: str, handler: RequestHandler, assignment_fn: AssignmentFn,
                 version_fn: Callable[[], int], liveness_s: float = 5.0, auth: Optional[LearnerAuth] = None) -> None:
        super().__init__(name="control", daemon=True)
        self.auth = auth  # CURVE: every message carries its key's role, checked in _dispatch
        self.sock = make_socket(ctx, zmq.ROUTER, endpoint, bind=True, linger_ms=200,
                                security=auth.security if auth is not None else None)
        self.sock.setsockopt(zmq.ROUTER_MANDATORY, 0)
        self.handler, self.assignment_fn, self.version_fn = handler, assignment_fn, version_fn
        self.liveness_s = liveness_s
        self.actors: dict[str, ActorRecord] = {}
        self.lock = threading.Lock()
        self.rejected = 0
        self.goodbyes: "queue.Queue[tuple[str, int, dict]]" = queue.Queue()
        self.reports: "queue.Queue[tuple[str, Message]]" = queue.Queue()
        self._out: "queue.Queue[tuple[str, Message]]" = queue.Queue()
        self._stop_evt = threading.Event()
        self._next_id = 0

    # -- thread-safe API ---------------------------------------------------------------------------
    def stop(self) -> None:
        """Finish the thread after flushing queued messages."""
        self._stop_evt.set()

    def send_to(self, name: str, msg: Message) -> None:
        """Queue ``msg`` for the actor called ``name``."""
        self._out.put((name, msg))

    def broadcast(self, msg_fn: Callable[[str], Optional[Message]]) -> None:
        """Queue ``msg_fn(name)`` for every live actor (``None`` skips that actor)."""
        for name in self.alive_names():
            m = msg_fn(name)
            if m is not None:
                self._out.put((name, m))

    def alive_names(self) -> list[str]:
        """Names of actors heard from within the liveness window, in id order."""
        now = time.monotonic()
        with self.lock:
            recs = sorted(self.actors.values(), key=lambda r: r.actor_id)
            return [r.name for r in recs if not r.gone and now - r.last_seen <= self.liveness_s]

    def snapshot(self) -> list[dict[str, Any]]:
        """Actor table for status and metrics."""
        now = time.monotonic()
        with self.lock:
            return [{"name": r.name, "id": r.actor_id, "incarnation": r.incarnation, "alive": (not r.gone and
                     now - r.last_seen <= self.liveness_s), "last_seen_s": round(now - r.last_seen, 1),
                     **{k: v for k, v in r.status.items() if isinstance(v, (int, float, str))}}
                    for r in sorted(self.actors.values(), key=lambda r: r.actor_id)]

    # -- thread ------------------------------------------------------------------------------------
    def run(self) -> None:
        try:
            while not self._stop_evt.is_set():
                self._flush_out()
                if self.sock.poll(50, zmq.POLLIN):
                    self._receive()
            self._flush_out()
        finally:
            self.sock.close(200)

    def _flush_out(self) -> None:
        while True:
            try:
                name, msg = self._out.get_nowait()
            except queue.Empty:
                return
            with self.lock:
                rec = self.actors.get(name)
            if rec is not None:
                send_routed(self.sock, rec.identity, msg)

    def _error(self, identity: bytes, text: str) -> None:
        self.rejected += 1
        send_routed(self.sock, identity, Message(Kind.ERROR, sender="learner", meta={"error": text}))

    def _receive(self) -> None:
        try:
            identity, role, msg = recv_routed_with_role(self.sock)
        except ProtocolError as exc:
            ident = getattr(exc, "identity", None)
            log.warning("control: rejected a malformed message: %s", exc)
            if ident is not None:
                self._error(ident, f"malformed message: {exc}")
            else:
                self.rejected += 1
            return
        try:
            self._dispatch(identity, msg, role)
        except Exception as exc:  # a handler bug must not take the learner down
            log.exception("control: failed to handle %s from %s", msg.kind.name, msg.sender)
            self._error(identity, f"learner failed to handle {msg.kind.name}: {type(exc).__name__}: {exc}")

    def _dispatch(self, identity: bytes, msg: Message, role: Optional[str] = None) -> None:
        refusal = denied(role, msg.kind)
        if refusal is not None:  # an actor key asking for SUBMIT / CANCEL
            log.warning("control: refused %s from %s: %s", msg.kind.name, msg.sender, refusal)
            if self.auth is not None:
                self.auth.denied_request()
            self._error(identity, refusal)
            return
        now = time.monotonic()
        if msg.kind == Kind.HELLO:
            self._hello(identity, msg, now)
        elif msg.kind == Kind.HEARTBEAT:
            with self.lock:
                rec = self.actors.get(msg.sender)
                if rec is not None and rec.identity == identity:
                    rec.last_seen, rec.status = now, dict(msg.meta)
            if rec is None or rec.identity != identity:
                # a learner restart forgot this actor: ask it to say HELLO again
                self._error(identity, "unknown actor: say HELLO")
                return
            send_routed(self.sock, identity, Message(Kind.HEARTBEAT, sender="learner",
                                                     policy_version=self.version_fn()))
        elif msg.kind == Kind.GOODBYE:
            with self.lock:
                rec = self.actors.get(msg.sender)
                if rec is not None:
                    rec.gone = True
                    inc = rec.incarnation
            if rec is not None:
                self.goodbyes.put((msg.sender, inc, dict(msg.meta)))
        elif msg.kind in (Kind.SUBMIT, Kind.STATUS, Kind.CANCEL):
            send_routed(self.sock, identity, self.handler(msg))
        elif msg.kind == Kind.METRICS:  # an actor's report (evaluation episodes); no answer
            with self.lock:
                rec = self.actors.get(msg.sender)
                if rec is not None:
                    rec.last_seen = now
            self.reports.put((msg.sender, msg))
        else:
            self._error(identity, f"the learner does not accept {msg.kind.name} on the control socket")

    def _hello(self, identity: bytes, msg: Message, now: float) -> None:
        role = msg.meta.get("role", "actor")
        if role != "actor":
            send_routed(self.sock, identity, Message(Kind.WELCOME, sender="learner",
                                                     policy_version=self.version_fn()))
            return
        name = msg.sender or f"anon-{identity.hex()}"
        with self.lock:
            rec = self.actors.get(name)
            if rec is None:
                rec = ActorRecord(name, self._next_id, 0, identity, now)
                self._next_id += 1
                self.actors[name] = rec
            elif rec.identity != identity:  # a new process (restart) or a reconnect with a new socket
                rec.incarnation += 1
                rec.identity, rec.gone = identity, False
            rec.last_seen = now
            actor_id, incarnation = rec.actor_id, rec.incarnation
        log.info("actor %s joined (id %d, incarnation %d)", name, actor_id, incarnation)
        send_routed(self.sock, identity, Message(
            Kind.WELCOME, sender="learner", policy_version=self.version_fn(),
            meta={"actor_id": actor_id, "incarnation": incarnation, "assignment": self.assignment_fn(name)}))
