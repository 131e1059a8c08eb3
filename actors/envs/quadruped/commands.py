"""Velocity commands: random walking commands and waypoint steering on parkour tiles.

Walking (legged_gym's command ranges, without its heading mode since the paper samples angular velocity
directly): ``vx, vy, yaw_rate ~ U(-1, 1)`` m/s, m/s, rad/s, resampled every ``resample_s`` seconds (10 s as
legged_gym); linear commands shorter than 0.2 m/s are zeroed (legged_gym), so standing still is practised.

Parkour (Extreme Parkour): a forward speed ``~ U(0.3, 0.8)`` m/s drawn per episode; the yaw-rate command
steers towards the current waypoint as legged_gym's heading command does,
``clip(0.5 * wrap(heading_to_goal - yaw), -1, 1)``. A waypoint is reached within 0.2 m (Extreme
Parkour's ``next_goal_threshold``) or once the robot is past it along x, which keeps a robot that passed a
waypoint slightly off to one side from being steered back.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .frames import wrap_to_pi


@dataclass(frozen=True)
class CommandConfig:
    """Ranges and timing of the commands (see the module docstring)."""

    lin_vel_x: tuple[float, float] = (-1.0, 1.0)
    lin_vel_y: tuple[float, float] = (-1.0, 1.0)
    yaw_rate: tuple[float, float] = (-1.0, 1.0)
    resample_s: float = 10.0
    min_lin_norm: float = 0.2
    parkour_speed: tuple[float, float] = (0.3, 0.8)
    heading_gain: float = 0.5
    max_yaw_rate: float = 1.0
    goal_threshold: float = 0.2


def sample_walking(rng: np.random.Generator, n: int, cfg: CommandConfig) -> np.ndarray:
    """Draw ``n`` walking commands [n, 3] = (vx, vy, yaw_rate)."""
    vx, vy, wz = rng.uniform(*cfg.lin_vel_x, n), rng.uniform(*cfg.lin_vel_y, n), rng.uniform(*cfg.yaw_rate, n)
    cmd = np.stack([vx, vy, wz], axis=-1)
    small = np.linalg.norm(cmd[:, :2], axis=-1) < cfg.min_lin_norm
    cmd[small, :2] = 0.0
    return cmd


def sample_speed(rng: np.random.Generator, n: int, cfg: CommandConfig) -> np.ndarray:
    """Draw ``n`` parkour forward speeds [n]."""
    return rng.uniform(*cfg.parkour_speed, n)


def advance_goals(
    pos_xy: np.ndarray, goals: np.ndarray, goal_index: np.ndarray, threshold: float
) -> np.ndarray:
    """Move each robot's waypoint index past waypoints it reached; goals [E, G, 2], index [E] -> new index."""
    num_goals = goals.shape[1]
    index = goal_index.copy()
    rows = np.arange(len(index))
    for _ in range(num_goals):  # a robot may pass several waypoints in one step
        goal = goals[rows, index]
        reached = (np.linalg.norm(goal - pos_xy, axis=-1) < threshold) | (pos_xy[:, 0] > goal[:, 0])
        step = reached & (index < num_goals - 1)
        if not step.any():
            break
        index = index + step
    return index


def parkour_commands(
    pos_xy: np.ndarray, yaw: np.ndarray, goal_xy: np.ndarray, speed: np.ndarray, cfg: CommandConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Commands [E, 3] = (speed, 0, yaw_rate) steering to ``goal_xy`` [E, 2], and the heading to it [E]."""
    delta = goal_xy - pos_xy
    heading = np.arctan2(delta[:, 1], delta[:, 0])
    yaw_rate = np.clip(cfg.heading_gain * wrap_to_pi(heading - yaw), -cfg.max_yaw_rate, cfg.max_yaw_rate)
    return np.stack([speed, np.zeros_like(speed), yaw_rate], axis=-1), heading
