"""Files a run writes besides metrics: the curriculum schedule and the evaluation history.

``curriculum.json`` = ``{"schedule": [{"task", "type", "start_step", "end_step", "cycle", "segment",
"share"}, ...]}`` (one row per task per segment); ``evaluations.json`` = a list of rounds
``{"step", "tasks": {task: {"return", "success", "episodes"}}, "avg_return", "complete"}``, and ``"reason"``
(why it closed early) when ``complete`` is false. ``tasks`` is the primary mode's (the one R_final uses);
rounds recorded with the modes also have ``"mode"`` (``"sampled"`` or ``"greedy"``), ``"final"``,
``"stderr": {task: se}`` (standard error of the mean return: sample std, ddof 1, / sqrt(episodes)) and,
with ``evaluation.both_modes``, ``"other_mode": {"mode", "tasks", "avg_return", "stderr"}`` in the same shape.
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


def write_run_end(run_dir: Optional[str], accounting: Mapping[str, Any], summary: Mapping[str, Any]) -> None:
    """``accounting.json`` (every unroll's fate) and ``summary.json`` (how the run ended), atomically."""
    if run_dir:
        _write_json(os.path.join(run_dir, "accounting.json"), accounting)
        _write_json(os.path.join(run_dir, "summary.json"), summary)


def write_schedule(run_dir: Optional[str], run: Any) -> None:
    """``curriculum.json`` for ``run`` (its controller's segments)."""
    if not run_dir:
        return
    types = {t.label: t.type for t in run.cfg.tasks}
    rows = [{"task": label, "type": types.get(label, ""), "start_step": seg.start, "end_step": seg.end,
             "cycle": seg.cycle, "segment": seg.name, "share": share}
            for seg in run.controller.segments for label, share in seg.shares]
    _write_json(os.path.join(run_dir, "curriculum.json"), {"schedule": rows, "total_steps": run.controller.total_steps})


def _mode_record(entry: Mapping[str, Any]) -> dict[str, Any]:
    """``tasks``, ``avg_return`` and ``stderr`` of one mode of a history entry."""
    tasks = {}
    for task, episodes in entry.get("episodes", {}).items():
        ret = entry.get("tasks", {}).get(task)
        tasks[task] = {"return": ret, "success": entry.get("success", {}).get(task), "episodes": episodes}
    vals = [v["return"] for v in tasks.values() if v["return"] is not None]
    out = {"tasks": tasks, "avg_return": sum(vals) / len(vals) if vals else None}
    if "stderr" in entry:
        out["stderr"] = dict(entry["stderr"])
    return out


def eval_record(entry: Mapping[str, Any]) -> dict[str, Any]:
    """One controller history entry in the ``evaluations.json`` shape (older entries without the modes too)."""
    rec = {"step": entry["step"], **_mode_record(entry), "complete": bool(entry.get("complete", True))}
    for key in ("mode", "final", "policy_versions"):  # policy_versions: {task: [lowest, highest]}
        if key in entry:
            rec[key] = entry[key]
    if isinstance(entry.get("other_mode"), Mapping):
        rec["other_mode"] = {"mode": entry["other_mode"].get("mode"), **_mode_record(entry["other_mode"])}
    if not rec["complete"]:
        rec["reason"] = str(entry.get("reason") or "closed before every task had its episodes")
    return rec


def eval_metrics(rec: Mapping[str, Any]) -> dict[str, float]:
    """``eval/<task>/{return,success,episodes}``, ``eval/<task>/return_se`` and ``eval/avg_return`` of one
    round's primary mode, and with the other mode (``greedy`` or ``sampled``) the same keys suffixed
    ``_<mode>``: ``eval/<task>/return_greedy``, ``eval/<task>/success_greedy``, ``eval/avg_return_greedy``..."""
    out: dict[str, float] = {}
    other = rec.get("other_mode") if isinstance(rec.get("other_mode"), Mapping) else None
    for part, sfx in ((rec, ""), *(((other, f"_{other.get('mode')}"),) if other else ())):
        for task, v in part["tasks"].items():
            for key in ("return", "success", "episodes"):
                if v.get(key) is not None:
                    out[f"eval/{task}/{key}{sfx}"] = v[key]
        for task, se in (part.get("stderr") or {}).items():
            out[f"eval/{task}/return_se{sfx}"] = se
        if part.get("avg_return") is not None:
            out[f"eval/avg_return{sfx}"] = part["avg_return"]
    return out


def write_evaluations(run_dir: Optional[str], history: Sequence[Mapping[str, Any]]) -> None:
    """``evaluations.json`` from the controller's history."""
    if run_dir:
        _write_json(os.path.join(run_dir, "evaluations.json"), [eval_record(h) for h in history])
