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
    seg = run.controller.segment_at(run.env_steps)
    progress_log.info(
        "steps %s/%s (%4.1f%%) | %5.0f SPS | upd %d | lag %.1f | %s | actors %d | ETA %s",
        f"{run.env_steps:,}", f"{total:,}", 100 * run.env_steps / total, sps, run.updates,
        values["perf/policy_lag_mean"], return_text(seg.name, list(seg.labels), ep, run.episodes.window), alive,
        fmt_duration(eta))
    return values


def return_text(segment: str, labels: Sequence[str], ep: Mapping[str, Any], window: int) -> str:
    """The progress line's return field for the segment trained now.

    One task: ``Room-Random-5x5 return +0.840 (last 100 of 389 eps)``. Several trained together (a joint or
    locomotion stage): the mean over those tasks of their running returns, ``joint (10 tasks) mean return
    +0.512 (7 of 10 tasks with episodes)``; the first task alone would show a figure that stops moving while the
    actors play the others. ``ep`` holds the ``train/<task>/return`` and ``/episodes`` statistics.
    """
    if len(labels) == 1:
        task = labels[0]
        ret, n = ep.get(f"train/{task}/return"), int(ep.get(f"train/{task}/episodes", 0))
        return f"{task} return " + (f"{ret:+.3f} (last {min(n, window)} of {n} eps)" if ret is not None else "n/a")
    rets = [float(ep[f"train/{x}/return"]) for x in labels if ep.get(f"train/{x}/return") is not None]
    head = f"{segment} ({len(labels)} tasks) mean return "
    if not rets:
        return head + "n/a"
    return head + f"{float(np.mean(rets)):+.3f} ({len(rets)} of {len(labels)} tasks with episodes)"
