"""A tiny real `dpnet run` with evaluation: the final round runs `final_episodes` per task in both modes,
evaluations.json has both modes and standard errors, results.md/results.json the standard error of every
final reward, and the metrics the other mode's returns."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

CONFIG = """
name: eval-modes
seed: 11
tasks:
  - {id: MiniHack-Room-Random-5x5-v0, name: room, type: room}
  - {id: MiniHack-Room-Dark-5x5-v0, name: dark, type: room}
env: {observation: glyph-crop, max_episode_steps: 20}
actors: {count: 2, envs_per_actor: 4, unroll_length: 10}
learner: {batch_size: 4, max_policy_lag: 50, log_every_s: 1}
model: {arch: cnn, channels: [4], hidden: [16]}
curriculum:
  steps_per_task: 400
  evaluation: {episodes: 2, final_episodes: 6, actors: 1}
"""


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_a_short_run_measures_both_modes_with_standard_errors(tmp_path: Path, dpnet_run_to_end) -> None:
    run_dir = dpnet_run_to_end(CONFIG, tmp_path / "run")
    evals = json.loads((run_dir / "evaluations.json").read_text())
    assert [e["step"] for e in evals][0] == 0 and evals[-1]["step"] >= 800 and evals[-1]["final"] is True
    start, final = evals[0], evals[-1]
    assert start["final"] is False and all(v["episodes"] == 2 for v in start["tasks"].values())
    assert final["complete"] is True and final["mode"] == "sampled" and final["other_mode"]["mode"] == "greedy"
    for rec in (start, final):
        n = 6 if rec is final else 2
        for part in (rec, rec["other_mode"]):
            assert {t: v["episodes"] for t, v in part["tasks"].items()} == {"room": n, "dark": n}
            assert set(part["stderr"]) == {"room", "dark"} and all(se >= 0 for se in part["stderr"].values())

    doc = json.loads((run_dir / "results.json").read_text())
    md = (run_dir / "results.md").read_text()
    assert "Final reward (sampled, ± s.e., n)" in md and "Final reward (greedy, ± s.e.)" in md
    for row in doc["tasks"]:
        t = row["task"]
        assert row["final"] == pytest.approx(final["tasks"][t]["return"]) and row["final_n"] == 6
        assert row["final_se"] == pytest.approx(final["stderr"][t])
        assert row["final_other"] == pytest.approx(final["other_mode"]["tasks"][t]["return"])
        line = next(l for l in md.splitlines() if l.startswith(f"| {t} |"))
        assert f"{row['final']:.3f} ± {row['final_se']:.3f} (n=6)" in line
    ses = [r["final_se"] for r in doc["tasks"]]
    assert doc["R_final_se"] == pytest.approx(math.sqrt(sum(s * s for s in ses)) / 2)

    records = [json.loads(l) for l in (run_dir / "metrics.jsonl").read_text().splitlines() if l.strip()]
    last = [r for r in records if "eval/room/return_greedy" in r][-1]
    assert last["eval/room/return_greedy"] == pytest.approx(final["other_mode"]["tasks"]["room"]["return"])
    assert last["eval/room/return"] == pytest.approx(final["tasks"]["room"]["return"])
    assert "eval/dark/success_greedy" in last and "eval/dark/return_se" in last


OUTRUN = """
name: eval-overdue
seed: 3
tasks:
  - {id: MiniHack-Room-Random-5x5-v0, name: room, type: room}
  - {id: MiniHack-Room-Dark-5x5-v0, name: dark, type: room}
env: {observation: glyph-crop, max_episode_steps: 20}
actors: {count: 3, envs_per_actor: 4, unroll_length: 10}
learner: {batch_size: 4, max_policy_lag: 50, log_every_s: 1}
model: {arch: cnn, channels: [4], hidden: [16]}
curriculum:
  steps_per_task: 600
  evaluation: {episodes: 8, final_episodes: 8, every_steps: 100, actors: 1}
"""


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_rounds_due_faster_than_one_evaluator_runs_them_wait_and_complete(tmp_path: Path, dpnet_run_to_end) -> None:
    """Every 100 steps a round of 2 x 8 x 2 episodes is due, while a learner batch is 160 steps: training
    always outruns the evaluators. With the default `overdue: wait` every round that opened completes
    (the ones replaced in the queue are recorded empty, with their reason), and the run still ends."""
    run_dir = dpnet_run_to_end(OUTRUN, tmp_path / "run")
    evals = json.loads((run_dir / "evaluations.json").read_text())
    opened = [e for e in evals if e.get("reason") != "a later evaluation was due before this one could start"]
    assert len(opened) >= 2 and opened[0]["step"] == 0 and evals[-1]["final"] is True
    for e in opened:
        assert e["complete"] is True, e
        assert {t: v["episodes"] for t, v in e["tasks"].items()} == {"room": 8, "dark": 8}
        # each task's episodes come from one version of the policy (an evaluator keeps its job's weights),
        # also in the rounds that run while training goes on
        assert set(e["policy_versions"]) == {"room", "dark"}, e
        assert all(lo == hi for lo, hi in e["policy_versions"].values()), e["policy_versions"]
    skipped = [e for e in evals if e not in opened]
    assert all(v["episodes"] == 0 for e in skipped for v in e["tasks"].values())
    assert [e["step"] for e in evals] == sorted(e["step"] for e in evals)
