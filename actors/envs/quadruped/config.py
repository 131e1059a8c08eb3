"""Settings of a quadruped task batch: robot, commands, rewards, episode and termination rules.

Episode rules:
- timeout after ``episode_length_s`` (20 s = 1000 policy steps, legged_gym / Extreme Parkour): truncated;
- fall (terminated, ``info["fell"]``): a trunk contact (legged_gym ``terminate_after_contacts_on =
  ["base"]``), the base closer than ``min_base_height`` to the terrain under it, roll or pitch beyond
  ``max_tilt`` (1.0 rad walking; 1.5 rad parkour as Extreme Parkour's cutoffs), or the base more than
  ``pit_fall_depth`` (0.25 m, Extreme Parkour's height cutoff) below the rim of a gap it is over;
- success (``info["success"]``): progress reaches 1 -- terminated on parkour tiles (the finish line), truncated
  on walking tiles (the tile edge ends the episode but not the velocity-tracking task, so the learner
  bootstraps there; terminating made walking away worth less than standing still). Progress is, on parkour tiles,
  ``(x - x_spawn) / (x_finish - x_spawn)``; on walking tiles the distance from the spawn point divided by
  half the tile length (4 m), legged_gym's "walked far enough" test for its terrain curriculum.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from .commands import CommandConfig
from .rewards import PARKOUR_REWARD_WEIGHTS, WALK_REWARD_WEIGHTS
from .robot import RobotConfig


@dataclass(frozen=True)
class QuadrupedConfig:
    """Everything configurable about a task batch except the terrain itself."""

    robot: RobotConfig = field(default_factory=RobotConfig)
    commands: CommandConfig = field(default_factory=CommandConfig)
    reward_weights: Mapping[str, float] | None = None  # None: WALK/PARKOUR_REWARD_WEIGHTS by task type
    tracking_sigma: float = 0.25
    only_positive_rewards: bool = True
    smoothness_weight: float = 0.0
    episode_length_s: float = 20.0
    clip_actions: float = 100.0  # legged_gym's clip_actions
    spawn_height: float = 0.38  # base height above the highest terrain under the robot at reset [m]
    spawn_jitter: float = 0.5  # walking tiles: uniform xy offset of the spawn point [m]
    min_base_height: float = 0.08
    max_tilt: float | None = None  # None: 1.0 rad walking, 1.5 rad parkour
    pit_fall_depth: float = 0.25
    privileged_obs: bool = False  # append base linear and joint velocities (observations.py) for a critic
    scan_method: str = "nearest"  # "nearest" or "bilinear" height-grid lookup for the scandots
    physics_backend: str = "auto"  # see physics.py

    def weights_for(self, parkour: bool) -> dict[str, float]:
        """The reward weights of a walking or parkour task."""
        if self.reward_weights is not None:
            return dict(self.reward_weights)
        return dict(PARKOUR_REWARD_WEIGHTS if parkour else WALK_REWARD_WEIGHTS)

    def tilt_limit(self, parkour: bool) -> float:
        """Roll/pitch beyond which the robot counts as fallen."""
        if self.max_tilt is not None:
            return self.max_tilt
        return 1.5 if parkour else 1.0

    @property
    def max_episode_steps(self) -> int:
        """Policy steps before the time limit."""
        return int(round(self.episode_length_s / self.robot.policy_dt))

    @staticmethod
    def from_kwargs(kwargs: Mapping[str, Any] | None) -> "QuadrupedConfig":
        """Build a config from plain keyword data (nested ``robot`` / ``commands`` mappings allowed)."""
        data = dict(kwargs or {})
        robot = data.pop("robot", None)
        commands = data.pop("commands", None)
        known = set(QuadrupedConfig.__dataclass_fields__)
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown quadruped config keys {sorted(unknown)}; known: {sorted(known)}")
        if isinstance(robot, Mapping):
            robot = RobotConfig(**robot)
        if isinstance(commands, Mapping):
            commands = CommandConfig(**commands)
        return QuadrupedConfig(robot=robot or RobotConfig(), commands=commands or CommandConfig(), **data)
