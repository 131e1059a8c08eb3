"""The learner's periodic report: one metrics record and one progress line per ``log_every_s``.

The record holds throughput, policy lag, gradient norm, actor liveness, this run's unroll accounting
(``protocol/...``), the CPU-time ledger (``cpu/...``, :mod:`protocol.cputime`), the last loss terms,
the training episodes' statistics and the curriculum position;
the line is the human-readable summary (``dpnet.progress`` logger).
"""
from __future__ import annotations

import logging
import time
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from learner.run.metrics import MetricsSink

progress_log = logging.getLogger("dpnet.progress")


def fmt_duration(s: float) -> str:
    """``1h02m`` / ``3m05s``; ``?`` for an unknown (infinite) duration."""
    if not np.isfinite(s):
        return "?"
    s = int(max(0, s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def report(run: Any, sinks: MetricsSink, sps: float, protocol: Mapping[str, int],
           actors: Sequence[Mapping[str, Any]], control_rejected: int = 0,
           cpu: Optional[Mapping[str, float]] = None) -> dict[str, Any]:
    """Write one metrics record for ``run`` (a :class:`learner.run.state.Run`) and log the progress line.

    ``protocol`` is :meth:`Accounting.totals` of this run (with the learner's CURVE counts ``unauthenticated``
    and ``denied``, and the control server's registry counts, when given), ``actors`` the control server's
    actor table, ``cpu`` the ledger's fields (cumulative CPU seconds of the learner and of its actors).
    Returns the record's values.
    """
    total = run.controller.total_steps
    elapsed = time.time() - run.started
    rate = run.env_steps / max(1e-9, elapsed)
    eta = (total - run.env_steps) / rate if rate > 0 else float("inf")
    ep = run.episodes.metrics(("train",))
    alive = sum(bool(a["alive"]) for a in actors)
    lag = list(run.lag)
    values: dict[str, Any] = {
        "perf/sps": sps, "perf/avg_sps": rate, "perf/updates": run.updates, "perf/policy_version": run.version,
        "perf/policy_lag_mean": float(np.mean(lag)) if lag else 0.0,
        "perf/policy_lag_max": float(np.max(lag)) if lag else 0.0,
        "perf/learner_samples_per_s": sps, "grad/norm": run.grad_norm,
        "actors/alive": alive, "actors/restarts": sum(a["incarnation"] for a in actors),
        "protocol/received": protocol["received"], "protocol/dropped_lag": protocol["dropped_lag"],
        "protocol/dropped_task": protocol["dropped_task"], "protocol/discarded": protocol["discarded"],
        "protocol/rejected": protocol["rejected"] + protocol["malformed"] + control_rejected,
        "protocol/other_run": protocol["unrolls_other_run"],
        "protocol/lost": protocol.get("lost", 0),  # unrolls lost in flight by ended incarnations (sequence numbers)
        "protocol/unauthenticated": protocol.get("unauthenticated", 0),  # refused CURVE handshakes
        "protocol/denied": protocol.get("denied", 0),  # requests refused for the key's role
        # the bounds on what peers can make the learner hold (learner.transport.registry, .accounting)
        **{f"protocol/{k}": protocol.get(k, 0) for k in ("registry_size", "registry_evicted", "registry_full",
                                                         "reports_dropped", "senders_overflow", "episodes_overflow")},
        "protocol/eval_timeouts": getattr(getattr(run, "evaluators", None), "timed_out", 0),
        **{f"loss/{k}": v for k, v in run.last_terms.items()}, **ep, **run.controller.describe(run.env_steps),
        **run.depth.latest, **(cpu or {}),
    }
    sinks.write(run.env_steps, values)
    sinks.flush()
    task = run.current_task
    ret = ep.get(f"train/{task}/return")
    n = ep.get(f"train/{task}/episodes", 0)
    ret_txt = f"{ret:+.3f} (last {min(int(n), run.episodes.window)} of {int(n)} eps)" if ret is not None else "n/a"
    progress_log.info(
        "steps %s/%s (%4.1f%%) | %5.0f SPS | upd %d | lag %.1f | %s return %s | actors %d | ETA %s",
        f"{run.env_steps:,}", f"{total:,}", 100 * run.env_steps / total, sps, run.updates,
        values["perf/policy_lag_mean"], task, ret_txt, alive, fmt_duration(eta))
    return values
