"""Rate-limited logging of rejected input: at most one line per kind per period, with a count.

A flood of bad frames must not become a flood of log lines. :class:`RateLimitedLog` logs the first event
of a kind at once; the ones that follow within ``period_s`` are counted, and the next line (on the next
event after the period, or on :meth:`RateLimitedLog.flush`) says how many there were and the last reason::

    rejected malformed control messages: header frame is not valid msgpack: ...
    rejected 1234 malformed control messages in the last 1.0 s: header frame is not valid msgpack: ...
"""
from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass


@dataclass
class _Kind:
    last_logged: float = float("-inf")
    suppressed: int = 0
    last_reason: str = ""


class RateLimitedLog:
    """Thread-safe: ``reject(kind, reason)`` for every rejected message; ``flush()`` now and then.

    ``verb`` starts every line (``"rejected"``; e.g. ``"accepted"`` for joins logged at INFO)."""

    def __init__(self, logger: logging.Logger, period_s: float = 1.0, level: int = logging.WARNING,
                 verb: str = "rejected") -> None:
        self.logger, self.period_s, self.level, self.verb = logger, float(period_s), level, verb
        self._kinds: dict[str, _Kind] = {}
        self._lock = threading.Lock()

    def reject(self, kind: str, reason: str) -> None:
        """Record one rejected message of ``kind`` (e.g. ``"malformed control messages"``) and why."""
        now = time.monotonic()
        with self._lock:
            k = self._kinds.setdefault(kind, _Kind())
            if now - k.last_logged < self.period_s:
                k.suppressed += 1
                k.last_reason = reason
                return
            line = self._line(kind, k, now, reason)
        self.logger.log(self.level, "%s", line)

    def flush(self) -> None:
        """Log the counts of kinds whose period is over and that suppressed lines (call periodically)."""
        now = time.monotonic()
        lines = []
        with self._lock:
            for kind, k in self._kinds.items():
                if k.suppressed and now - k.last_logged >= self.period_s:
                    lines.append(self._line(kind, k, now, None))
        for line in lines:
            self.logger.log(self.level, "%s", line)

    def _line(self, kind: str, k: _Kind, now: float, reason: "str | None") -> str:
        """The line to log now for ``kind`` (resets its window; the caller holds the lock)."""
        if k.suppressed:
            n, why = k.suppressed + (reason is not None), reason if reason is not None else k.last_reason
            span = min(now - k.last_logged, 3600.0)
            text = f"{self.verb} {n} {kind} in the last {span:.1f} s: {why}"
        else:
            text = f"{self.verb} {kind}: {reason}"
        k.last_logged, k.suppressed, k.last_reason = now, 0, ""
        return text
