"""Read a run directory back into plain data for ``dpnet report`` and ``dpnet watch``.

A run directory holds ``config.yaml``, ``summary.json``, ``metrics.jsonl`` and, when the learner
recorded them, ``evaluations.json``, ``curriculum.json``, ``results.json``, ``edd.json`` and the
outputs of ``dpnet analyze`` (``analysis/<task>/{spectrum,edd}.json``). Every optional part may be
missing: :func:`load_run` fills what it can from the other parts (the schedule from the config, the
evaluations from ``eval/<task>/...`` metrics) and records where each part came from, or ``""`` when it
was not recorded in this run, so the report can say so.
"""
from __future__ import annotations

import glob
import json
import logging
import math
import os
from dataclasses import dataclass, field
from typing import Any, Optional

from learner.metrics import read_jsonl

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TaskInfo:
    """One task of the run's task set, in config order."""

    label: str
    type: str
    env_id: str


@dataclass(frozen=True)
class Segment:
    """One stretch of the curriculum: ``task`` trained from ``start_step`` to ``end_step``."""

    task: str
    type: str
    start_step: int
    end_step: int
    cycle: int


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


@dataclass
class RunData:
    """What a run directory holds; each ``*_source`` names the file a part came from, "" if absent."""

    run_dir: str
    name: str
    tasks: list[TaskInfo] = field(default_factory=list)
    summary: Optional[dict[str, Any]] = None
    total_steps: Optional[int] = None
    records: list[dict[str, Any]] = field(default_factory=list)
    evaluations: list[Evaluation] = field(default_factory=list)
    eval_source: str = ""
    schedule: list[Segment] = field(default_factory=list)
    schedule_source: str = ""
    results: Optional[dict[str, Any]] = None
    results_source: str = ""
    edd: dict[str, list[float]] = field(default_factory=dict)
    edd_source: str = ""
    spectra: list[dict[str, Any]] = field(default_factory=list)

    def task_type(self, label: str) -> str:
        """The configured type of task ``label`` (``"default"`` when unknown)."""
        for t in self.tasks:
            if t.label == label:
                return t.type
        for s in self.schedule:
            if s.task == label:
                return s.type
        return "default"


def _read_json(path: str) -> Any:
    """The parsed JSON at ``path``, or None when it is missing or unreadable (logged)."""
    if not os.path.isfile(path):
        return None
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (OSError, json.JSONDecodeError) as exc:
        log.warning("ignoring unreadable %s: %s", path, exc)
        return None


