"""The four quick locomotion arms of benchmarks/locomotion_compare.py load, validate and share a budget."""
from __future__ import annotations

import os

import pytest

from curricula.loader import load_config

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
ARMS = ("progressive", "parallel", "pretrain", "dpnet-parallel")


@pytest.mark.parametrize("arm", ARMS)
def test_arm_loads(arm: str) -> None:
    from actors.envs.quadruped.env import split_env_kwargs

    run = load_config(os.path.join(ROOT, "curricula", f"locomotion-{arm}-quick.yaml"))
    assert sum(s.steps for s in run.curriculum.stages) == 6_000_000  # the same total for every arm
    for stage in run.curriculum.stages:  # 2 actors: rotate where a stage has more tasks than actors
        assert len(stage.tasks) <= run.actors.count or stage.rotate_every_steps
    for t in run.tasks:
        env_args, _ = split_env_kwargs({**run.env.env_kwargs, **t.env_kwargs})
        assert env_args["terrain_curriculum"] is True
    labels = {t.task for s in run.curriculum.stages for t in s.tasks}
    assert {"Flat", "Slope", "Stairs", "Gap", "Climb", "Hurdle", "TiltedRamp"} <= labels


def test_progressive_arm_grows_with_ewc_in_stage_two() -> None:
    run = load_config(os.path.join(ROOT, "curricula", "locomotion-progressive-quick.yaml"))
    stages = run.curriculum.stages
    assert [s.role for s in stages] == ["atomic", "atomic", "compositional", "compositional"]
    assert stages[2].grow == "dpnet" and stages[2].regularize and stages[2].weight_decay


def test_the_baselines_train_the_progressive_arms_stage_one_network() -> None:
    """Parallel and Pretrain differ from progressive in schedule only: the same model block as its stage 1
    (a plain MLP on the raw observation never learned to walk here, so a different network would compare
    inputs, not schedules), and neither grows."""
    import yaml

    def block(arm: str) -> dict:
        with open(os.path.join(ROOT, "curricula", f"locomotion-{arm}-quick.yaml"), encoding="utf-8") as f:
            return yaml.safe_load(f)["model"]

    progressive = block("progressive")
    assert progressive["span"] == 0 and progressive["encoders"]
    for arm in ("parallel", "pretrain"):
        assert block(arm) == progressive, arm
        run = load_config(os.path.join(ROOT, "curricula", f"locomotion-{arm}-quick.yaml"))
        assert not any(s.grow for s in run.curriculum.stages), arm
        assert run.curriculum.regularizer.kind == "none", arm
