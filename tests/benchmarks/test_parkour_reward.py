"""benchmarks/parkour_reward.py: every variant continues from the walking run's stage-boundary checkpoint,
with its own weights on the parkour tasks only, and a second invocation trains nothing again."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from actors.envs.quadruped.rewards import PARKOUR_REWARD_WEIGHTS
from benchmarks.parkour_reward import PARKOUR_TASKS, VARIANTS, screen_config
from curricula.loader import load_config

pytestmark = pytest.mark.timeout(400)


def test_the_screen_config_is_valid_and_weights_only_the_parkour_tasks(tmp_path: Path) -> None:
    cfg = screen_config(3000, 2000, VARIANTS["walk-penalties"])
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    run = load_config(str(path))
    assert [st.name for st in run.curriculum.stages] == ["walk", "parkour"]
    assert [st.steps for st in run.curriculum.stages] == [3000, 2000]
    for task in run.tasks:
        weights = task.env_kwargs.get("reward_weights")
        if task.label in PARKOUR_TASKS:
            assert weights == VARIANTS["walk-penalties"]
        else:
            assert weights is None
    changed = {k for k, v in VARIANTS["walk-penalties"].items() if PARKOUR_REWARD_WEIGHTS[k] != v}
    assert changed == {"collision", "action_rate"}
    # Extreme Parkour's weights as screened: all of them but feet_stumble, implemented after the screen
    assert VARIANTS["ep"] == {k: v for k, v in PARKOUR_REWARD_WEIGHTS.items() if k != "feet_stumble"}
    assert run.learner.minibatches == 4  # pinned: the screen ran with it, whatever the pretrain arm has now

    walk = screen_config(3000, 2000, VARIANTS["ep"], minibatches=1, walk_only=True)
    path.write_text(yaml.safe_dump(walk, sort_keys=False))
    run = load_config(str(path))
    assert [st.name for st in run.curriculum.stages] == ["walk"] and run.learner.minibatches == 1
    assert {t.label for t in run.tasks} == {"Flat", "Slope", "Stairs"}


def test_variants_continue_from_the_boundary_checkpoint_and_are_not_rerun(tmp_path: Path) -> None:
    out = tmp_path / "screen"
    argv = [sys.executable, "benchmarks/parkour_reward.py", "--tiny", "--walk-steps", "1500", "--parkour-steps",
            "3600", "--walk-minibatches", "1", "--summary-steps", "1800", "--agents", "10", "--eval-max-steps",
            "20", "--out", str(out)]
    root = Path(__file__).resolve().parents[2]
    proc = subprocess.run(argv, cwd=root, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=360)
    assert proc.returncode == 0, proc.stdout[-4000:]
    boundary = json.loads((out / "boundary.json").read_text())
    assert 1500 <= boundary["checkpoint_step"] < 1500 + 3600
    assert boundary["parkour_weights"] is None and set(boundary["tlr"]) >= {"flat", "gap", "tilted_ramp"}
    walk = json.loads((out / "walk-mb1.json").read_text())
    assert walk["checkpoint_step"] >= 1500 and "Flat" in walk["training"]
    assert set(walk["training"]) <= {"Flat", "Slope", "Stairs"}  # the tasks that played episodes
    runs = out / "runs"
    for name in VARIANTS:
        rec = json.loads((out / f"{name}.json").read_text())
        assert rec["checkpoint_step"] >= 1500 + 3600  # trained through the parkour stage
        assert rec["parkour_weights"] == VARIANTS[name]
        # the summary covers the tasks that played episodes in its last 1,800 steps: parkour ones only
        assert rec["parkour_speed"] == 0.8 and rec["training"] and set(rec["training"]) <= set(PARKOUR_TASKS)
        cfg = yaml.safe_load((runs / name / "config.yaml").read_text())
        for task in cfg["tasks"]:
            if task["name"] in PARKOUR_TASKS:
                assert task["env_kwargs"]["reward_weights"] == VARIANTS[name]
    # the resumed variant's history is the walking run's up to the boundary: it went on from that checkpoint
    def walking_records(name: str) -> list[dict]:
        lines = (runs / name / "metrics.jsonl").read_text().splitlines()
        return [r for r in map(json.loads, lines) if r["step"] < boundary["checkpoint_step"]]

    assert walking_records("walk-penalties") == walking_records("ep") != []
    resumed = (runs / "walk-penalties" / "logs").glob("*.log")
    assert any("resum" in p.read_text(errors="replace").lower() for p in resumed)
    table = (out / "table.md").read_text()
    assert all(f"| {name} (step" in table for name in ("boundary", *VARIANTS, "walk-mb1"))

    mtimes = {p: os.path.getmtime(p) for p in runs.glob("*/checkpoints/latest.pt")}
    proc = subprocess.run(argv, cwd=root, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-4000:]
    assert {p: os.path.getmtime(p) for p in runs.glob("*/checkpoints/latest.pt")} == mtimes  # nothing retrained


def test_the_summary_counts_a_task_whose_episodes_grew_since_the_window_opened(tmp_path: Path) -> None:
    from benchmarks.parkour_reward import parkour_summary

    def rec(step: int, **episodes: int) -> dict:
        r = {"step": step}
        for task, n in episodes.items():
            r |= {f"train/{task}/episodes": n, f"train/{task}/return": 1.0, f"train/{task}/length": 5.0}
        return r

    run = tmp_path / "run"
    run.mkdir()
    # a window (the last 500 steps before the newest record up to 5,000: 4,000-4,500) holding one record: Gap
    # played 3 episodes in it, Climb
    # none since step 2,000 (its figures are an earlier stage's), Hurdle its first ones, Flat none at all
    recs = [rec(2000, Gap=4, Climb=7, Flat=2), rec(3500, Gap=5, Climb=7, Flat=2), rec(4500, Gap=8, Climb=7, Hurdle=2),
            rec(9000, Gap=20)]
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    out = parkour_summary(str(run), 500, until=5000)
    assert set(out) == {"Gap", "Hurdle"} and out["Gap"]["records"] == 1 and out["Gap"]["return"] == 1.0
