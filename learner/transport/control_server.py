"""The learner's control thread: ROUTER socket, actor registry, requests from the command line.

Actors say HELLO and get WELCOME (their id, incarnation, current task assignment and parameter
version); they send HEARTBEATs (answered, so both sides can count liveness) and a GOODBYE with their
final sent count. Command-line clients send SUBMIT / STATUS / CANCEL, answered through a handler the
learner service provides. With CURVE (``auth``) every message carries its key's role, and a request
the role may not make (an actor key's SUBMIT or CANCEL) is answered with ERROR and counted
(:func:`learner.transport.security.denied`). Anything malformed is answered with ERROR and counted;
nothing here can stop the learner. What a peer can make it hold is bounded: frames over
``protocol.limits.CONTROL_FRAME_BYTES`` drop the connection unread, the registry keeps at most
``max_actors`` records (:mod:`learner.transport.registry`), reports and goodbyes wait in bounded queues,
and rejects are logged at most once a second per kind (:mod:`learner.transport.ratelog`); see :meth:`counts`.

Incarnations. An actor's HELLO carries its process ``token`` (:class:`protocol.control.ControlClient`
makes one per process). A HELLO under a known name with the same token is the same process
reconnecting (its learner was unreachable for longer than the liveness window, e.g. SIGSTOPped): it
keeps its id and incarnation and is no restart. Any other HELLO under a known name is a new process:
the next incarnation, and the previous one has ended (``on_incarnation_end``, which the learner points
at :meth:`learner.transport.accounting.Accounting.end_incarnation`); so has one that says GOODBYE. The
WELCOME carries ``learner``, this server's own token, so an actor can tell a restarted learner apart.
"""
from __future__ import annotations

import logging
import queue
import threading
import time
import uuid
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Optional

import zmq

from protocol.errors import ProtocolError
from protocol.messages import Kind, Message
from learner.transport.ratelog import RateLimitedLog
from learner.transport.registry import DEFAULT_MAX_ACTORS, oldest_evictable, prune
from learner.transport.security import LearnerAuth, denied
from protocol.limits import CONTROL_FRAME_BYTES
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
    heard: bool = False  # sent a HEARTBEAT or a report since its HELLO (see learner.transport.registry)
    token: str = ""  # the process's token from its HELLO ("": none sent, every HELLO is a new process)


CONTROL_HWM = 100
"""Messages libzmq queues per control peer and direction: with the frame cap this bounds what one peer's
flood can hold in the learner's memory (the default, 1,000, let a fast fuzzer park ~26 KB each)."""


def small_scalars(meta: Mapping[str, Any], limit: int = 16) -> dict[str, Any]:
    """What the registry keeps of a heartbeat's status: at most ``limit`` short scalar fields."""
    out: dict[str, Any] = {}
    for k, v in meta.items():
        if len(out) >= limit:
            break
        if isinstance(k, str) and len(k) <= 64 and (isinstance(v, (int, float, bool)) or
                                                   (isinstance(v, str) and len(v) <= 256)):
            out[k] = v
    return out


def goodbye_meta(meta: Mapping[str, Any], limit: int = 64) -> dict[str, Any]:
    """What a GOODBYE keeps until the run ends: its ``sent_by_run`` counts only (at most ``limit`` runs)."""
    by_run = meta.get("sent_by_run")
    if not isinstance(by_run, dict):
        return {}
    return {"sent_by_run": {k: v for k, v in list(by_run.items())[:limit]
                            if isinstance(k, str) and len(k) <= 64 and isinstance(v, int)}}


