"""What ``dpnet watch`` knows about a run: metric records, evaluations and STATUS replies folded into one state.

The state is plain data updated by :meth:`WatchState.feed` (a metrics record), :meth:`add_evaluation`
and :meth:`apply_status` (the learner's STATUS reply); the renderers in :mod:`deploy.watch_render`
only read it. It is the same whether the records come from the metrics socket or from a run
directory's ``metrics.jsonl``.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from typing import Any, Mapping, Optional

from deploy.report_data import TaskInfo, load_tasks_and_schedule
from deploy.report_formats import EvalTracker, Evaluation, Segment

LOSS_KEYS = ("pg", "baseline", "entropy", "ewc", "total")


@dataclass
class TaskRow:
    """One task's row of the dashboard."""

    label: str
    type: str = "default"
    train_return: Optional[float] = None
    train_success: Optional[float] = None
    edd: Optional[float] = None  # latest mean effective decision depth (``dpnet/<task>/edd``)
    evals: list[tuple[int, float, Optional[float]]] = field(default_factory=list)  # (step, return, success)

    @property
    def last_eval(self) -> Optional[float]:
        """The latest evaluation return."""
        return self.evals[-1][1] if self.evals else None

    @property
    def delta(self) -> Optional[float]:
        """Change of the evaluation return since the previous evaluation (negative: forgetting)."""
        return self.evals[-1][1] - self.evals[-2][1] if len(self.evals) >= 2 else None

    @property
    def best(self) -> Optional[float]:
        """The best evaluation return so far."""
        return max(e[1] for e in self.evals) if self.evals else None


def _num(v: Any) -> Optional[float]:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    return float(v) if math.isfinite(v) else None


