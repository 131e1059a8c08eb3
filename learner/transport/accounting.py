"""Where every unroll went: per actor incarnation, each received message gets exactly one fate.

``received = batched + dropped_lag + dropped_task + rejected + leftover`` holds per sender, and a
cleanly stopped actor's own count of sent unrolls (from its GOODBYE) should equal ``received``.
"""
from __future__ import annotations

import threading
from collections import defaultdict
from dataclasses import asdict, dataclass
from typing import Any, Optional

FATES = ("batched", "dropped_lag", "dropped_task", "rejected", "leftover")


@dataclass
class SenderStats:
    """Counts for one (actor, incarnation)."""

    received: int = 0
    batched: int = 0
    dropped_lag: int = 0
    dropped_task: int = 0
    rejected: int = 0
    leftover: int = 0
    first_seq: Optional[int] = None
    last_seq: Optional[int] = None
    sent: Optional[int] = None  # the actor's own count, from its GOODBYE
    max_version: int = -1  # newest policy version that produced one of its unrolls

    @property
    def missing(self) -> int:
        """Sequence numbers never received between the first and last seen (lost in transit)."""
        if self.first_seq is None or self.last_seq is None:
            return 0
        return (self.last_seq - self.first_seq + 1) - self.received


class Accounting:
    """Thread-safe per-sender unroll accounting."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._stats: dict[str, SenderStats] = defaultdict(SenderStats)
        self.malformed = 0  # messages that did not decode (sender unknown)

    @staticmethod
    def key(sender: str, incarnation: int) -> str:
        """The accounting key of one actor incarnation."""
        return f"{sender}#{incarnation}"

    def received(self, sender: str, incarnation: int, seq: int, version: int = -1) -> None:
        """Count a decoded TRAJECTORY message."""
        with self._lock:
            s = self._stats[self.key(sender, incarnation)]
            s.received += 1
            s.max_version = max(s.max_version, version)
            s.first_seq = seq if s.first_seq is None else min(s.first_seq, seq)
            s.last_seq = seq if s.last_seq is None else max(s.last_seq, seq)

    def fate(self, sender: str, incarnation: int, fate: str, n: int = 1) -> None:
        """Record the fate of ``n`` received messages."""
        if fate not in FATES:
            raise ValueError(f"unknown fate {fate!r}")
        with self._lock:
            s = self._stats[self.key(sender, incarnation)]
            setattr(s, fate, getattr(s, fate) + n)

    def malformed_message(self) -> None:
        """Count a message that did not decode."""
        with self._lock:
            self.malformed += 1

    def goodbye(self, sender: str, incarnation: int, sent: int) -> None:
        """Record an actor's own count of sent unrolls."""
        with self._lock:
            self._stats[self.key(sender, incarnation)].sent = int(sent)

    def totals(self) -> dict[str, int]:
        """Sums over all senders (for metrics)."""
        with self._lock:
            out = {k: sum(getattr(s, k) for s in self._stats.values()) for k in ("received", *FATES)}
            out["malformed"] = self.malformed
            return out

    def snapshot(self) -> dict[str, Any]:
        """Everything, as plain data (written to ``accounting.json``)."""
        with self._lock:
            senders = {k: {**asdict(s), "missing": s.missing} for k, s in sorted(self._stats.items())}
            return {"senders": senders, "malformed": self.malformed}
