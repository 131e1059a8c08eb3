"""The optional files of a run directory, parsed into plain data: evaluations, results, schedule.

Each parser accepts what the learner writes and the older or alternative shapes documented on it, and
skips entries it cannot read instead of failing: a report or a dashboard over a half-written run
directory shows what is there.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Optional


@dataclass(frozen=True)
class Segment:
    """One stretch of the curriculum from ``start_step`` to ``end_step``.

    Sequential curricula: ``task`` is the task trained, ``type`` its type. Staged curricula: ``task`` is
    the stage name, ``type`` its role (atomic, compositional) and ``tasks`` the tasks trained in parallel.
    """

    task: str
    type: str
    start_step: int
    end_step: int
    cycle: int
    tasks: tuple[str, ...] = ()

    @property
    def labels(self) -> tuple[str, ...]:
        """The tasks trained in this stretch: ``tasks``, or the one ``task`` where none are listed."""
        return self.tasks or (self.task,)


@dataclass
class Evaluation:
    """One evaluation of (some of) the tasks at env-step ``step``."""

    step: int
    tasks: dict[str, dict[str, float]]  # task -> {"return", "success", "episodes"}
    avg_return: Optional[float] = None

    def mean_return(self) -> Optional[float]:
        """``avg_return`` when recorded, else the mean of the per-task returns."""
        if self.avg_return is not None:
            return self.avg_return
        rets = [v["return"] for v in self.tasks.values() if v.get("return") is not None]
        return sum(rets) / len(rets) if rets else None


def _finite(v: Any) -> Optional[float]:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


class EvalTracker:
    """Turns a stream of metric records into evaluations (``eval/<task>/{return,success,episodes}``).

    The learner may repeat the latest evaluation in later records; a task counts as evaluated anew when
    its (return, success, episodes) differ from the last ones seen. (Two evaluations in a row with the
    very same three numbers read as one; the dashboard then shows a change of 0 one round late.)
    """

    def __init__(self) -> None:
        self._last: dict[str, tuple[Optional[float], ...]] = {}

    def feed(self, rec: dict[str, Any]) -> Optional[Evaluation]:
        """The new evaluation ``rec`` carries, or None."""
        new: dict[str, dict[str, float]] = {}
        for key, value in rec.items():
            if not (key.startswith("eval/") and key.endswith("/return")) or key == "eval/avg_return":
                continue
            task = key[len("eval/"):-len("/return")]
            ret = _finite(value)
            if ret is None:
                continue
            entry = {"return": ret}
            for extra in ("success", "episodes"):
                x = _finite(rec.get(f"eval/{task}/{extra}"))
                if x is not None:
                    entry[extra] = x
            mark = (ret, entry.get("success"), entry.get("episodes"))
            if self._last.get(task) == mark:
                continue
            self._last[task] = mark
            new[task] = entry
        if not new:
            return None
        return Evaluation(int(rec.get("step", 0)), new, _finite(rec.get("eval/avg_return")))


def _eval_entry(item: dict[str, Any], task: str, value: Any) -> Optional[dict[str, float]]:
    """One task's result in an evaluation record: ``{"return", "success"?, "episodes"?}`` or None."""
    if isinstance(value, dict):  # learner.evaluation: {task: {"return", "success", "episodes"}}
        entry = {k: float(v) for k, v in value.items() if _finite(v) is not None}
    else:  # the controller's history: {task: mean return}, with "success"/"episodes" mappings beside it
        entry = {"return": _finite(value)}
        for key in ("success", "episodes"):
            extra = item.get(key)
            if isinstance(extra, dict) and _finite(extra.get(task)) is not None:
                entry[key] = float(extra[task])
    return entry if entry.get("return") is not None else None


