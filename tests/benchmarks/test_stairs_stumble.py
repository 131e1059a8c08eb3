"""benchmarks/stairs_stumble.py: both arms are the pretrain arm's walking stage alone, apart only in feet_stumble."""
from __future__ import annotations

from pathlib import Path

import yaml

from actors.envs.quadruped.rewards import WALK_REWARD_WEIGHTS
from benchmarks.stairs_stumble import table, walk_config
from curricula.loader import load_config


def test_the_two_arms_differ_only_in_the_stumble_weight(tmp_path: Path) -> None:
    runs = {}
    for arm in ("walk", "walk-stumble"):
        path = tmp_path / f"{arm}.yaml"
        path.write_text(yaml.safe_dump(walk_config(arm, 3, 12_345, -0.5)))
        runs[arm] = load_config(str(path))
    for run in runs.values():
        assert run.seed == 3 and [t.label for t in run.tasks] == ["Flat", "Slope", "Stairs"]
        assert [(st.name, st.steps) for st in run.curriculum.stages] == [("walk", 12_345)]
    assert all(t.env_kwargs.get("reward_weights") is None for t in runs["walk"].tasks)  # the walking defaults
    for task in runs["walk-stumble"].tasks:
        assert task.env_kwargs["reward_weights"] == {**WALK_REWARD_WEIGHTS, "feet_stumble": -0.5}
    assert runs["walk"].model == runs["walk-stumble"].model and runs["walk"].learner == runs["walk-stumble"].learner


def test_the_table_has_a_row_per_run() -> None:
    probe = {"crossed": 0.5, "fell": 0.25, "still_share_median": 0.1, "steps_climbed_max": 3.0}
    rec = {"name": "walk-stumble-s2", "tlr": {"flat": 10.0, "slope": 6.0, "stairs": 0.0},
           "stairs_crossed": {"1": 0.32, "2": None}, "probe": {"flat": probe, "stairs-up": probe, "stairs-down": probe},
           "flat_front_apex_cm": 4.44, "terrain_level": {"Flat": 3.4, "Slope": None, "Stairs": 1.07}}
    row = table([rec]).splitlines()[-1]
    assert row == "| walk-stumble-s2 | 10 / 6 / 0 | 32% / - | 50%, 25%, 10% | 50%, 25% | 4.4 cm | 3.40 / - / 1.07 |"
