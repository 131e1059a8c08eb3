"""`dpnet report` on recorded runs: every listed file, PNGs of the expected size, table numbers = the run's JSON.

``make_synthetic_run`` writes a complete, self-consistent run directory (config, metrics, evaluations,
curriculum, results, EDD samples and analyze spectra); the watch tests reuse it. The short real run
(``real_run_dir``) has none of the optional files: the report must say what was not recorded.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from deploy import report_figures as figs
from curricula.results import write_results
from deploy.report import main, write_report
from deploy.report_formats import Segment, evaluations_from_file, results_from_file, schedule_from_file
from learner.analysis.spectrum import action_spectrum
from tests.learner.test_metrics_roundtrip import real_run_dir  # noqa: F401  (session fixture)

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


def make_synthetic_run(run_dir: Path, shift: float = 0.0) -> dict[str, Any]:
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


def assert_png(path: Path, size: tuple[int, int]) -> None:
    """A PNG of exactly ``size`` pixels that is not a single colour."""
    with Image.open(path) as im:
        assert im.format == "PNG"
        assert im.size == size, (path.name, im.size, size)
        colours = im.convert("RGB").getcolors(maxcolors=1 << 20)
        assert colours is not None and len(colours) > 20, path.name


REPORT_FILES = ("report.md", "final_rewards.json", "reward_curves.png", "edd_by_task.png", "edd_by_type.png",
                "edd_stats.json", "action_spectrum.png", "throughput.png")


def test_report_on_a_complete_recorded_run(tmp_path: Path) -> None:
    truth = make_synthetic_run(tmp_path / "run")
    out = tmp_path / "report"
    written = write_report([str(tmp_path / "run")], str(out))
    assert sorted(Path(p).name for p in written) == sorted(REPORT_FILES)
    for png, size, panels in (("reward_curves.png", figs.WIDE, 1), ("edd_by_task.png", figs.WIDE, 1),
                              ("edd_by_type.png", figs.SQUARE, 1), ("action_spectrum.png", figs.SQUARE, 1),
                              ("throughput.png", figs.WIDE, 2)):
        assert_png(out / png, figs.figure_pixels(size, panels))
    assert figs.figure_pixels(figs.WIDE) == (1100, 500)

    table = json.loads((out / "final_rewards.json").read_text())
    res = truth["results"]
    assert [row["task"] for row in table["rows"]] == truth["labels"]
    md = (out / "report.md").read_text()
    for row in table["rows"]:
        assert row["values"] == [res["final"][row["task"]]]
        assert row["forgetting"]["mean"] == pytest.approx(res["forgetting"][row["task"]])
        line = next(l for l in md.splitlines() if l.startswith(f"| {row['task']} |"))
        assert f"| {res['final'][row['task']]:.3f} |" in line
        assert f"{res['forgetting'][row['task']]:.3f}" in line
    assert table["R_final"]["values"] == [res["R_final"]]
    assert f"{res['R_final']:.3f}" in next(l for l in md.splitlines() if "R_final" in l and l.startswith("|"))
    assert "| Room-Random-5x5 | room |" in md and "| Corridor-R2 | corridor |" in md
    assert "not recorded" not in md
    assert res["final"] == {"Room-Random-5x5": 0.4, "Corridor-R2": 0.6, "Room-Dark-5x5": 0.8}  # the synthetic truth

    stats = json.loads((out / "edd_stats.json").read_text())
    room = truth["edd"]["Room-Random-5x5"] + truth["edd"]["Room-Dark-5x5"]
    assert stats["types"]["room"]["n"] == 400
    assert stats["types"]["room"]["median"] == pytest.approx(float(np.median(room)))
    assert stats["tasks"]["Corridor-R2"]["q1"] == pytest.approx(float(np.percentile(truth["edd"]["Corridor-R2"], 25)))
    assert stats["types"]["corridor"]["median"] > stats["types"]["room"]["median"]


def test_report_over_seeds_gives_mean_and_std(tmp_path: Path) -> None:
    truths = [make_synthetic_run(tmp_path / f"seed{i}", shift=0.1 * i) for i in range(3)]
    out = tmp_path / "report"
    write_report([str(tmp_path / f"seed{i}") for i in range(3)], str(out))
    table = json.loads((out / "final_rewards.json").read_text())
    assert table["runs"] == ["seed0", "seed1", "seed2"]
    md = (out / "report.md").read_text()
    for row in table["rows"]:
        vals = [t["results"]["final"][row["task"]] for t in truths]
        assert row["values"] == vals
        assert row["mean"] == pytest.approx(np.mean(vals)) and row["std"] == pytest.approx(np.std(vals))
        line = next(l for l in md.splitlines() if l.startswith(f"| {row['task']} |"))
        assert f"{np.mean(vals):.3f} ± {np.std(vals):.3f}" in line
    r = [t["results"]["R_final"] for t in truths]
    assert table["R_final"]["mean"] == pytest.approx(np.mean(r))
    assert_png(out / "reward_curves.png", figs.figure_pixels(figs.WIDE, 3))  # one panel per run (Fig. 6)


def test_report_cli_on_the_real_run_says_what_was_not_recorded(real_run_dir: Path, tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "real-report"
    assert main([str(real_run_dir), "--out", str(out)]) == 0
    listed = [Path(line).name for line in capsys.readouterr().out.split()]
    assert listed == ["report.md", "final_rewards.json", "reward_curves.png", "throughput.png"]
    assert_png(out / "reward_curves.png", figs.figure_pixels(figs.WIDE))
    assert_png(out / "throughput.png", figs.figure_pixels(figs.WIDE, 2))
    md = (out / "report.md").read_text()
    assert "Final evaluation rewards: not recorded in this run" in md
    assert "EDD samples: not recorded in this run" in md
    assert "Action spectra: not recorded in this run" in md
    summary = json.loads((real_run_dir / "summary.json").read_text())
    ret = summary["episodes"]["train/Room-Random-5x5/return"]
    assert f"| Room-Random-5x5 | {ret:.3f} |" in md
    assert f"| {summary['env_steps']:,} |" in md


def test_report_rejects_a_missing_run_directory(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "deploy.report", str(tmp_path / "nope")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "no such run directory" in proc.stderr


def test_results_and_evaluations_are_read_in_every_shape_the_learner_writes() -> None:
    rows = {"tasks": [{"task": "A", "final": 0.5, "forgetting": 0.1, "forward_transfer": None},
                      {"task": "B", "final": None, "forgetting": None, "forward_transfer": 0.2}], "R_final": 0.5}
    assert results_from_file(rows) == {"final": {"A": 0.5}, "R_final": 0.5, "forgetting": {"A": 0.1},
                                       "forward_transfer": {"B": 0.2}}
    mapping = {"final": {"A": 0.25, "B": 0.75}, "forgetting": {"A": 0.0}}
    assert results_from_file(mapping) == {"final": {"A": 0.25, "B": 0.75}, "R_final": 0.5, "forgetting": {"A": 0.0},
                                          "forward_transfer": {}}
    assert results_from_file({"unrelated": 1}) is None and results_from_file([1]) is None
    learner = [{"step": 10, "round": 0, "tasks": {"A": {"return": 0.5, "success": 1.0, "episodes": 4},
                                                  "B": {"return": None, "success": None, "episodes": 0}},
                "avg_return": 0.5}]
    controller = [{"step": 20, "tasks": {"A": 0.75}, "success": {"A": 0.5}, "episodes": {"A": 2}, "complete": True}]
    (e1,), (e2,) = evaluations_from_file(learner), evaluations_from_file(controller)
    assert (e1.step, e1.tasks, e1.avg_return) == (10, {"A": {"return": 0.5, "success": 1.0, "episodes": 4.0}}, 0.5)
    assert (e2.step, e2.tasks, e2.mean_return()) == (20, {"A": {"return": 0.75, "success": 0.5, "episodes": 2.0}}, 0.75)
    rows = [{"task": "Flat", "type": "walking", "start_step": 0, "end_step": 10, "cycle": 0, "segment": "walk"},
            {"task": "Flat", "type": "walking", "start_step": 10, "end_step": 30, "cycle": 0, "segment": "parkour"},
            {"task": "Gap", "type": "parkour", "start_step": 10, "end_step": 30, "cycle": 0, "segment": "parkour"},
            {"task": "broken"}]
    assert schedule_from_file({"schedule": rows}) == [Segment("walk", "walking", 0, 10, 0, ("Flat",)),
                                                      Segment("parkour", "walking+parkour", 10, 30, 0, ("Flat", "Gap"))]
