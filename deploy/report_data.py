"""Read a run directory back into plain data for ``dpnet report`` and ``dpnet watch``.

A run directory holds ``config.yaml``, ``summary.json``, ``metrics.jsonl`` and, when the learner
recorded them, ``evaluations.json``, ``curriculum.json``, ``results.json``, ``edd.json``, the
outputs of ``dpnet analyze`` (``analysis/<task>/{spectrum,edd}.json``) and of ``dpnet eval-tlr``
(``tlr.json``). Every optional part may be
missing: :func:`load_run` fills what it can from the other parts (the schedule from the config, the
evaluations from ``eval/<task>/...`` metrics) and records where each part came from, or ``""`` when it
was not recorded in this run, so the report can say so.
"""
from __future__ import annotations

import glob
import json
import logging
import os
from dataclasses import dataclass, field
from typing import Any, Optional

from deploy.report_formats import (EvalTracker, Evaluation, Segment, evaluations_from_file, results_from_file,
                                   schedule_from_file)
from learner.run.metrics import read_jsonl

__all__ = ["EvalTracker", "Evaluation", "RunData", "Segment", "TaskInfo", "load_run", "load_tasks_and_schedule",
           "task_order"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TaskInfo:
    """One task of the run's task set, in config order."""

    label: str
    type: str
    env_id: str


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
    config_name: str = ""  # the config's top-level ``name`` ("" without a readable config.yaml)
    tlr: Optional[dict[str, Any]] = None  # ``tlr.json`` of ``dpnet eval-tlr``: {"terrains": {t: {"tlr"}}, "avg_tlr"}

    def task_type(self, label: str) -> str:
        """The configured type of task ``label`` (``"default"`` when unknown)."""
        for t in self.tasks:
            if t.label == label:
                return t.type
        for s in self.schedule:
            if label in s.labels:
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
    types = {t.label: t.type for t in cfg.tasks}
    ctl = Controller(cfg)
    schedule = []
    for seg in ctl.segments:
        kind = types.get(seg.name, "default") if seg.stage is None else str(cfg.curriculum.stages[seg.stage].role)
        schedule.append(Segment(seg.name, kind, seg.start, seg.end, seg.cycle, tuple(seg.labels)))
    return tasks, schedule, ctl.total_steps


def _config_name(run_dir: str) -> str:
    """The top-level ``name`` of the run's ``config.yaml`` (read as plain YAML), "" when there is none."""
    import yaml

    try:
        with open(os.path.join(run_dir, "config.yaml"), encoding="utf-8") as f:
            data = yaml.safe_load(f)
    except (OSError, yaml.YAMLError):
        return ""
    return str(data["name"]) if isinstance(data, dict) and data.get("name") else ""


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


#: The files of a run directory :func:`load_run` reads; one of them makes a directory a run's. A run
#: writes ``config.yaml`` when it starts; a copied result may hold only the others.
RUN_FILES = ("config.yaml", "metrics.jsonl", "summary.json", "results.json", "evaluations.json")


def load_run(run_dir: str) -> RunData:
    """Read everything the run directory holds (see the module docstring).

    Raises:
        FileNotFoundError: if ``run_dir`` is not a directory, or holds none of the files a run writes
            (:data:`RUN_FILES`): a report of such a directory would be an empty table.
    """
    if not os.path.isdir(run_dir):
        raise FileNotFoundError(f"{run_dir}: no such run directory")
    if not any(os.path.isfile(os.path.join(run_dir, name)) for name in RUN_FILES):
        raise FileNotFoundError(f"{run_dir}: not a run directory (it has none of {', '.join(RUN_FILES)})")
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
    raw_results = _read_json(os.path.join(run_dir, "results.json"))
    evals = evaluations_from_file(_read_json(os.path.join(run_dir, "evaluations.json")))
    history = evaluations_from_file((raw_results or {}).get("history") if isinstance(raw_results, dict) else None)
    if evals:
        run.evaluations, run.eval_source = evals, "evaluations.json"
    elif history:
        run.evaluations, run.eval_source = history, "results.json (history)"
    else:
        tracker = EvalTracker()
        run.evaluations = [e for e in (tracker.feed(r) for r in records) if e is not None]
        run.eval_source = "metrics.jsonl (eval/<task>/return)" if run.evaluations else ""
    res = results_from_file(raw_results)
    if res is not None:
        run.results, run.results_source = res, "results.json"
    elif run.evaluations:
        final: dict[str, float] = {}
        for ev in run.evaluations:  # each task's latest evaluated return
            final.update({t: v["return"] for t, v in ev.tasks.items()})
        latest = max(ev.step for ev in run.evaluations)
        run.results = {"final": final, "R_final": sum(final.values()) / len(final), "provisional": True}
        run.results_source = (f"not final (no results.json: the run has not finished): the last evaluation of each "
                              f"task, latest round at step {latest:,} ({run.eval_source})")
    run.edd, run.edd_source = _load_edd(run_dir)
    run.spectra = _load_spectra(run_dir)
    run.config_name = _config_name(run_dir)
    tlr = _read_json(os.path.join(run_dir, "tlr.json"))
    run.tlr = tlr if isinstance(tlr, dict) and isinstance(tlr.get("terrains"), dict) else None
    return run


def task_order(runs: list[RunData]) -> list[str]:
    """Task labels across ``runs``: config order first, then any others seen in results or evaluations."""
    order: list[str] = []
    for run in runs:
        names = [t.label for t in run.tasks] + [x for s in run.schedule for x in s.labels]
        names += list((run.results or {}).get("final", {}))
        names += [t for ev in run.evaluations for t in ev.tasks]
        for n in names:
            if n not in order:
                order.append(n)
    return order
