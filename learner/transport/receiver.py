"""The trajectory thread: PULL socket -> validated unrolls -> batches of B columns; the one judge of fates.

It decodes every message (a malformed one is counted and dropped, never fatal) and decides each
unroll's fate (see :mod:`learner.transport.accounting`), in this order: an unroll that names another run
than the current one is not this run's (counted apart, with its episodes); one that does not fit the run
is ``rejected``; one whose task is not trained now is ``dropped_task``; one whose policy is more than
``max_policy_lag`` versions behind the learner is ``dropped_lag``; the rest are cut into full batches
onto ``batches``. The learner's main loop takes batches with :meth:`TrajectoryReceiver.take`, which
discards one whose task stopped being trained while it was queued and drops (``dropped_lag``) one that
fell more than ``max_policy_lag`` versions behind while it was queued, and reports each trained batch with
:meth:`TrajectoryReceiver.trained`; :meth:`TrajectoryReceiver.end_run` closes a run (what still waits is
``leftover``). :meth:`TrajectoryReceiver.standing` names the senders whose unrolls wait untrained (the
learner tells on-policy actors which of them it needs: :mod:`learner.run.on_policy`). Episode
statistics of this run's unrolls go onto ``episodes`` as ``(run_id, EpisodeStat)`` whatever the
unroll's fate (they describe the actor's episodes, not the training data). The thread charges its
CPU time to the ledger's ``receive`` (reading, decoding, validating) and ``batching`` (fates, columns,
batches) components (:mod:`protocol.cputime`).
"""
from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Optional

import zmq

from learner.transport.accounting import Accounting
from learner.transport.batching import Batch, ColumnQueue
from learner.transport.ratelog import RateLimitedLog
from learner.transport.security import TRAJECTORY_ROLES, LearnerAuth
from protocol.auth import peer_role
from protocol.codec import decode
from protocol.cputime import LEARNER_COMPONENTS, CpuLedger, clock
from protocol.episodes import EpisodeStat
from protocol.errors import ProtocolError, TransportError
from protocol.messages import DEFAULT_MAX_MESSAGE_BYTES, Kind
from protocol.limits import IDLE_FRAME_BYTES, bind_retrying
from protocol.sockets import make_socket
from protocol.trajectory import Trajectory, TrajectoryError, TrajectorySpec

log = logging.getLogger(__name__)
#: Seconds without a run before the trajectory socket's frame cap returns to IDLE_FRAME_BYTES (the next
#: run of a queue usually starts at once, and often with the same cap: no re-bind, no reconnects).
IDLE_AFTER_S = 5.0


@dataclass
class Gate:
    """What the receiver accepts right now; updated by the learner's main thread."""

    run_id: Optional[str] = None
    spec: Optional[TrajectorySpec] = None
    active_tasks: frozenset = frozenset()
    version: int = 0
    max_lag: int = 50
    batch_size: int = 32
    max_frame_bytes: int = IDLE_FRAME_BYTES  # the run's trajectory frame cap (protocol.limits.trajectory_frame_cap)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def view(self) -> tuple[Optional[str], Optional[TrajectorySpec], frozenset, int, int]:
        """A consistent copy of the fields."""
        with self.lock:
            return self.run_id, self.spec, self.active_tasks, self.version, self.max_lag


