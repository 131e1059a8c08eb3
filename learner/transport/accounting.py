"""Where every unroll of the current run went: per actor incarnation, each received unroll gets one fate.

The accounting belongs to one run (:meth:`Accounting.begin` starts afresh). An unroll is *received*
when it decoded and names this run; it then gets exactly one fate, decided by the trajectory receiver
(:mod:`learner.transport.receiver`):

``rejected``      it does not fit the run (shapes, dtypes, values, malformed episode statistics)
``dropped_task``  its task is not trained now
``dropped_lag``   its policy is more than ``max_policy_lag`` versions behind the learner
``batched``       the batch that took its last columns was trained on
``discarded``     that batch was thrown away unused: its task stopped being trained while it was queued
``leftover``      the run ended while it (or the batch with its last columns) was still waiting

so ``received = batched + discarded + dropped_lag + dropped_task + rejected + leftover`` holds per
sender. A cleanly stopped actor's own count of unrolls sent for this run (from its GOODBYE) should equal
``received``. Unrolls and episodes that name another run are not this run's: they are counted only in
``unrolls_other_run`` and ``episodes_dropped_run``, never per sender.

Unrolls lost in flight. An actor numbers its unrolls of a run 0, 1, 2, ... per incarnation (the count
it sent before), so when an incarnation ends -- it is replaced by a new process, says GOODBYE, or the
run ends (:meth:`Accounting.end_incarnation`, :meth:`Accounting.end_incarnations`) -- its entry gets
``lost = last_seq + 1 - received``: the unrolls it sent up to the last one that arrived that never
did. (Unrolls after the last that arrived are invisible to sequence numbers; the GOODBYE's ``sent``
shows them for an actor that stopped cleanly.) An unroll still arriving after the end lowers ``lost``.
``totals()["lost"]`` (the ``protocol/lost`` metric) sums the ended incarnations.

The table is bounded: at most ``max_senders`` actor incarnations get their own entry; the unrolls of any
further one are counted together under ``OVERFLOW`` (and ``senders_overflow`` says how many incarnations
that was, up to the same bound), so forged sender names cannot grow it. Episode statistics the learner had
no room for are counted in ``episodes_overflow``.
"""
from __future__ import annotations

import threading
from collections import defaultdict
from dataclasses import asdict, dataclass
from typing import Any, Optional

FATES = ("batched", "discarded", "dropped_lag", "dropped_task", "rejected", "leftover")
#: The one entry that counts the unrolls of every sender beyond ``max_senders``.
OVERFLOW = "(other senders)"
#: Per-run senders with an entry of their own, by default.
DEFAULT_MAX_SENDERS = 512


@dataclass
class SenderStats:
    """Counts for one (actor, incarnation)."""

    received: int = 0
    batched: int = 0
    discarded: int = 0
    dropped_lag: int = 0
    dropped_task: int = 0
    rejected: int = 0
    leftover: int = 0
    first_seq: Optional[int] = None
    last_seq: Optional[int] = None
    sent: Optional[int] = None  # the actor's own count for this run, from its GOODBYE
    max_version: int = -1  # newest policy version that produced one of its unrolls
    lost: Optional[int] = None  # once the incarnation ended: last_seq + 1 - received (None while it lives)

    def settle_lost(self) -> None:
        """Count this ended incarnation's unrolls lost in flight from its sequence numbers (0 when none arrived)."""
        self.lost = 0 if self.last_seq is None else max(0, self.last_seq + 1 - self.received)

    @property
    def missing(self) -> int:
        """Sequence numbers never received between the first and last seen (lost in transit)."""
        if self.first_seq is None or self.last_seq is None:
            return 0
        return (self.last_seq - self.first_seq + 1) - self.received