class ControlServer(threading.Thread):
    """Runs the ROUTER socket in its own thread; other threads talk to it through thread-safe methods."""

    def __init__(self, ctx: zmq.Context, endpoint: str, handler: RequestHandler, assignment_fn: AssignmentFn,
                 version_fn: Callable[[], int], liveness_s: float = 5.0, auth: Optional[LearnerAuth] = None,
                 max_actors: int = DEFAULT_MAX_ACTORS, max_queued: int = 1024) -> None:
        super().__init__(name="control", daemon=True)
        self.auth = auth  # CURVE: every message carries its key's role, checked in _dispatch
        self.sock = make_socket(ctx, zmq.ROUTER, endpoint, bind=True, linger_ms=200,
                                security=auth.security if auth is not None else None,
                                max_frame_bytes=CONTROL_FRAME_BYTES, hwm=CONTROL_HWM)
        self.sock.setsockopt(zmq.ROUTER_MANDATORY, 0)
        self.handler, self.assignment_fn, self.version_fn = handler, assignment_fn, version_fn
        self.liveness_s = liveness_s
        self.actors: dict[str, ActorRecord] = {}
        self.lock = threading.Lock()
        self.rejected = 0
        # bounded (max_actors records; max_queued goodbyes and reports waiting for the main thread): see counts()
        self.max_actors = max_actors
        self.evicted = self.refused_full = self.reports_dropped = 0
        self.rejects = RateLimitedLog(log)  # at most one line per kind of reject per second
        self.joins = RateLimitedLog(log, level=logging.INFO, verb="accepted")
        self._last_sweep = float("-inf")
        self.goodbyes: "queue.Queue[tuple[str, int, dict]]" = queue.Queue(maxsize=max_queued)
        self.reports: "queue.Queue[tuple[str, Message]]" = queue.Queue(maxsize=max_queued)
        self._out: "queue.Queue[tuple[str, Message]]" = queue.Queue()
        self._stop_evt = threading.Event()
        self._next_id = 0
        self.token = uuid.uuid4().hex[:12]  # this learner process (WELCOME's "learner")
        self.on_incarnation_end: Callable[[str, int], None] = lambda name, incarnation: None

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

    def counts(self) -> dict[str, int]:
        """The registry's size and what its bounds cost (for metrics and status)."""
        with self.lock:
            size = len(self.actors)
        return {"registry_size": size, "registry_evicted": self.evicted, "registry_full": self.refused_full,
                "reports_dropped": self.reports_dropped}

    def prune(self) -> int:
        """Forget actors that said GOODBYE or were not heard from within the liveness window (at a run's
        start: a flood of forged HELLOs before it leaves nothing behind). Returns how many went."""
        with self.lock:
            return len(prune(self.actors, time.monotonic(), self.liveness_s))

    # -- thread ------------------------------------------------------------------------------------
    def run(self) -> None:
        try:
            while not self._stop_evt.is_set():
                self.rejects.flush()
                self.joins.flush()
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

    def _error(self, identity: bytes, text: str, kind: str = "refused control messages") -> None:
        self.rejected += 1
        self.rejects.reject(kind, text)
        send_routed(self.sock, identity, Message(Kind.ERROR, sender="learner", meta={"error": text}))

    def _receive(self) -> None:
        try:
            identity, role, msg = recv_routed_with_role(self.sock)
        except ProtocolError as exc:
            ident = getattr(exc, "identity", None)
            if ident is not None:
                self._error(ident, f"malformed message: {exc}", "malformed control messages")
            else:
                self.rejected += 1
                self.rejects.reject("malformed control messages", str(exc))
            return
        try:
            self._dispatch(identity, msg, role)
        except Exception as exc:  # a handler bug must not take the learner down
            log.exception("control: failed to handle %s from %s", msg.kind.name, msg.sender)
            self._error(identity, f"learner failed to handle {msg.kind.name}: {type(exc).__name__}: {exc}")

    def _dispatch(self, identity: bytes, msg: Message, role: Optional[str] = None) -> None:
        refusal = denied(role, msg.kind)
        if refusal is not None:  # an actor key asking for SUBMIT / CANCEL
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
                    rec.last_seen, rec.status, rec.heard = now, small_scalars(msg.meta), True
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
                try:
                    self.goodbyes.put_nowait((msg.sender, inc, goodbye_meta(msg.meta)))
                except queue.Full:
                    self._error(identity, "too many goodbyes waiting", "goodbyes the learner had no room for")
                self.on_incarnation_end(msg.sender, inc)
        elif msg.kind in (Kind.SUBMIT, Kind.STATUS, Kind.CANCEL):
            send_routed(self.sock, identity, self.handler(msg))
        elif msg.kind == Kind.METRICS:  # an actor's report (evaluation episodes); no answer
            with self.lock:
                rec = self.actors.get(msg.sender)
                if rec is not None and rec.identity == identity:
                    rec.last_seen, rec.heard = now, True
            try:
                self.reports.put_nowait((msg.sender, msg))
            except queue.Full:  # the main thread is behind: drop, count, and tell the sender
                self.reports_dropped += 1
                self._error(identity, "too many reports waiting: dropped", "reports the learner had no room for")
        else:
            self._error(identity, f"the learner does not accept {msg.kind.name} on the control socket")

    def _make_room(self, now: float) -> bool:
        """Whether a new record fits, evicting one if need be (see :mod:`learner.transport.registry`);
        the caller holds the lock."""
        if len(self.actors) < self.max_actors:
            return True
        if now - self._last_sweep > 1.0:  # drop every gone or dead record in one pass, now and then
            self._last_sweep = now
            self.evicted += len(prune(self.actors, now, self.liveness_s))
            if len(self.actors) < self.max_actors:
                return True
        name = oldest_evictable(self.actors, now, self.liveness_s)
        if name is None:
            return False
        del self.actors[name]
        self.evicted += 1
        return True

    def _hello(self, identity: bytes, msg: Message, now: float) -> None:
        role = msg.meta.get("role", "actor")
        if role != "actor":
            send_routed(self.sock, identity, Message(Kind.WELCOME, sender="learner",
                                                     policy_version=self.version_fn()))
            return
        name = msg.sender or f"anon-{identity.hex()}"
        token = msg.meta.get("token")
        token = token if isinstance(token, str) else ""
        ended, how = None, "joined"
        with self.lock:
            full = name not in self.actors and not self._make_room(now)
        if full:  # only this thread adds records: the room made stays
            self.refused_full += 1
            self._error(identity, f"the learner's actor registry is full ({self.max_actors} live actors)",
                        "HELLOs: the actor registry is full")
            return
        with self.lock:
            rec = self.actors.get(name)
            if rec is None:
                rec = ActorRecord(name, self._next_id, 0, identity, now, token=token)
                self._next_id += 1
                self.actors[name] = rec
            elif token and token == rec.token:  # the same process on a new socket: a reconnect, not a restart
                how = "reconnected" if rec.identity != identity else how
                rec.identity, rec.gone = identity, False
            elif rec.identity != identity or token != rec.token:  # a new process: the next incarnation
                ended = rec.incarnation
                rec.incarnation += 1
                rec.identity, rec.gone, rec.token = identity, False, token
            rec.last_seen = now
            actor_id, incarnation, crowded = rec.actor_id, rec.incarnation, len(self.actors) > 64
        if ended is not None:
            self.on_incarnation_end(name, ended)
        if crowded:  # a crowd (or a flood) of HELLOs: at most one line a second
            self.joins.reject("HELLOs", f"actor {name} {how} (id {actor_id}, incarnation {incarnation})")
        else:
            log.info("actor %s %s (id %d, incarnation %d)", name, how, actor_id, incarnation)
        send_routed(self.sock, identity, Message(
            Kind.WELCOME, sender="learner", policy_version=self.version_fn(),
            meta={"actor_id": actor_id, "incarnation": incarnation, "assignment": self.assignment_fn(name),
                  "learner": self.token}))