class TrajectoryReceiver(threading.Thread):
    """Receives unrolls, decides their fates and assembles batches in the background."""

    def __init__(self, ctx: zmq.Context, endpoint: str, gate: Gate, accounting: Accounting,
                 batches: "queue.Queue[Batch]", episodes: "queue.Queue[tuple[str, EpisodeStat]]", hwm: int = 8,
                 max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES, auth: Optional[LearnerAuth] = None,
                 cpu: Optional[CpuLedger] = None) -> None:
        super().__init__(name="trajectories", daemon=True)
        self.cpu = cpu if cpu is not None else CpuLedger(LEARNER_COMPONENTS)
        self.auth = auth  # CURVE: only actor and admin keys' unrolls reach the accounting
        sec = auth.security if auth is not None else None
        self._make = lambda cap: make_socket(ctx, zmq.PULL, endpoint, bind=True, hwm=hwm,  # noqa: E731
                                             security=sec, max_frame_bytes=cap)
        self.sock = self._make(gate.max_frame_bytes)
        self.frame_cap = gate.max_frame_bytes  # applied to every connection now (changed by re-making the socket)
        self.rejects = RateLimitedLog(log)
        self._idle_since = time.monotonic()
        self.gate, self.acc, self.batches, self.episodes = gate, accounting, batches, episodes
        self.max_bytes = max_bytes
        self.columns: Optional[ColumnQueue] = None
        self._run_id: Optional[str] = None  # the run whose columns this thread queues (its view of the gate)
        self._held: Counter = Counter()  # (run, sender) -> unrolls with columns not yet trained or settled
        self._last_seq: dict[str, int] = {}  # sender -> sequence number of its newest unroll of this run
        self._held_lock = threading.Lock()
        self._stop_evt = threading.Event()

    def stop(self) -> None:
        """Ask the thread to finish; it closes its socket."""
        self._stop_evt.set()

    def _warn(self, text: str, kind: str = "messages on the trajectory socket") -> None:
        """Log a rejected message: at most one line per kind per second, with a count (RateLimitedLog)."""
        self.rejects.reject(kind, text)

    def wait_synced(self, run_id: Optional[str], timeout_s: float = 5.0) -> bool:
        """Wait until the thread follows the gate's run ``run_id`` (its frame cap is applied then)."""
        deadline = time.monotonic() + timeout_s
        while self._run_id != run_id and self.is_alive() and time.monotonic() < deadline:
            time.sleep(0.005)
        return self._run_id == run_id

    def run(self) -> None:
        try:
            while not self._stop_evt.is_set():
                self._sync_run()
                self.rejects.flush()
                if self._run_id is None and time.monotonic() - self._idle_since > IDLE_AFTER_S:
                    self._apply_cap(IDLE_FRAME_BYTES)  # no run for a while: the modest cap
                if not self.sock.poll(100, zmq.POLLIN):
                    continue
                c, batching = clock(), self.cpu.seconds["batching"]
                frames = self.sock.recv_multipart(copy=False)
                self._handle(frames)
                self.cpu.add("receive", clock() - c - (self.cpu.seconds["batching"] - batching))
        except Exception:  # pragma: no cover - a bug here must be loud, not silent
            log.exception("trajectory thread crashed")
            raise
        finally:
            self.sock.close(0)

    def _sync_run(self) -> tuple[Optional[str], Optional[TrajectorySpec], frozenset, int, int]:
        """Follow the gate to a new run: the previous run's queued columns are left over."""
        view = self.gate.view()
        if view[0] != self._run_id:
            if view[0] is not None:  # before the run's first unroll can arrive (the service waits for it)
                self._apply_cap(self.gate.max_frame_bytes)
            self._idle_since = time.monotonic()
            if self.columns is not None:
                self._leftover(self.columns.drain())
            self._run_id = view[0]
            with self._held_lock:
                self._last_seq = {}
            self.columns = ColumnQueue(self.gate.batch_size) if view[0] else None
        return view

    def _apply_cap(self, cap: int) -> None:
        """Close and re-make the socket with frame cap ``cap`` when it changed (what it had queued is
        dropped: the run changed; the peers reconnect, with the new cap; see protocol.limits)."""
        if cap == self.frame_cap:
            return
        self.sock.close(0)
        try:
            self.sock = bind_retrying(lambda: self._make(cap))
        except TransportError as exc:  # the port was taken meanwhile: the old cap is bound again
            log.error("could not re-bind the trajectory socket with a frame cap of %d bytes: %s", cap, exc)
            self.sock = bind_retrying(lambda: self._make(self.frame_cap), timeout_s=30.0)
            self._idle_since = time.monotonic()  # the idle cap is tried again after IDLE_AFTER_S
            return
        self.frame_cap = cap
        log.debug("trajectory socket: frames over %d bytes are refused", cap)

    def _handle(self, frames: list) -> None:
        if self.auth is not None and self.auth.enabled and peer_role(frames[-1]) not in TRAJECTORY_ROLES:
            self.auth.refused_unroll()  # the ZAP handler admits no other role: this is a second lock
            self._warn("dropped an unroll from a key whose role may not send trajectories")
            return
        try:
            msg = decode(frames, max_bytes=self.max_bytes)
        except ProtocolError as exc:
            self.acc.malformed_message()
            self._warn(str(exc), "malformed messages on the trajectory socket")
            return
        if msg.kind != Kind.TRAJECTORY:
            self.acc.malformed_message()
            self._warn(f"a {msg.kind.name} message", "malformed messages on the trajectory socket")
            return
        run_id, spec, active, version, max_lag = self._sync_run()
        ours = spec is not None and msg.meta.get("run") == run_id
        # None never is the accounting's run: another run's unroll is counted apart, not per sender
        if not self.acc.received(run_id if ours else None, msg.sender, msg.incarnation, msg.seq, msg.policy_version):
            episodes = msg.meta.get("episodes")
            self.acc.episodes_of_other_run(len(episodes) if isinstance(episodes, list) else 0)
            return
        with self._held_lock:
            self._last_seq[msg.sender] = msg.seq
        try:
            traj = Trajectory.from_message(msg, spec)
        except TrajectoryError as exc:
            self.acc.fate(run_id, msg.sender, msg.incarnation, "rejected")
            self._warn(f"from {msg.sender}#{msg.incarnation}: {exc}", "unrolls that do not fit the run")
            return
        c = clock()
        for ep in traj.episodes:
            try:
                self.episodes.put_nowait((run_id, ep))
            except queue.Full:  # the learner is behind: the statistics are bounded, not the unroll's fate
                self.acc.episode_overflow()
        if traj.task not in active:
            self.acc.fate(run_id, traj.sender, traj.incarnation, "dropped_task")
        elif version - traj.policy_version > max_lag:
            self.acc.fate(run_id, traj.sender, traj.incarnation, "dropped_lag")
        else:
            with self._held_lock:
                self._held[(run_id, traj.sender)] += 1
            self.columns.add(traj)
            while self.columns.ready():
                self._put(self.columns.pop_batch())
        self.cpu.lap("batching", c)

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
            self._release(t.run_id, t.sender)
            self.acc.fate(t.run_id, t.sender, t.incarnation, "leftover")

    def _release(self, run_id: str, sender: str) -> None:
        with self._held_lock:
            key = (run_id, sender)
            self._held[key] -= 1
            if self._held[key] <= 0:
                del self._held[key]

    def standing(self, run_id: Optional[str]) -> tuple[frozenset, dict[str, int]]:
        """What the learner has of each sender's unrolls of run ``run_id``: the names of the senders with an
        unroll waiting untrained (columns queued for the next batch, or in a batch the learner has not
        taken yet, until its fate is settled), and each sender's newest sequence number received."""
        held, seqs = self.standing_counts(run_id)
        return frozenset(held), seqs

    def standing_counts(self, run_id: Optional[str]) -> tuple[dict[str, int], dict[str, int]]:
        """:meth:`standing` with each sender's number of unrolls held untrained (senders with none left out),
        read under one lock."""
        with self._held_lock:
            held = {sender: n for (run, sender), n in self._held.items() if run == run_id and n > 0}
            return held, (dict(self._last_seq) if run_id == self._run_id else {})

    # -- called from the learner's main thread -----------------------------------------------------
    def settle(self, batch: Batch, fate: str) -> None:
        """Give every unroll whose last columns are in ``batch`` the fate ``fate``."""
        for sender, incarnation in batch.sources:
            self._release(batch.run_id, sender)
            self.acc.fate(batch.run_id, sender, incarnation, fate)

    def take(self, timeout_s: float) -> Optional[Batch]:
        """The next batch still wanted by the current run, or None (waits up to ``timeout_s``).

        A batch of another run is left over; one with a column of a task that is no longer trained
        (it changed while the batch was queued) is discarded; one with a column more than ``max_lag``
        versions behind the learner now is dropped for lag. Without that last check a backlog, once
        queued (the learner slowed down while actors ran on), would stay: on-policy actors
        (``wait_for_new_params``) send one unroll per new version, as many as the learner takes, so every
        later batch would be trained that many versions late.
        """
        try:
            batch = self.batches.get(timeout=timeout_s)
        except queue.Empty:
            return None
        run_id, _spec, active, version, max_lag = self.gate.view()
        if batch.run_id != run_id:
            self.settle(batch, "leftover")
            return None
        if not set(batch.tasks) <= active:
            self.settle(batch, "discarded")
            return None
        if batch.versions.numel() and version - int(batch.versions.min()) > max_lag:
            self.settle(batch, "dropped_lag")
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