def evaluations_from_file(data: Any) -> list[Evaluation]:
    """Parse an evaluation history: ``evaluations.json`` or ``results.json``'s ``history``.

    Each item is ``{"step", "tasks": {task: {"return", "success", "episodes"}}, "avg_return"}`` or
    ``{"step", "tasks": {task: return}, "success": {...}, "episodes": {...}}``; tasks without a return
    (not evaluated there) are left out.
    """
    out = []
    for item in data if isinstance(data, list) else []:
        if not isinstance(item, dict) or not isinstance(item.get("tasks"), dict):
            continue
        tasks = {str(k): e for k, v in item["tasks"].items() if (e := _eval_entry(item, str(k), v)) is not None}
        out.append(Evaluation(int(item.get("step", 0)), tasks, _finite(item.get("avg_return"))))
    return sorted(out, key=lambda e: e.step)


def results_from_file(data: Any) -> Optional[dict[str, Any]]:
    """Normalise ``results.json`` to ``{"final": {task: r}, "R_final", "forgetting": {...}, "forgetting_after":
    {...} (empty in results written before it existed), "forward_transfer": {...},
    "final_se": {task: se}, "R_final_se", "mode", "other_mode", "final_other": {task: r}, "final_other_se",
    "R_final_other", "R_final_other_se"}`` (the standard errors, modes and the other mode's figures: empty /
    None when not recorded).

    Reads both the row form of :func:`curricula.results.write_results` (``"tasks": [{"task", "final",
    "forgetting", "forward_transfer"}]``) and the mapping form (``"final": {task: r}``); None if neither.
    """
    if not isinstance(data, dict):
        return None
    per_task = ("final", "forgetting", "forgetting_after", "forward_transfer", "final_se", "final_other",
                "final_other_se")
    if isinstance(data.get("final"), dict):
        out = {k: data.get(k) for k in per_task}
        out["R_final"] = data.get("R_final")
    elif isinstance(data.get("tasks"), list):
        rows = [r for r in data["tasks"] if isinstance(r, dict) and "task" in r]
        out = {key: {str(r["task"]): r.get(key) for r in rows} for key in per_task}
        out["R_final"] = data.get("R_final")
    else:
        return None
    for key in per_task:
        got = out.get(key)
        out[key] = {k: float(v) for k, v in (got if isinstance(got, dict) else {}).items() if _finite(v) is not None}
    out["R_final"] = _finite(out.get("R_final"))
    out["R_final_se"] = _finite(data.get("R_final_se"))
    # the evaluation mode of "final" (greedy / sampled) and the other mode's figures, when logged
    out["mode"] = data.get("mode") if isinstance(data.get("mode"), str) else None
    out["other_mode"] = data.get("other_mode") if isinstance(data.get("other_mode"), str) else None
    out["R_final_other"] = _finite(data.get("R_final_other"))
    out["R_final_other_se"] = _finite(data.get("R_final_other_se"))
    if out["R_final"] is None and out["final"]:  # eq. 7 over the tasks that have a final reward
        out["R_final"] = sum(out["final"].values()) / len(out["final"])
    return out


def schedule_from_file(data: Any) -> list[Segment]:
    """Parse ``curriculum.json``: ``{"schedule": [{"task", "type", "start_step", "end_step", "cycle",
    "segment", "share"}, ...]}`` with one row per task per segment.

    Rows of one segment (a stage's tasks trained in parallel) become one :class:`Segment` named after
    the segment, with its tasks in row order and their types joined; a sequential curriculum's
    segments are single tasks. Unreadable rows are skipped.
    """
    items = data.get("schedule") if isinstance(data, dict) else None
    groups: dict[tuple[str, int, int], list[tuple[str, str, int]]] = {}
    for s in items if isinstance(items, list) else []:
        try:
            task, start, end = str(s["task"]), int(s["start_step"]), int(s["end_step"])
            key = (str(s.get("segment") or task), start, end)
            groups.setdefault(key, []).append((task, str(s.get("type", "default")), int(s.get("cycle", 0))))
        except (KeyError, TypeError, ValueError):
            continue
    out = []
    for (name, start, end), rows in sorted(groups.items(), key=lambda kv: (kv[0][1], kv[0][2])):
        types = list(dict.fromkeys(t for _, t, _ in rows))
        out.append(Segment(name, types[0] if len(types) == 1 else "+".join(types), start, end, rows[0][2],
                           tuple(t for t, _, _ in rows)))
    return out
