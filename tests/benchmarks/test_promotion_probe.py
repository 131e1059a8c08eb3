"""benchmarks/promotion_probe.py: the training command ranges rebuilt from logged maxima against ranges worked
out by hand, the run's settings read from its config, and one episode of real MuJoCo robots whose outcome
is known (a robot holding its pose is neither promoted nor counted as crossing)."""
from __future__ import annotations

import numpy as np
import pytest

from actors.envs.quadruped.commands import CommandConfig
from actors.envs.quadruped.curriculum import CommandCurriculum
from benchmarks.promotion_probe import episode, run_settings, training_ranges

START = CommandConfig(lin_vel_x=(0.0, 1.0), lin_vel_y=(0.0, 0.0), yaw_rate=(0.0, 0.0))


def test_ranges_widen_both_ends_by_the_counted_steps_within_the_limits() -> None:
    cur = CommandCurriculum(step=0.1)
    last = {"curriculum/lin_vel_y_max/Flat": 0.3, "curriculum/yaw_rate_max/Flat": 0.2}
    r = training_ranges(START, cur, last, "Flat")
    # three linear widenings: x's low end moves to -0.3, its high end is at the 1.0 limit already
    assert r.lin_vel_x == pytest.approx((-0.3, 1.0))
    assert r.lin_vel_y == pytest.approx((-0.3, 0.3))
    assert r.yaw_rate == pytest.approx((-0.2, 0.2))
    assert r.resample_s == START.resample_s  # the rest of the config is kept


def test_window_averaged_maxima_round_to_the_nearest_widening_and_saturate_at_the_limits() -> None:
    cur = CommandCurriculum(step=0.1, limits={"lin_vel_x": (-0.5, 1.0), "lin_vel_y": (-0.25, 0.25),
                                              "yaw_rate": (-1.0, 1.0)})
    last = {"curriculum/lin_vel_y_max/Stairs": 0.0, "curriculum/yaw_rate_max/Stairs": 0.412}
    r = training_ranges(START, cur, last, "Stairs")
    assert r.lin_vel_x == pytest.approx((0.0, 1.0)) and r.lin_vel_y == pytest.approx((0.0, 0.0))
    assert r.yaw_rate == pytest.approx((-0.4, 0.4))  # 0.412 is an average of 0.4 and 0.5 records
    r = training_ranges(START, cur, {"curriculum/lin_vel_y_max/S": 0.7, "curriculum/yaw_rate_max/S": 0.0}, "S")
    assert r.lin_vel_x == pytest.approx((-0.5, 1.0)) and r.lin_vel_y == pytest.approx((-0.25, 0.25))


def test_a_task_without_logged_maxima_is_named_in_the_error() -> None:
    with pytest.raises(KeyError, match="curriculum/lin_vel_y_max/Gap"):
        training_ranges(START, CommandCurriculum(), {"curriculum/yaw_rate_max/Gap": 0.0}, "Gap")


def test_run_settings_merge_the_task_kwargs_over_the_env_kwargs(tmp_path) -> None:
    (tmp_path / "config.yaml").write_text(
        "name: t\ntasks:\n"
        "  - {id: dpnet/Go1-Flat-v0, name: Flat, type: walking}\n"
        "  - {id: dpnet/Go1-Stairs-v0, name: Stairs, type: walking,\n"
        "     env_kwargs: {command_curriculum: {step: 0.2}}}\n"
        "env:\n  observation: proprio-scandots\n  env_kwargs:\n"
        "    commands: {lin_vel_x: [0.0, 1.0], lin_vel_y: [0.0, 0.0], yaw_rate: [0.0, 0.0]}\n"
        "    command_curriculum: {step: 0.1}\n"
        "curriculum:\n  stages:\n    - {name: s, steps: 1000, tasks: [{task: Flat}, {task: Stairs}]}\n")
    start, cur = run_settings(str(tmp_path), "Stairs")
    assert start.lin_vel_x == (0.0, 1.0) and start.yaw_rate == (0.0, 0.0)
    assert cur.step == 0.2
    assert run_settings(str(tmp_path), "Flat")[1].step == 0.1
    with pytest.raises(ValueError, match="no task labelled 'Slope'"):
        run_settings(str(tmp_path), "Slope")


def test_a_robot_holding_its_pose_is_neither_promoted_nor_crossing() -> None:
    from actors.envs.quadruped import QuadrupedConfig

    def still(obs: np.ndarray) -> np.ndarray:
        return np.zeros((obs.shape[0], 12), dtype=np.float32)

    cfg = QuadrupedConfig(privileged_obs=True, episode_length_s=0.6)
    r = episode(still, cfg, "stairs", 3, agents=2, seed=0, fixed=(1.0, 0.0, 0.0), levels=10)
    assert r == {"promoted": 0.0, "crossed_75": 0.0, "fell": 0.0, "progress_mean": pytest.approx(0.0, abs=0.02),
                 "command_speed_mean": pytest.approx(1.0)}
