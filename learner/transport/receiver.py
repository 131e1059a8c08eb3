"""The trajectory thread: PULL socket -> validated unrolls -> batches of B columns; the one judge of fates.

It decodes every message (a malformed one is counted and dropped, never fatal) and decides each
unroll's fate (see :mod:`learner.transport.accounting`), in this order: an unroll that names another run
than the current one is not this run's (counted apart, with its episodes); one that does not fit the run
is ``rejected``; one whose task is not trained now is ``dropped_task``; one whose policy is more than
``max_policy_lag`` versions behind the learner is ``dropped_lag``; the rest are cut into full batches
onto ``batches``. The learner's main loop takes batches with :meth:`TrajectoryReceiver.take`, which
discards one whose task stopped being trained while it was queued, and reports each trained batch with
:meth:`TrajectoryReceiver.trained`; :meth:`TrajectoryReceiver.end_run` closes a run (what still waits is
``leftover``). Episode statistics of this run's unrolls go onto ``episodes`` as ``(run_id, EpisodeStat)``
whatever the unroll's fate (they describe the actor's episodes, not the training data).
"""
from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Optional

import zmq

from learner.transport.accounting import Accounting
from learner.transport.batching import Batch, ColumnQueue
from learner.transport.security import TRAJECTORY_ROLES, LearnerAuth
from protocol.auth import peer_role
from protocol.codec import decode
from protocol.episodes import EpisodeStat
from protocol.errors import ProtocolError
from protocol.messages import DEFAULT_MAX_MESSAGE_BYTES, Kind
from protocol.sockets import make_socket
from protocol.trajectory import Trajectory, TrajectoryError, TrajectorySpec

log = logging.getLogger(__name__)


@dataclass
class Gate:
    """What the receiver accepts right now; updated by the learner's main thread."""

    run_id: Optional[str] = None
    spec: Optional[TrajectorySpec] = None
    active_tasks: frozenset = frozenset()
    version: int = 0
    max_lag: int = 50
    batch_size: int = 32
    lock: threading.Lock = field(default_factory=threading.Lock)

    def view(self) -> tuple[Optional[str], Optional[TrajectorySpec], frozenset, int, int]:
        """A consistent copy of the fields."""
        with self.lock:
            return self.run_id, self.spec, self.active_tasks, self.version, self.max_lag


