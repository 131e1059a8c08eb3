"""The trajectory thread: PULL socket -> validated unrolls -> batches of B columns.

It decodes every message (a malformed one is counted and dropped, never fatal), checks it against
the current run (:class:`Gate`), drops unrolls whose policy is more than ``max_policy_lag`` versions
behind the learner or whose task is no longer trained, and cuts full batches onto ``batches``. The
learner's main loop only ever sees ready batches, so socket work overlaps the gradient step.
"""
from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Optional

import zmq

from learner.transport.accounting import Accounting
from learner.transport.batching import Batch, ColumnQueue, UnrollError, UnrollSpec, check_unroll
from protocol.codec import decode
from protocol.errors import ProtocolError
from protocol.messages import DEFAULT_MAX_MESSAGE_BYTES, Kind
from protocol.sockets import make_socket

log = logging.getLogger(__name__)


@dataclass
class Gate:
    """What the receiver accepts right now; updated by the learner's main thread."""

    run_id: Optional[str] = None
    spec: Optional[UnrollSpec] = None
    active_tasks: frozenset = frozenset()
    version: int = 0
    max_lag: int = 50
    batch_size: int = 32
    lock: threading.Lock = field(default_factory=threading.Lock)

    def view(self) -> tuple[Optional[str], Optional[UnrollSpec], frozenset, int, int]:
        """A consistent copy of the fields."""
        with self.lock:
            return self.run_id, self.spec, self.active_tasks, self.version, self.max_lag


class TrajectoryReceiver(threading.Thread):
    """Receives unrolls and assembles batches in the background."""

    def __init__(self, ctx: zmq.Context, endpoint: str, gate: Gate, accounting: Accounting,
                 batches: "queue.Queue[Batch]", episodes: "queue.Queue[dict[str, Any]]", hwm: int = 8,
                 max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES) -> None:
        super().__init__(name="trajectories", daemon=True)
        self.sock = make_socket(ctx, zmq.PULL, endpoint, bind=True, hwm=hwm)
        self.gate, self.acc, self.batches, self.episodes = gate, accounting, batches, episodes
        self.max_bytes = max_bytes
        self.columns: Optional[ColumnQueue] = None
        self._run_id: Optional[str] = None
        self._stop_evt = threading.Event()
        self._last_warn = 0.0

    def stop(self) -> None:
        """Ask the thread to finish; it closes its socket."""
        self._stop_evt.set()

    def _warn(self, text: str) -> None:
        now = time.monotonic()
        if now - self._last_warn > 5.0:
            self._last_warn = now
            log.warning(text)

    def run(self) -> None:
        try:
            while not self._stop_evt.is_set():
                if not self.sock.poll(100, zmq.POLLIN):
                    continue
                frames = self.sock.recv_multipart(copy=False)
                self._handle(frames)
        except Exception:  # pragma: no cover - a bug here must be loud, not silent
            log.exception("trajectory thread crashed")
            raise
        finally:
            self.sock.close(0)

    def _handle(self, frames: list) -> None:
        try:
            msg = decode(frames, max_bytes=self.max_bytes)
        except ProtocolError as exc:
            self.acc.malformed_message()
            self._warn(f"rejected a malformed message on the trajectory socket: {exc}")
            return
        if msg.kind != Kind.TRAJECTORY:
            self.acc.malformed_message()
            self._warn(f"rejected a {msg.kind.name} message on the trajectory socket")
            return
        self.acc.received(msg.sender, msg.incarnation, msg.seq, msg.policy_version)
        for ep in msg.meta.get("episodes", ()) if isinstance(msg.meta.get("episodes"), list) else ():
            if isinstance(ep, dict):
                self.episodes.put(ep)
        run_id, spec, active, version, max_lag = self.gate.view()
        if run_id != self._run_id:  # a new run: forget the previous run's partial columns
            if self.columns is not None:
                self._leftover()
            self._run_id = run_id
            self.columns = ColumnQueue(self.gate.batch_size) if run_id else None
        if spec is None or msg.meta.get("run") != run_id:
            self.acc.fate(msg.sender, msg.incarnation, "dropped_task")
            return
        try:
            num_cols = check_unroll(msg, spec)
        except UnrollError as exc:
            self.acc.fate(msg.sender, msg.incarnation, "rejected")
            self._warn(f"rejected an unroll from {msg.sender}#{msg.incarnation}: {exc}")
            return
        if msg.meta.get("task") not in active:
            self.acc.fate(msg.sender, msg.incarnation, "dropped_task")
            return
        if version - msg.policy_version > max_lag:
            self.acc.fate(msg.sender, msg.incarnation, "dropped_lag")
            return
        self.columns.add(msg, num_cols)
        while self.columns.ready():
            batch, used = self.columns.pop_batch()
            for m in used:
                self.acc.fate(m.sender, m.incarnation, "batched")
            while not self._stop_evt.is_set():
                try:
                    self.batches.put(batch, timeout=0.1)
                    break
                except queue.Full:
                    continue

    def _leftover(self) -> None:
        for m in self.columns.drain_messages():
            self.acc.fate(m.sender, m.incarnation, "leftover")

    def finish(self) -> None:
        """Count the unrolls still waiting for a batch as leftover (call after the thread stopped)."""
        if self.columns is not None:
            self._leftover()
