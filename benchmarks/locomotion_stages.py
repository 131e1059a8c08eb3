"""Per-stage figures of a locomotion run from its metrics.jsonl: how fast, how on-policy, at what lr.

For each curriculum stage (``curriculum/stage``, in the order the run went through them): its env steps,
wall seconds and env steps per second, the mean and the largest policy lag of its updates
(``perf/policy_lag_mean`` / ``_max``), the median adaptive learning rate (``loss/lr``) and the mean
terrain level per task at its last record. These are the figures that told a stage trained off-policy
at a collapsed lr (BENCHMARKS.md section 5); ``benchmarks/locomotion_compare.py`` keeps them in each
arm's record.

    python benchmarks/locomotion_stages.py RUN_DIR [RUN_DIR ...]
"""
from __future__ import annotations

import argparse
import os
import sys
from typing import Any

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import read_metrics  # noqa: E402

LEVEL = "curriculum/terrain_level/"


def stage_summary(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One entry per stage of ``records`` (a run's training records, in order): ``stage``, ``steps``
    (first and last step), ``wall_s``, ``sps``, ``lag_mean``, ``lag_max``, ``lr_median`` and ``levels``.
    A stage's time and steps run from the last record of the stage before it (its first record's window
    began there). Only the periodic training records count (those with ``perf/updates``; evaluation
    rounds' records are skipped); a run without named stages is one stage, ``run``. ``sps`` is None where
    the records span no steps: the first stage's window begins at its own first record, so a run whose
    only records come after its budget was spent (a tiny run, still logging while its final round runs)
    has no rate to give, rather than a rate of 0."""
    out: list[dict[str, Any]] = []
    prev: dict[str, Any] | None = None
    groups: list[tuple[str, list[dict[str, Any]], dict[str, Any] | None]] = []
    for r in records:
        if "perf/updates" not in r or "step" not in r or "time" not in r:
            continue
        name = str(r.get("curriculum/stage", "run"))
        if not groups or groups[-1][0] != name:
            groups.append((name, [], prev))
        groups[-1][1].append(r)
        prev = r
    for name, recs, before in groups:
        start = before if before is not None else recs[0]
        steps, wall = recs[-1]["step"] - start["step"], recs[-1]["time"] - start["time"]
        lags = [r["perf/policy_lag_mean"] for r in recs if "perf/policy_lag_mean" in r]
        lag_max = [r["perf/policy_lag_max"] for r in recs if "perf/policy_lag_max" in r]
        lrs = [r["loss/lr"] for r in recs if "loss/lr" in r]
        out.append({"stage": name, "steps": [int(start["step"]), int(recs[-1]["step"])], "wall_s": round(wall, 1),
                    "sps": round(steps / wall, 1) if wall > 0 and steps > 0 else None,
                    "lag_mean": round(float(np.mean(lags)), 3) if lags else None,
                    "lag_max": float(max(lag_max)) if lag_max else None,
                    "lr_median": float(np.median(lrs)) if lrs else None,
                    "levels": {k[len(LEVEL):]: v for k, v in recs[-1].items() if k.startswith(LEVEL)}})
    return out


def format_summary(stages: list[dict[str, Any]]) -> str:
    """The summary as an aligned text table."""
    lines = [f"{'stage':<12} {'steps':>21} {'wall s':>8} {'SPS':>7} {'lag':>6} {'lag max':>7} {'lr median':>10}"]
    for s in stages:
        lines.append(f"{s['stage']:<12} {s['steps'][0]:>10,}-{s['steps'][1]:<10,} {s['wall_s']:>8.0f} "
                     f"{s['sps'] or 0:>7.0f} {s['lag_mean'] if s['lag_mean'] is not None else float('nan'):>6.2f} "
                     f"{s['lag_max'] if s['lag_max'] is not None else float('nan'):>7.0f} "
                     f"{s['lr_median'] if s['lr_median'] is not None else float('nan'):>10.2e}")
    return "\n".join(lines)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dirs", nargs="+")
    args = p.parse_args()
    for run_dir in args.run_dirs:
        recs = read_metrics(run_dir)
        if not recs:
            print(f"{run_dir}: no metrics.jsonl records", file=sys.stderr)
            return 1
        print(run_dir)
        print(format_summary(stage_summary(recs)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