class TrajectoryReceiver(threading.Thread):
    """Receives unrolls, decides their fates and assembles batches in the background."""

    def __init__(self, ctx: zmq.Context, endpoint: str, gate: Gate, accounting: Accounting,
                 batches: "queue.Queue[Batch]", episodes: "queue.Queue[tuple[str, EpisodeStat]]", hwm: int = 8,
                 max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES, auth: Optional[LearnerAuth] = None) -> None:
        super().__init__(name="trajectories", daemon=True)
        self.auth = auth  # CURVE: only actor and admin keys' unrolls reach the accounting
        self.sock = make_socket(ctx, zmq.PULL, endpoint, bind=True, hwm=hwm,
                                security=auth.security if auth is not None else None)
        self.gate, self.acc, self.batches, self.episodes = gate, accounting, batches, episodes
        self.max_bytes = max_bytes
        self.columns: Optional[ColumnQueue] = None
        self._run_id: Optional[str] = None  # the run whose columns this thread queues (its view of the gate)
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
                self._sync_run()
                if not self.sock.poll(100, zmq.POLLIN):
                    continue
                frames = self.sock.recv_multipart(copy=False)
                self._handle(frames)
        except Exception:  # pragma: no cover - a bug here must be loud, not silent
            log.exception("trajectory thread crashed")
            raise
        finally:
            self.sock.close(0)

    def _sync_run(self) -> tuple[Optional[str], Optional[TrajectorySpec], frozenset, int, int]:
        """Follow the gate to a new run: the previous run's queued columns are left over."""
        view = self.gate.view()
        if view[0] != self._run_id:
            if self.columns is not None:
                self._leftover(self.columns.drain())
            self._run_id = view[0]
            self.columns = ColumnQueue(self.gate.batch_size) if view[0] else None
        return view

    def _handle(self, frames: list) -> None:
        if self.auth is not None and self.auth.enabled and peer_role(frames[-1]) not in TRAJECTORY_ROLES:
            self.auth.refused_unroll()  # the ZAP handler admits no other role: this is a second lock
            self._warn("dropped an unroll from a key whose role may not send trajectories")
            return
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
        run_id, spec, active, version, max_lag = self._sync_run()
        ours = spec is not None and msg.meta.get("run") == run_id
        # None never is the accounting's run: another run's unroll is counted apart, not per sender
        if not self.acc.received(run_id if ours else None, msg.sender, msg.incarnation, msg.seq, msg.policy_version):
            episodes = msg.meta.get("episodes")
            self.acc.episodes_of_other_run(len(episodes) if isinstance(episodes, list) else 0)
            return
        try:
            traj = Trajectory.from_message(msg, spec)
        except TrajectoryError as exc:
            self.acc.fate(run_id, msg.sender, msg.incarnation, "rejected")
            self._warn(f"rejected an unroll from {msg.sender}#{msg.incarnation}: {exc}")
            return
        for ep in traj.episodes:
            self.episodes.put((run_id, ep))
        if traj.task not in active:
            self.acc.fate(run_id, traj.sender, traj.incarnation, "dropped_task")
        elif version - traj.policy_version > max_lag:
            self.acc.fate(run_id, traj.sender, traj.incarnation, "dropped_lag")
        else:
            self.columns.add(traj)
            while self.columns.ready():
                self._put(self.columns.pop_batch())

    def _put(self, batch: Batch) -> None:
        while True:
            try:
                self.batches.put(batch, timeout=0.1)
                return
            except queue.Full:
                if self._stop_evt.is_set() or self.gate.view()[0] != batch.run_id:
                    self.settle(batch, "leftover")  # the run ended while the learner was busy
                    return

    def _leftover(self, trajs: list[Trajectory]) -> None:
        for t in trajs:
            self.acc.fate(t.run_id, t.sender, t.incarnation, "leftover")

    # -- called from the learner's main thread -----------------------------------------------------
    def settle(self, batch: Batch, fate: str) -> None:
        """Give every unroll whose last columns are in ``batch`` the fate ``fate``."""
        for sender, incarnation in batch.sources:
            self.acc.fate(batch.run_id, sender, incarnation, fate)

    def take(self, timeout_s: float) -> Optional[Batch]:
        """The next batch still wanted by the current run, or None (waits up to ``timeout_s``).

        A batch of another run is left over; one with a column of a task that is no longer trained
        (it changed while the batch was queued) is discarded.
        """
        try:
            batch = self.batches.get(timeout=timeout_s)
        except queue.Empty:
            return None
        run_id, _spec, active, _version, _lag = self.gate.view()
        if batch.run_id != run_id:
            self.settle(batch, "leftover")
            return None
        if not set(batch.tasks) <= active:
            self.settle(batch, "discarded")
            return None
        return batch

    def trained(self, batch: Batch) -> None:
        """Record that ``batch`` was trained on: its unrolls are ``batched``."""
        self.settle(batch, "batched")

    def end_run(self, timeout_s: float = 5.0) -> None:
        """Close the current run: accept nothing more for it, and count what still waits as leftover.

        Waits (up to ``timeout_s``) for the thread to drop its queued columns, then empties ``batches``.
        """
        with self.gate.lock:
            self.gate.run_id, self.gate.spec, self.gate.active_tasks = None, None, frozenset()
        deadline = time.monotonic() + timeout_s
        while self._run_id is not None and self.is_alive() and time.monotonic() < deadline:
            time.sleep(0.01)
        if self._run_id is not None and not self.is_alive():  # the thread is gone: drop its columns here
            self._sync_run()
        while True:
            try:
                self.settle(self.batches.get_nowait(), "leftover")
            except queue.Empty:
                return
