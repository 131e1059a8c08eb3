"""No lost state: checkpoints at curriculum boundaries, and metrics that agree with the checkpoint on resume.

A run is checkpointed (``RUN/checkpoints/latest.pt``, see :mod:`learner.run.checkpoints`) every
``learner.checkpoint_every_s``, at the end, and -- :func:`checkpoint_at_boundary` -- at every task
boundary (after its EWC snapshot, so the Fisher of the task just finished is in it) and every stage
boundary. A learner killed at any moment therefore resumes (``dpnet run --resume RUN_DIR``) at the
same task, step and curriculum position, with every Fisher snapshot taken so far.

The metrics rule. Every checkpoint records ``metrics_bytes``: the length of ``metrics.jsonl`` when it
was written (the file is flushed first). Whatever a killed learner wrote after its last checkpoint
describes training the resumed run does again, so on resume :func:`rewind_metrics` cuts
``metrics.jsonl`` back to that length -- atomically: the kept part is written to a temporary file that
replaces the original -- and appends the records it cut to ``metrics.superseded.jsonl`` (kept for
forensics, read by nothing). A checkpoint without ``metrics_bytes`` (older ones) keeps the records with
``step <= env_steps``. Readers (``read_jsonl``, ``dpnet report``, ``dpnet watch``) need no rule of their
own: the file holds each step once, in the order it was trained.

TensorBoard event files cannot be cut. The resumed learner's writer is opened with
``purge_step = env_steps`` of the checkpoint, which makes TensorBoard hide the earlier sessions' events
at steps ``>= env_steps``. What that does not hide: an evaluation round that was still open at the
checkpoint and that the killed learner closed (its record is at the round's step, below the
checkpoint's) shows twice at that step; ``metrics.jsonl`` is the exact record.
"""
from __future__ import annotations

import json
import logging
import os
from typing import Any, Optional, Sequence

from curricula.schedule import StageStart, TaskBoundary
from learner.run.metrics import MultiSink, optional_sinks

log = logging.getLogger(__name__)

SUPERSEDED = "metrics.superseded.jsonl"


def boundary_reason(events: Sequence[Any]) -> Optional[str]:
    """``"task boundary"`` / ``"stage boundary"`` when ``events`` cross one the run continues after, else None.

    The last task's end (nothing starts after it) is left to the final checkpoint, and stage 0 at step 0
    to the first periodic one."""
    if any(isinstance(e, TaskBoundary) and e.started for e in events):
        return "task boundary"
    if any(isinstance(e, StageStart) and e.at_step > 0 for e in events):
        return "stage boundary"
    return None


def checkpoint_at_boundary(run: Any, events: Sequence[Any]) -> bool:
    """Checkpoint ``run`` (a :class:`learner.run.state.Run`) when ``events`` -- already handled, so the EWC
    snapshot of a finished task is taken -- cross a task or stage boundary. Returns whether it saved."""
    reason = boundary_reason(events)
    if reason is None:
        return False
    path = run.save_checkpoint()
    if path is not None:
        log.info("checkpoint at step %s (%s, %s): %s", f"{run.env_steps:,}", reason, run.current_task, path)
    return path is not None


def rewind_metrics(run_dir: str, metrics_bytes: Optional[int], env_steps: int) -> int:
    """Cut ``run_dir/metrics.jsonl`` back to what was written before the checkpoint being resumed.

    Args:
        run_dir: the run directory.
        metrics_bytes: the checkpoint's ``metrics_bytes`` (None: keep the records with ``step <= env_steps``).
        env_steps: the checkpoint's step.

    Returns:
        the number of records cut (they are appended to ``metrics.superseded.jsonl``).
    """
    path = os.path.join(run_dir, "metrics.jsonl")
    if not os.path.isfile(path):
        return 0
    with open(path, "rb") as f:
        data = f.read()
    if metrics_bytes is not None:
        cut = min(max(0, int(metrics_bytes)), len(data))
        keep, drop = data[:cut], data[cut:]
    else:
        kept, dropped = [], []
        for line in data.splitlines(keepends=True):
            (kept if _step_of(line) is not None and _step_of(line) <= env_steps else dropped).append(line)
        keep, drop = b"".join(kept), b"".join(dropped)
    if not drop:
        return 0
    dropped_lines = [ln for ln in drop.splitlines(keepends=True) if ln.strip()]
    with open(os.path.join(run_dir, SUPERSEDED), "ab") as f:
        f.writelines(ln if ln.endswith(b"\n") else ln + b"\n" for ln in dropped_lines)
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "wb") as f:
        f.write(keep)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    log.info("metrics.jsonl: cut %d record(s) the killed learner wrote after its checkpoint at step %s "
             "(moved to %s)", len(dropped_lines), f"{env_steps:,}", SUPERSEDED)
    return len(dropped_lines)


def _step_of(line: bytes) -> Optional[int]:
    """The ``step`` of one metrics line (None: a damaged line, or no step)."""
    try:
        step = json.loads(line).get("step")
    except (ValueError, AttributeError):
        return None
    return step if isinstance(step, int) else None


def open_sinks(run: Any, pub_sock: Any, resumed: bool) -> MultiSink:
    """The run's metrics sinks; on resume, after :func:`rewind_metrics` and with TensorBoard's purge step.

    The run's checkpoints record the JSON-lines length from then on (``run.metrics_mark``)."""
    purge = None
    if resumed and run.run_dir:
        rewind_metrics(run.run_dir, getattr(run, "metrics_bytes", None), run.env_steps)
        purge = run.env_steps
    sinks = optional_sinks(run.run_dir, pub_sock, purge_step=purge)
    run.metrics_mark = sinks.mark
    return sinks