class WatchState:
    """The dashboard's state (see the module docstring)."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.reset()
        self.learner_error = ""

    def reset(self) -> None:
        """Forget the current run (a new run started on the learner)."""
        self.name, self.run_id, self.state_text = "", "", "waiting for metrics"
        self.total_steps: Optional[int] = None
        self.schedule: list[Segment] = []
        self.tasks: dict[str, TaskRow] = {}
        self.latest: dict[str, Any] = {}
        self.records = 0
        self.updated = 0.0  # wall-clock time of the latest record's arrival
        self.finished = False
        self.evals: list[Evaluation] = []
        self.tracker: Optional[EvalTracker] = EvalTracker()
        self._config_dir = ""

    # -- inputs ------------------------------------------------------------------------------------
    def set_run_info(self, tasks: list[TaskInfo], schedule: list[Segment], total_steps: Optional[int]) -> None:
        """Tasks in config order, the curriculum schedule and the budget (from the run's config)."""
        for t in tasks:
            self._row(t.label).type = t.type
        self.schedule = list(schedule)
        if total_steps:
            self.total_steps = int(total_steps)

    def load_config_from(self, run_dir: str) -> None:
        """Read tasks and schedule from ``run_dir/config.yaml`` once (skipped when unreadable)."""
        if run_dir and run_dir != self._config_dir and os.path.isfile(os.path.join(run_dir, "config.yaml")):
            self._config_dir = run_dir
            self.set_run_info(*load_tasks_and_schedule(run_dir))

    def _row(self, label: str) -> TaskRow:
        if label not in self.tasks:
            self.tasks[label] = TaskRow(label)
        return self.tasks[label]

    def feed(self, rec: Mapping[str, Any]) -> Optional[Evaluation]:
        """Fold one metrics record in; returns the new evaluation it carried, if any."""
        step = int(rec.get("step", 0))
        if self.records and step < int(self.latest.get("step", 0)):
            self.reset()  # the step count went back: a new run
        self.records += 1
        self.updated = time.time()
        self.latest.update(rec)
        self.latest["step"] = step
        self.state_text = "finished" if self.finished else "running"
        for key, value in rec.items():
            parts = key.split("/")
            if len(parts) == 3 and parts[0] == "train" and parts[2] in ("return", "success"):
                setattr(self._row(parts[1]), f"train_{parts[2]}", _num(value))
            elif len(parts) == 3 and parts[0] == "dpnet" and parts[2] == "edd":
                self._row(parts[1]).edd = _num(value)
        task = rec.get("curriculum/task")
        if isinstance(task, str):
            self._row(task)
        ev = self.tracker.feed(dict(rec)) if self.tracker is not None else None
        if ev is not None:
            self.add_evaluation(ev)
        return ev

    def add_evaluation(self, ev: Evaluation) -> None:
        """Record an evaluation (from the metrics or from ``evaluations.json``)."""
        self.evals.append(ev)
        for task, v in ev.tasks.items():
            row = self._row(task)
            if row.evals and row.evals[-1][0] == ev.step and row.evals[-1][1] == v["return"]:
                continue
            row.evals.append((ev.step, float(v["return"]), v.get("success")))

    def apply_status(self, meta: Mapping[str, Any]) -> None:
        """Fold in a STATUS reply of the learner (run name, budget, curriculum, actors)."""
        self.learner_error = ""
        cur = meta.get("current")
        if not cur:
            done = {f.get("run_id"): f.get("state") for f in meta.get("finished", [])}
            if self.run_id and self.run_id in done:
                self.finished, self.state_text = True, str(done[self.run_id])
            elif not self.records:
                self.state_text = "learner idle: no run"
            return
        if self.run_id and cur.get("run_id") != self.run_id:
            self.reset()
        self.run_id, self.name = str(cur.get("run_id", "")), str(cur.get("name", ""))
        self.total_steps = int(cur["total_steps"]) if cur.get("total_steps") else self.total_steps
        self.load_config_from(str(cur.get("run_dir") or ""))
        if not self.records:  # nothing on the socket yet: show the status numbers
            self.latest.update({k: v for k, v in cur.items() if k.startswith("curriculum/")})
            self.latest["step"] = int(cur.get("env_steps", 0))
            self.latest.setdefault("perf/avg_sps", cur.get("sps"))
            actors = meta.get("actors") or []
            self.latest["actors/alive"] = sum(1 for a in actors if a.get("alive"))
            self.latest["actors/restarts"] = sum(int(a.get("incarnation", 0)) for a in actors)
            self.state_text = "running"

    def mark_finished(self, state: str = "finished") -> None:
        """The run ended (its ``summary.json`` exists)."""
        self.finished, self.state_text = True, state

    # -- derived values ----------------------------------------------------------------------------
    def value(self, key: str) -> Optional[float]:
        """The latest numeric value of ``key``."""
        return _num(self.latest.get(key))

    @property
    def step(self) -> int:
        """Env steps of the latest record."""
        return int(self.latest.get("step", 0))

    @property
    def progress(self) -> Optional[float]:
        """Fraction of the curriculum done."""
        p = self.value("curriculum/progress")
        if p is None and self.total_steps:
            p = min(1.0, self.step / self.total_steps)
        return p

    @property
    def budget(self) -> Optional[int]:
        """The run's total env steps (config or STATUS; else extrapolated from progress)."""
        if self.total_steps:
            return self.total_steps
        p = self.value("curriculum/progress")
        return int(round(self.step / p)) if p and p > 0 else None

    @property
    def eta_s(self) -> Optional[float]:
        """Seconds to the end of the curriculum at the average rate so far."""
        if self.finished:
            return 0.0
        total, rate = self.budget, self.value("perf/avg_sps")
        if not total or not rate or rate <= 0:
            return None
        return max(0.0, (total - self.step) / rate)

    @property
    def stages(self) -> int:
        """Number of curriculum segments (tasks x cycles) when known, else 0."""
        return len(self.schedule)

    def task_order(self) -> list[TaskRow]:
        """Rows in config order (tasks first seen in the metrics after them)."""
        return list(self.tasks.values())

    def avg_eval(self) -> Optional[float]:
        """The latest ``eval/avg_return``, else the mean of each task's latest evaluation return."""
        if self.evals and self.evals[-1].avg_return is not None:
            return self.evals[-1].avg_return
        vals = [r.last_eval for r in self.tasks.values() if r.last_eval is not None]
        return sum(vals) / len(vals) if vals else None
