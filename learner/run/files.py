"""Files a run writes besides metrics: the curriculum schedule and the evaluation history.

``curriculum.json`` = ``{"schedule": [{"task", "type", "start_step", "end_step", "cycle", "segment",
"share"}, ...]}`` (one row per task per segment); ``evaluations.json`` = a list of rounds
``{"step", "tasks": {task: {"return", "success", "episodes"}}, "avg_return", "complete"}``, and ``"reason"``
(why it closed early) when ``complete`` is false.
"""
from __future__ import annotations

import json
import os
from typing import Any, Mapping, Optional, Sequence


def _write_json(path: str, data: Any) -> None:
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=1)
    os.replace(tmp, path)


def write_schedule(run_dir: Optional[str], run: Any) -> None:
    """``curriculum.json`` for ``run`` (its controller's segments)."""
    if not run_dir:
        return
    types = {t.label: t.type for t in run.cfg.tasks}
    rows = [{"task": label, "type": types.get(label, ""), "start_step": seg.start, "end_step": seg.end,
             "cycle": seg.cycle, "segment": seg.name, "share": share}
            for seg in run.controller.segments for label, share in seg.shares]
    _write_json(os.path.join(run_dir, "curriculum.json"), {"schedule": rows, "total_steps": run.controller.total_steps})


def eval_record(entry: Mapping[str, Any]) -> dict[str, Any]:
    """One controller history entry in the ``evaluations.json`` shape."""
    tasks = {}
    for task, episodes in entry.get("episodes", {}).items():
        ret = entry.get("tasks", {}).get(task)
        tasks[task] = {"return": ret, "success": entry.get("success", {}).get(task), "episodes": episodes}
    vals = [v["return"] for v in tasks.values() if v["return"] is not None]
    rec = {"step": entry["step"], "tasks": tasks, "avg_return": sum(vals) / len(vals) if vals else None,
           "complete": bool(entry.get("complete", True))}
    if not rec["complete"]:
        rec["reason"] = str(entry.get("reason") or "closed before every task had its episodes")
    return rec


def eval_metrics(rec: Mapping[str, Any]) -> dict[str, float]:
    """``eval/<task>/{return,success,episodes}`` and ``eval/avg_return`` of one round."""
    out: dict[str, float] = {}
    for task, v in rec["tasks"].items():
        for key in ("return", "success", "episodes"):
            if v.get(key) is not None:
                out[f"eval/{task}/{key}"] = v[key]
    if rec.get("avg_return") is not None:
        out["eval/avg_return"] = rec["avg_return"]
    return out


def write_evaluations(run_dir: Optional[str], history: Sequence[Mapping[str, Any]]) -> None:
    """``evaluations.json`` from the controller's history."""
    if run_dir:
        _write_json(os.path.join(run_dir, "evaluations.json"), [eval_record(h) for h in history])
