"""`dpnet report` on recorded runs: every listed file, PNGs of the expected size, table numbers = the run's JSON.

``make_synthetic_run`` (tests/deploy/conftest.py) writes a complete, self-consistent run directory (config,
metrics, evaluations, curriculum, results, EDD samples and analyze spectra). The short real run
(``real_run_dir``) has none of the optional files: the report must say what was not recorded.
"""
from __future__ import annotations


import json
import subprocess
import sys
from pathlib import Path
from typing import Callable

import numpy as np
import pytest

from deploy import report_figures as figs
from deploy.report import main, write_report
from deploy.report_formats import Segment, evaluations_from_file, results_from_file, schedule_from_file

REPORT_FILES = ("report.md", "final_rewards.json", "reward_curves.png", "edd_by_task.png", "edd_by_type.png",
                "edd_stats.json", "action_spectrum.png", "throughput.png")


def test_report_on_a_complete_recorded_run(tmp_path: Path, make_synthetic_run: Callable, assert_png: Callable) -> None:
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


def test_report_over_seeds_gives_mean_and_std(tmp_path: Path, make_synthetic_run: Callable, assert_png: Callable) -> None:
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
        assert f"{np.mean(vals):.3f} ± {np.std(vals):.3f} (n=3)" in line and row["n"] == 3
    r = [t["results"]["R_final"] for t in truths]
    assert table["R_final"]["mean"] == pytest.approx(np.mean(r)) and table["R_final"]["std"] == pytest.approx(np.std(r))
    assert len(set(r)) == 3 and table["R_final"]["n"] == 3 and table["std_ddof"] == 0
    line = next(l for l in md.splitlines() if l.startswith("| **R_final**"))
    assert line.rstrip(" |").endswith(f"{np.mean(r):.3f} ± {np.std(r):.3f} (n=3)")
    assert "population standard deviation (ddof 0" in md  # the convention is stated
    assert_png(out / "reward_curves.png", figs.figure_pixels(figs.WIDE, 3))  # one panel per run (Fig. 6)


def test_report_cli_on_the_real_run_says_what_was_not_recorded(real_run_dir: Path, tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str], assert_png: Callable) -> None:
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
    rows = {"tasks": [{"task": "A", "final": 0.5, "final_se": 0.02, "forgetting": 0.1, "forgetting_after": -0.05,
                       "forward_transfer": None},
                      {"task": "B", "final": None, "forgetting": None, "forward_transfer": 0.2}], "R_final": 0.5,
            "R_final_se": 0.02}
    no_other = {"mode": None, "other_mode": None, "final_other": {}, "final_other_se": {}, "R_final_other": None,
                "R_final_other_se": None}
    assert results_from_file(rows) == {"final": {"A": 0.5}, "R_final": 0.5, "forgetting": {"A": 0.1},
                                       "forgetting_after": {"A": -0.05}, "forward_transfer": {"B": 0.2},
                                       "final_se": {"A": 0.02}, "R_final_se": 0.02, **no_other}
    mapping = {"final": {"A": 0.25, "B": 0.75}, "forgetting": {"A": 0.0}}
    assert results_from_file(mapping) == {"final": {"A": 0.25, "B": 0.75}, "R_final": 0.5, "forgetting": {"A": 0.0},
                                          "forgetting_after": {}, "forward_transfer": {}, "final_se": {},
                                          "R_final_se": None, **no_other}
    rows["tasks"][0].update(final_other=0.75, final_other_se=0.03)
    rows.update(mode="greedy", other_mode="sampled", R_final_other=0.75, R_final_other_se=0.03)
    got = results_from_file(rows)
    assert (got["mode"], got["other_mode"], got["final_other"], got["final_other_se"], got["R_final_other"],
            got["R_final_other_se"]) == ("greedy", "sampled", {"A": 0.75}, {"A": 0.03}, 0.75, 0.03)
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


def test_report_rejects_a_directory_that_holds_no_run(tmp_path: Path) -> None:
    """An empty or unrelated directory is an error naming it, not an empty report written into it."""
    other = tmp_path / "not-a-run"
    other.mkdir()
    (other / "notes.txt").write_text("hello")
    proc = subprocess.run([sys.executable, "-m", "deploy.report", str(other)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert f"{other}: not a run directory" in proc.stderr and "config.yaml" in proc.stderr
    assert not (other / "report").exists()


def test_task_order_lists_a_stages_tasks_not_the_stage() -> None:
    """A joint stage's schedule rows name the stage; the reward table's rows are its tasks."""
    from deploy.report_data import RunData, TaskInfo, task_order
    from deploy.report_formats import schedule_from_file

    rows = [{"task": t, "type": "room", "start_step": 0, "end_step": 800, "cycle": 0, "segment": "joint",
             "share": 0.5} for t in ("A", "B")]
    rows.append({"task": "C", "type": "corridor", "start_step": 800, "end_step": 900, "cycle": 0})
    schedule = schedule_from_file({"schedule": rows})
    assert [(s.task, s.tasks) for s in schedule] == [("joint", ("A", "B")), ("C", ("C",))]
    copied = RunData("r1", "r1", [], None, None, [])  # a copied result: no config.yaml, the schedule only
    copied.schedule = schedule
    assert task_order([copied]) == ["A", "B", "C"]
    configured = RunData("r2", "r2", [TaskInfo("B", "room", "x"), TaskInfo("D", "room", "y")], None, None, [])
    configured.schedule = schedule
    assert task_order([configured, copied]) == ["B", "D", "A", "C"]
