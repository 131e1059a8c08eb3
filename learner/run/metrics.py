"""One metrics stream, several backends.

The learner hands every record -- a step and a flat mapping of namespaced keys (``perf/sps``,
``loss/pg``, ``train/<task>/return``, ...) to one :class:`MetricsSink`. Backends: JSON lines in the run
directory, TensorBoard event files, and the metrics PUB socket that ``dpnet watch`` reads. Adding a
backend means writing one small class; the learner does not change.
"""
from __future__ import annotations

import json
import logging
import math
import os
import time
from abc import ABC, abstractmethod
from typing import Any, Mapping, Optional, Sequence

log = logging.getLogger(__name__)


class MetricsSink(ABC):
    """Receives metric records."""

    @abstractmethod
    def write(self, step: int, values: Mapping[str, Any]) -> None:
        """Record ``values`` (numbers, or strings for labels) at env-step ``step``."""

    def flush(self) -> None:
        """Make what was written durable/visible."""

    def mark(self) -> Optional[int]:
        """Flush and return how far this sink's file has got (bytes), for a checkpoint; None: no such file."""
        return None

    def close(self) -> None:
        """Release files and sockets."""


def _clean(values: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in values.items():
        if isinstance(v, bool):
            out[k] = int(v)
        elif isinstance(v, (int, str)):
            out[k] = v
        elif isinstance(v, float):
            out[k] = v if math.isfinite(v) else None
        elif v is not None:
            try:
                out[k] = float(v)
            except (TypeError, ValueError):
                out[k] = str(v)
    return out


class JsonlSink(MetricsSink):
    """Appends one JSON object per record to ``path`` (``{"step":..., "time":..., key: value, ...}``)."""

    def __init__(self, path: str) -> None:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        self._f = open(path, "a", encoding="utf-8")

    def write(self, step: int, values: Mapping[str, Any]) -> None:
        rec = {"step": int(step), "time": time.time(), **_clean(values)}
        self._f.write(json.dumps(rec) + "\n")

    def flush(self) -> None:
        self._f.flush()

    def mark(self) -> Optional[int]:
        self._f.flush()
        return os.fstat(self._f.fileno()).st_size

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()


class TensorBoardSink(MetricsSink):
    """Writes scalars as TensorBoard events (``tensorboard --logdir RUN_DIR``).

    ``purge_step`` (a resumed run: its checkpoint's step) makes TensorBoard hide the events of earlier
    writers at steps ``>= purge_step`` (see :mod:`learner.run.resume`)."""

    def __init__(self, logdir: str, purge_step: Optional[int] = None) -> None:
        from torch.utils.tensorboard import SummaryWriter  # imported here: tensorboard is heavy

        self._w = SummaryWriter(logdir, flush_secs=10, purge_step=purge_step)

    def write(self, step: int, values: Mapping[str, Any]) -> None:
        for k, v in _clean(values).items():
            if isinstance(v, (int, float)) and v is not None:
                self._w.add_scalar(k, v, global_step=int(step))

    def flush(self) -> None:
        self._w.flush()

    def close(self) -> None:
        self._w.close()


class MultiSink(MetricsSink):
    """Fans a record out to several sinks; a failing backend is logged and skipped, never fatal."""

    def __init__(self, sinks: Sequence[MetricsSink]) -> None:
        self.sinks = list(sinks)

    def write(self, step: int, values: Mapping[str, Any]) -> None:
        for s in self.sinks:
            try:
                s.write(step, values)
            except Exception:  # a metrics backend must never kill the learner
                log.exception("metrics backend %s failed", type(s).__name__)

    def flush(self) -> None:
        for s in self.sinks:
            try:
                s.flush()
            except Exception:
                log.exception("metrics backend %s failed to flush", type(s).__name__)

    def mark(self) -> Optional[int]:
        """The first sink's :meth:`MetricsSink.mark` that is not None (the JSON-lines file's length)."""
        for s in self.sinks:
            try:
                m = s.mark()
            except Exception:
                log.exception("metrics backend %s failed to mark", type(s).__name__)
                continue
            if m is not None:
                return m
        return None

    def close(self) -> None:
        for s in self.sinks:
            try:
                s.close()
            except Exception:
                log.exception("metrics backend %s failed to close", type(s).__name__)


def read_jsonl(path: str) -> list[dict[str, Any]]:
    """Read a metrics.jsonl file back (skips a truncated last line)."""
    out = []
    with open(path, encoding="utf-8") as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return out


class PubSink(MetricsSink):
    """Publishes each record as a METRICS message on the learner's metrics PUB socket."""

    def __init__(self, sock: Any, sender: str = "learner") -> None:
        self._sock = sock
        self._sender = sender
        self._seq = 0

    def write(self, step: int, values: Mapping[str, Any]) -> None:
        import zmq

        from protocol.messages import Kind, Message
        from protocol.sockets import send

        self._seq += 1
        msg = Message(Kind.METRICS, sender=self._sender, seq=self._seq, meta={"step": int(step), **_clean(values)})
        try:
            send(self._sock, msg, flags=zmq.NOBLOCK)
        except zmq.Again:
            pass  # no watcher keeps up: metrics are droppable


def optional_sinks(run_dir: Optional[str], pub_sock: Any = None, tensorboard: bool = True,
                   purge_step: Optional[int] = None) -> MultiSink:
    """The learner's standard sinks for ``run_dir`` (JSON lines + TensorBoard) plus the PUB socket
    (``purge_step``: see :class:`TensorBoardSink`)."""
    sinks: list[MetricsSink] = []
    if run_dir:
        sinks.append(JsonlSink(os.path.join(run_dir, "metrics.jsonl")))
        if tensorboard:
            try:
                sinks.append(TensorBoardSink(os.path.join(run_dir, "tb"), purge_step=purge_step))
            except ImportError:
                log.warning("tensorboard is not installed: no event files are written")
    if pub_sock is not None:
        sinks.append(PubSink(pub_sock))
    return MultiSink(sinks)