def _finite(v: Any) -> Optional[float]:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def load_tasks_and_schedule(run_dir: str) -> tuple[list[TaskInfo], list[Segment], Optional[int]]:
    """Tasks (config order), the curriculum schedule the config implies, and its total steps."""
    from curricula.controller import Controller
    from curricula.loader import load_config
    from curricula.validate import ConfigError

    path = os.path.join(run_dir, "config.yaml")
    if not os.path.isfile(path):
        return [], [], None
    try:
        cfg = load_config(path)
    except ConfigError as exc:
        log.warning("cannot read the run's config: %s", exc)
        return [], [], None
    tasks = [TaskInfo(t.label, t.type, t.id) for t in cfg.tasks]
    ctl = Controller(cfg)
    per = ctl.steps_per_task
    schedule = [Segment(t.label, t.type, k * per, (k + 1) * per, k // len(ctl.order))
                for k, t in enumerate(ctl.sequence)]
    return tasks, schedule, ctl.total_steps


class EvalTracker:
    """Turns a stream of metric records into evaluations (``eval/<task>/{return,success,episodes}``).

    The learner may repeat the latest evaluation in every record; a task counts as evaluated anew
    when its episode count (or, without one, its return) differs from the last one seen.
    """

    def __init__(self) -> None:
        self._last: dict[str, tuple[Any, Any]] = {}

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
            eps = rec.get(f"eval/{task}/episodes")
            mark = (eps, None) if eps is not None else (None, ret)
            if self._last.get(task) == mark:
                continue
            self._last[task] = mark
            entry = {"return": ret}
            for extra in ("success", "episodes"):
                x = _finite(rec.get(f"eval/{task}/{extra}"))
                if x is not None:
                    entry[extra] = x
            new[task] = entry
        if not new:
            return None
        return Evaluation(int(rec.get("step", 0)), new, _finite(rec.get("eval/avg_return")))


def evaluations_from_file(data: Any) -> list[Evaluation]:
    """Parse ``evaluations.json`` (a list of ``{"step", "tasks", "avg_return"}``)."""
    out = []
    for item in data if isinstance(data, list) else []:
        if not isinstance(item, dict) or not isinstance(item.get("tasks"), dict):
            continue
        tasks = {str(k): {kk: float(vv) for kk, vv in v.items() if _finite(vv) is not None}
                 for k, v in item["tasks"].items() if isinstance(v, dict) and _finite(v.get("return")) is not None}
        out.append(Evaluation(int(item.get("step", 0)), tasks, _finite(item.get("avg_return"))))
    return sorted(out, key=lambda e: e.step)


def schedule_from_file(data: Any) -> list[Segment]:
    """Parse ``curriculum.json`` (``{"schedule": [{"task", "type", "start_step", "end_step", "cycle"}]}``)."""
    items = data.get("schedule") if isinstance(data, dict) else None
    out = []
    for s in items if isinstance(items, list) else []:
        try:
            out.append(Segment(str(s["task"]), str(s.get("type", "default")), int(s["start_step"]),
                               int(s["end_step"]), int(s.get("cycle", 0))))
        except (KeyError, TypeError, ValueError):
            continue
    return out


def _load_edd(run_dir: str) -> tuple[dict[str, list[float]], str]:
    data = _read_json(os.path.join(run_dir, "edd.json"))
    if isinstance(data, dict) and data:
        return {str(k): [float(x) for x in v] for k, v in data.items() if isinstance(v, list) and v}, "edd.json"
    merged: dict[str, list[float]] = {}
    for path in sorted(glob.glob(os.path.join(run_dir, "analysis", "*", "edd.json"))):
        d = _read_json(path)
        if isinstance(d, dict) and d.get("applicable") and d.get("samples"):
            merged.setdefault(str(d["task"]), []).extend(float(x) for x in d["samples"])
    return merged, ("analysis/*/edd.json (dpnet analyze)" if merged else "")


def _load_spectra(run_dir: str) -> list[dict[str, Any]]:
    paths = [os.path.join(run_dir, "spectrum.json"), *sorted(glob.glob(os.path.join(run_dir, "analysis", "*",
                                                                                       "spectrum.json")))]
    out = []
    for p in paths:
        d = _read_json(p)
        if isinstance(d, dict) and isinstance(d.get("d"), list) and isinstance(d.get("frequency"), list):
            out.append(d)
    return out


def load_run(run_dir: str) -> RunData:
    """Read everything the run directory holds (see the module docstring).

    Raises:
        FileNotFoundError: if ``run_dir`` is not a directory.
    """
    if not os.path.isdir(run_dir):
        raise FileNotFoundError(f"{run_dir}: no such run directory")
    tasks, schedule, total = load_tasks_and_schedule(run_dir)
    summary = _read_json(os.path.join(run_dir, "summary.json"))
    metrics = os.path.join(run_dir, "metrics.jsonl")
    records = read_jsonl(metrics) if os.path.isfile(metrics) else []
    name = (summary or {}).get("name") or os.path.basename(os.path.normpath(run_dir))
    run = RunData(run_dir, str(name), tasks, summary, total, records)
    run.schedule, run.schedule_source = schedule, "config.yaml" if schedule else ""
    cur = schedule_from_file(_read_json(os.path.join(run_dir, "curriculum.json")))
    if cur:
        run.schedule, run.schedule_source = cur, "curriculum.json"
    evals = evaluations_from_file(_read_json(os.path.join(run_dir, "evaluations.json")))
    if evals:
        run.evaluations, run.eval_source = evals, "evaluations.json"
    else:
        tracker = EvalTracker()
        run.evaluations = [e for e in (tracker.feed(r) for r in records) if e is not None]
        run.eval_source = "metrics.jsonl (eval/<task>/return)" if run.evaluations else ""
    res = _read_json(os.path.join(run_dir, "results.json"))
    if isinstance(res, dict) and isinstance(res.get("final"), dict):
        run.results, run.results_source = res, "results.json"
    elif run.evaluations:
        final: dict[str, float] = {}
        for ev in run.evaluations:  # each task's latest evaluated return
            final.update({t: v["return"] for t, v in ev.tasks.items()})
        run.results = {"final": final, "R_final": sum(final.values()) / len(final)}
        run.results_source = f"the last evaluation of each task ({run.eval_source})"
    run.edd, run.edd_source = _load_edd(run_dir)
    run.spectra = _load_spectra(run_dir)
    return run


def task_order(runs: list[RunData]) -> list[str]:
    """Task labels across ``runs``: config order first, then any others seen in results or evaluations."""
    order: list[str] = []
    for run in runs:
        names = [t.label for t in run.tasks] + [s.task for s in run.schedule]
        names += list((run.results or {}).get("final", {}))
        names += [t for ev in run.evaluations for t in ev.tasks]
        for n in names:
            if n not in order:
                order.append(n)
    return order
