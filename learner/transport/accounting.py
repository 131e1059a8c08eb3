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
"""
from __future__ import annotations

import threading
from collections import defaultdict
from dataclasses import asdict, dataclass
from typing import Any, Optional

FATES = ("batched", "discarded", "dropped_lag", "dropped_task", "rejected", "leftover")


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

    @property
    def missing(self) -> int:
        """Sequence numbers never received between the first and last seen (lost in transit)."""
        if self.first_seq is None or self.last_seq is None:
            return 0
        return (self.last_seq - self.first_seq + 1) - self.received


class Accounting:
    """Thread-safe per-sender unroll accounting of one run."""

    def __init__(self, run_id: Optional[str] = None) -> None:
        self._lock = threading.Lock()
        self.begin(run_id)

    def begin(self, run_id: Optional[str]) -> None:
        """Forget everything and count for ``run_id`` from now on (``None``: between runs)."""
        with self._lock:
            self.run_id = run_id
            self._stats: dict[str, SenderStats] = defaultdict(SenderStats)
            self.malformed = 0  # messages that did not decode (sender unknown)
            self.unrolls_other_run = 0  # decoded unrolls that name another run (or none runs)
            self.episodes_dropped_run = 0  # episode statistics that name another run

    @staticmethod
    def key(sender: str, incarnation: int) -> str:
        """The accounting key of one actor incarnation."""
        return f"{sender}#{incarnation}"

    def received(self, run_id: Any, sender: str, incarnation: int, seq: int, version: int = -1) -> bool:
        """Count a decoded TRAJECTORY of ``run_id``; False (and counted apart) when that is not this run."""
        with self._lock:
            if self.run_id is None or run_id != self.run_id:
                self.unrolls_other_run += 1
                return False
            s = self._stats[self.key(sender, incarnation)]
            s.received += 1
            s.max_version = max(s.max_version, version)
            s.first_seq = seq if s.first_seq is None else min(s.first_seq, seq)
            s.last_seq = seq if s.last_seq is None else max(s.last_seq, seq)
            return True

    def fate(self, run_id: Optional[str], sender: str, incarnation: int, fate: str, n: int = 1) -> None:
        """Record the fate of ``n`` received unrolls of ``run_id`` (ignored once another run is counted)."""
        if fate not in FATES:
            raise ValueError(f"unknown fate {fate!r}")
        with self._lock:
            if run_id != self.run_id or run_id is None:
                return
            s = self._stats[self.key(sender, incarnation)]
            setattr(s, fate, getattr(s, fate) + n)

    def malformed_message(self) -> None:
        """Count a message that did not decode."""
        with self._lock:
            self.malformed += 1

    def episodes_of_other_run(self, n: int = 1) -> None:
        """Count ``n`` episode statistics dropped because they name another run."""
        with self._lock:
            self.episodes_dropped_run += n

    def goodbye(self, sender: str, incarnation: int, sent: int) -> None:
        """Record an actor's own count of unrolls sent for this run."""
        with self._lock:
            self._stats[self.key(sender, incarnation)].sent = int(sent)

    def totals(self) -> dict[str, int]:
        """Sums over all senders (for metrics)."""
        with self._lock:
            out = {k: sum(getattr(s, k) for s in self._stats.values()) for k in ("received", *FATES)}
            out.update(malformed=self.malformed, unrolls_other_run=self.unrolls_other_run,
                       episodes_dropped_run=self.episodes_dropped_run)
            return out

    def snapshot(self) -> dict[str, Any]:
        """Everything, as plain data (written to ``accounting.json``)."""
        with self._lock:
            senders = {k: {**asdict(s), "missing": s.missing} for k, s in sorted(self._stats.items())}
            return {"run_id": self.run_id, "senders": senders, "malformed": self.malformed,
                    "unrolls_other_run": self.unrolls_other_run, "episodes_dropped_run": self.episodes_dropped_run}