class Accounting:
    """Thread-safe per-sender unroll accounting of one run."""

    def __init__(self, run_id: Optional[str] = None, max_senders: int = DEFAULT_MAX_SENDERS) -> None:
        self._lock = threading.Lock()
        self.max_senders = int(max_senders)
        self.begin(run_id)

    def begin(self, run_id: Optional[str]) -> None:
        """Forget everything and count for ``run_id`` from now on (``None``: between runs)."""
        with self._lock:
            self.run_id = run_id
            self._stats: dict[str, SenderStats] = defaultdict(SenderStats)
            self.malformed = 0  # messages that did not decode (sender unknown)
            self.unrolls_other_run = 0  # decoded unrolls that name another run (or none runs)
            self.episodes_dropped_run = 0  # episode statistics that name another run
            self.episodes_overflow = 0  # episode statistics dropped because the learner's queue was full
            self._overflowed: set[str] = set()  # senders counted under OVERFLOW (at most max_senders kept)
            self.senders_overflow = 0  # how many (distinct ones while fewer than max_senders; an upper bound after)

    @staticmethod
    def key(sender: str, incarnation: int) -> str:
        """The accounting key of one actor incarnation."""
        return f"{sender}#{incarnation}"

    def _entry(self, sender: str, incarnation: int, new: bool = False) -> SenderStats:
        """The entry of one incarnation: its own while there is room, else OVERFLOW; ``new``: count an
        overflowing sender (on receipt; the caller holds the lock)."""
        key = self.key(sender, incarnation)
        s = self._stats.get(key)
        if s is not None:
            return s
        if len(self._stats) - (OVERFLOW in self._stats) < self.max_senders:
            return self._stats[key]
        if new and key not in self._overflowed:
            self.senders_overflow += 1
            if len(self._overflowed) < self.max_senders:
                self._overflowed.add(key)
        return self._stats[OVERFLOW]

    def received(self, run_id: Any, sender: str, incarnation: int, seq: int, version: int = -1) -> bool:
        """Count a decoded TRAJECTORY of ``run_id``; False (and counted apart) when that is not this run."""
        with self._lock:
            if self.run_id is None or run_id != self.run_id:
                self.unrolls_other_run += 1
                return False
            s = self._entry(sender, incarnation, new=True)
            s.received += 1
            s.max_version = max(s.max_version, version)
            s.first_seq = seq if s.first_seq is None else min(s.first_seq, seq)
            s.last_seq = seq if s.last_seq is None else max(s.last_seq, seq)
            if s.lost is not None:  # a late arrival of an incarnation that has ended
                s.settle_lost()
            return True

    def fate(self, run_id: Optional[str], sender: str, incarnation: int, fate: str, n: int = 1) -> None:
        """Record the fate of ``n`` received unrolls of ``run_id`` (ignored once another run is counted)."""
        if fate not in FATES:
            raise ValueError(f"unknown fate {fate!r}")
        with self._lock:
            if run_id != self.run_id or run_id is None:
                return
            s = self._entry(sender, incarnation)
            setattr(s, fate, getattr(s, fate) + n)

    def malformed_message(self) -> None:
        """Count a message that did not decode."""
        with self._lock:
            self.malformed += 1

    def episode_overflow(self, n: int = 1) -> None:
        """Count ``n`` episode statistics dropped because the learner's episode queue was full."""
        with self._lock:
            self.episodes_overflow += n

    def episodes_of_other_run(self, n: int = 1) -> None:
        """Count ``n`` episode statistics dropped because they name another run."""
        with self._lock:
            self.episodes_dropped_run += n

    def goodbye(self, sender: str, incarnation: int, sent: int) -> None:
        """Record an actor's own count of unrolls sent for this run."""
        with self._lock:
            key = self.key(sender, incarnation)
            if key in self._stats:  # an actor that sent nothing this run gets no entry from its GOODBYE
                self._stats[key].sent = int(sent)
            elif len(self._stats) - (OVERFLOW in self._stats) < self.max_senders:
                self._stats[key].sent = int(sent)

    def end_incarnation(self, sender: str, incarnation: int) -> None:
        """``sender#incarnation`` has ended (replaced, or said GOODBYE): count its unrolls lost in flight.

        Nothing happens for an incarnation that sent nothing this run (it has no entry)."""
        with self._lock:
            s = self._stats.get(self.key(sender, incarnation))
            if s is not None and self.run_id is not None:
                s.settle_lost()

    def end_incarnations(self) -> None:
        """The run ends: every incarnation that sent to it has ended (see :meth:`end_incarnation`)."""
        with self._lock:
            for key, s in self._stats.items():
                if key != OVERFLOW:
                    s.settle_lost()

    def totals(self) -> dict[str, int]:
        """Sums over all senders (for metrics); ``lost`` over the incarnations that have ended."""
        with self._lock:
            out = {k: sum(getattr(s, k) for s in self._stats.values()) for k in ("received", *FATES)}
            out["lost"] = sum(s.lost or 0 for s in self._stats.values())
            out.update(malformed=self.malformed, unrolls_other_run=self.unrolls_other_run,
                       episodes_dropped_run=self.episodes_dropped_run, episodes_overflow=self.episodes_overflow,
                       senders_overflow=self.senders_overflow)
            return out

    def snapshot(self) -> dict[str, Any]:
        """Everything, as plain data (written to ``accounting.json``)."""
        with self._lock:
            senders = {k: {**asdict(s), "missing": s.missing if k != OVERFLOW else None}
                       for k, s in sorted(self._stats.items())}
            return {"run_id": self.run_id, "senders": senders, "malformed": self.malformed,
                    "unrolls_other_run": self.unrolls_other_run, "episodes_dropped_run": self.episodes_dropped_run,
                    "episodes_overflow": self.episodes_overflow, "senders_overflow": self.senders_overflow}
