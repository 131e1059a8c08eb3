"""Shared fixtures of the deploy tests: a synthetic run directory and a PNG check.

``make_synthetic_run`` writes a complete, self-consistent run directory (config, metrics, evaluations,
curriculum, results, EDD samples and analyze spectra) whose numbers the report and the dashboard must
reproduce; ``assert_png`` checks a figure's size and that it is not blank; ``dpnet_popen`` starts
``dpnet run ARGS`` in the background.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest
from PIL import Image

from curricula.results import write_results
from learner.analysis.spectrum import action_spectrum

TASKS = (("MiniHack-Room-Random-5x5-v0", "Room-Random-5x5", "room"),
         ("MiniHack-Corridor-R2-v0", "Corridor-R2", "corridor"),
         ("MiniHack-Room-Dark-5x5-v0", "Room-Dark-5x5", "room"))
STEPS_PER_TASK = 1000


def _config() -> str:
    tasks = "\n".join(f"  - id: {env_id}\n    type: {kind}" for env_id, _, kind in TASKS)
    return (f"name: synth\nseed: 1\ntasks:\n{tasks}\nmodel:\n  arch: cnn\n"
            f"curriculum:\n  steps_per_task: {STEPS_PER_TASK}\n")


def eval_return(task_index: int, step: int, shift: float) -> float:
    """A task improves while trained and is partly forgotten afterwards (deterministic)."""
    start = task_index * STEPS_PER_TASK
    if step <= start:
        return round(-0.5 + shift, 4)
    trained = min(step - start, STEPS_PER_TASK) / STEPS_PER_TASK
    after = max(0, step - start - STEPS_PER_TASK) / STEPS_PER_TASK
    return round(-0.5 + 1.3 * trained - 0.2 * after + shift, 4)


def _make_synthetic_run(run_dir: Path, shift: float = 0.0) -> dict[str, Any]:
    """Write a complete run directory; returns the numbers the report must reproduce."""
    (run_dir / "analysis").mkdir(parents=True)
    (run_dir / "config.yaml").write_text(_config())
    total = STEPS_PER_TASK * len(TASKS)
    labels = [label for _, label, _ in TASKS]
    evals = [{"step": s, "tasks": {t: {"return": eval_return(i, s, shift), "success": 0.5, "episodes": 10}
                                   for i, t in enumerate(labels)}} for s in range(500, total + 1, 500)]
    for e in evals:
        e["avg_return"] = float(np.mean([v["return"] for v in e["tasks"].values()]))
    t0, lines = 1_700_000_000.0, []
    for step in range(250, total + 1, 250):
        k = min((step - 1) // STEPS_PER_TASK, len(TASKS) - 1)
        rec: dict[str, Any] = {"step": step, "time": t0 + step / 500, "perf/sps": 500.0 + step % 7,
                               "perf/avg_sps": 500.0, "perf/learner_samples_per_s": 480.0,
                               "perf/policy_lag_mean": 1.5, "perf/policy_lag_max": 4.0, "perf/updates": step // 40,
                               "loss/pg": 0.1, "loss/baseline": 0.2, "loss/entropy": -0.03, "loss/total": 0.27,
                               "grad/norm": 1.5, "actors/alive": 2, "actors/restarts": 1, "protocol/received": step // 40,
                               "protocol/dropped_lag": 0, "protocol/rejected": 0, "curriculum/task": labels[k],
                               "curriculum/task_index": k, "curriculum/cycle": 0, "curriculum/progress": step / total,
                               "curriculum/task_progress": (step - k * STEPS_PER_TASK) / STEPS_PER_TASK}
        for i in range(k + 1):
            rec[f"train/{labels[i]}/return"] = eval_return(i, step, shift) - 0.05
        lines.append(json.dumps(rec))
    (run_dir / "metrics.jsonl").write_text("\n".join(lines) + "\n")
    (run_dir / "evaluations.json").write_text(json.dumps(evals))
    schedule = [{"task": t, "type": kind, "start_step": i * STEPS_PER_TASK, "end_step": (i + 1) * STEPS_PER_TASK,
                 "cycle": 0} for i, (_, t, kind) in enumerate(TASKS)]
    (run_dir / "curriculum.json").write_text(json.dumps({"schedule": schedule}))
    # results.json as the learner writes it (curricula.results: rows per task, history and schedule)
    write_results(str(run_dir), evals, {t: [(i * STEPS_PER_TASK, (i + 1) * STEPS_PER_TASK)]
                                        for i, t in enumerate(labels)}, labels)
    doc = json.loads((run_dir / "results.json").read_text())
    results = {"final": {r["task"]: r["final"] for r in doc["tasks"]}, "R_final": doc["R_final"],
               "forgetting": {r["task"]: r["forgetting"] for r in doc["tasks"]}}
    rng = np.random.default_rng(7)
    edd = {t: (rng.normal(4.0 if kind == "room" else 5.5, 0.4, 200)).tolist() for _, t, kind in TASKS}
    (run_dir / "edd.json").write_text(json.dumps(edd))
    for i, (env_id, t, kind) in enumerate(TASKS[:2]):
        sp = action_spectrum(rng.random((4, 8, 100)), n=100)
        (run_dir / "analysis" / t).mkdir()
        (run_dir / "analysis" / t / "spectrum.json").write_text(json.dumps(
            {"task": t, "type": kind, "env_id": env_id, "n": 100, "frequency_unit": "cycles/step",
             "frequency": np.fft.rfftfreq(100).tolist(), "d": sp.d.tolist()}))
    (run_dir / "summary.json").write_text(json.dumps(
        {"run_id": "synth0001", "name": "synth", "state": "finished", "env_steps": total, "updates": total // 40,
         "wall_s": total / 500, "run_dir": str(run_dir), "checkpoint": None, "episodes": {}}))
    return {"results": results, "evaluations": evals, "labels": labels, "edd": edd}


def _assert_png(path: Path, size: tuple[int, int]) -> None:
    """A PNG of exactly ``size`` pixels that is not a single colour."""
    with Image.open(path) as im:
        assert im.format == "PNG"
        assert im.size == size, (path.name, im.size, size)
        colours = im.convert("RGB").getcolors(maxcolors=1 << 20)
        assert colours is not None and len(colours) > 20, path.name


@pytest.fixture
def make_synthetic_run() -> Callable[..., dict[str, Any]]:
    """The synthetic run-directory writer (see the module docstring)."""
    return _make_synthetic_run


@pytest.fixture
def assert_png() -> Callable[[Path, tuple[int, int]], None]:
    """The PNG check (see the module docstring)."""
    return _assert_png


def _dpnet_popen(*args: str) -> subprocess.Popen:
    """``dpnet run ARGS`` in the background, stdout and stderr together in ``proc.stdout`` (text)."""
    return subprocess.Popen([sys.executable, "-m", "deploy.cli", "run", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


@pytest.fixture
def dpnet_popen() -> Callable[..., subprocess.Popen]:
    """The background ``dpnet run`` (see :func:`_dpnet_popen`)."""
    return _dpnet_popen
