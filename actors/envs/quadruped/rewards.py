"""Reward terms in the legged_gym / Extreme Parkour style, each weighted by a config dict.

Every term is computed per robot; the reward is ``sum_k w_k * dt * term_k`` (legged_gym multiplies its
scales by the policy ``dt`` = 0.02 s), clipped at zero from below when ``only_positive_rewards`` (legged_gym
and Extreme Parkour default), plus the progressive-training smoothness reward ``w_smooth * r_smooth`` with
``r_smooth = -sum_k (a_t - 2 a_{t-1} + a_{t-2})^2`` (``actors.envs.smoothness``), which joins the sum before the
clip, like legged_gym's own action_rate penalty, and is *not* scaled by ``dt``, so
``set_smoothness_weight(w)`` is the per-step weight of eq. 5/6. (Added after the clip, a per-step penalty
made an early fall the best return: a trained policy learnt to fall within ~12 steps.) Terms
with weight 0 are skipped. ``info["reward_terms"]`` reports every active term already weighted. The
``termination`` term (legged_gym's, 0 by default) is ``w * dt`` on a fall, added after the clip.

Walking weights: legged_gym's ``LeggedRobotCfg`` plus its A1 rough-terrain overrides (torques -2e-4,
dof_pos_limits -10, soft limit 0.9), tracking sigma 0.25. Parkour weights: Extreme Parkour's
``LeggedRobotCfg.rewards.scales``, with its ``feet_stumble`` (a foot whose horizontal contact force is more
than 4x its vertical one: struck against a riser or an obstacle's side); its ``feet_edge`` term is not
implemented here. legged_gym has ``feet_stumble`` too, at weight 0, so the walking weights leave it out.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .frames import wrap_to_pi

WALK_REWARD_WEIGHTS: dict[str, float] = {
    "tracking_lin_vel": 1.0, "tracking_ang_vel": 0.5, "lin_vel_z": -2.0, "ang_vel_xy": -0.05,
    "torques": -2e-4, "dof_acc": -2.5e-7, "collision": -1.0, "action_rate": -0.01, "feet_air_time": 1.0,
    "dof_pos_limits": -10.0,
}
PARKOUR_REWARD_WEIGHTS: dict[str, float] = {
    "tracking_goal_vel": 1.5, "tracking_yaw": 0.5, "lin_vel_z": -1.0, "ang_vel_xy": -0.05,
    "orientation": -1.0, "dof_acc": -2.5e-7, "collision": -10.0, "action_rate": -0.1,
    "delta_torques": -1e-7, "torques": -1e-5, "hip_pos": -0.5, "dof_error": -0.04, "feet_stumble": -1.0,
}
#: A foot stumbles when its horizontal contact force exceeds this multiple of its vertical one (legged_gym).
STUMBLE_RATIO: float = 4.0
HIP_JOINTS: np.ndarray = np.array([0, 3, 6, 9])


@dataclass
class RewardInputs:
    """Everything the terms read for one policy step of E robots (base-frame velocities)."""

    lin_vel: np.ndarray  # [E, 3] base frame
    ang_vel: np.ndarray  # [E, 3] base frame
    projected_gravity: np.ndarray  # [E, 3]
    commands: np.ndarray  # [E, 3] (vx, vy, yaw_rate) or parkour (speed, 0, yaw_rate)
    dof_pos: np.ndarray  # [E, 12]
    default_dof_pos: np.ndarray  # [12]
    soft_dof_limits: np.ndarray  # [12, 2]
    dof_vel: np.ndarray  # [E, 12]
    last_dof_vel: np.ndarray  # [E, 12]
    torques: np.ndarray  # [E, 12]
    last_torques: np.ndarray  # [E, 12]
    actions: np.ndarray  # [E, 12]
    last_actions: np.ndarray  # [E, 12]
    collisions: np.ndarray  # [E] number of penalised bodies in contact
    foot_contact: np.ndarray  # [E, 4] bool
    foot_force: np.ndarray  # [E, 4, 3] net contact force per foot, world frame
    world_vel_xy: np.ndarray  # [E, 2]
    goal_dir: np.ndarray  # [E, 2] unit vector to the next waypoint (parkour; zeros for walking)
    goal_heading: np.ndarray  # [E] heading of the next waypoint (parkour)
    yaw: np.ndarray  # [E]


class RewardComputer:
    """Weighted reward terms with the little state some need (foot air time)."""

    def __init__(
        self, weights: Mapping[str, float], num_envs: int, dt: float, tracking_sigma: float = 0.25,
        only_positive_rewards: bool = True,
    ) -> None:
        """Check the term names and allocate the per-robot state."""
        unknown = set(weights) - set(_TERMS) - {"termination"}
        if unknown:
            raise ValueError(f"unknown reward terms {sorted(unknown)}; known: {sorted(_TERMS)}")
        self.weights = {k: float(v) for k, v in weights.items() if v != 0.0}
        self.dt = dt
        self.tracking_sigma = tracking_sigma
        self.only_positive = only_positive_rewards
        self.smoothness_weight = 0.0
        self.feet_air_time = np.zeros((num_envs, 4))
        self.last_contacts = np.zeros((num_envs, 4), dtype=bool)

    def reset(self, ids: np.ndarray) -> None:
        """Clear the per-robot state of robots starting a new episode."""
        self.feet_air_time[ids] = 0.0
        self.last_contacts[ids] = False

    def compute(self, x: RewardInputs, r_smooth: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Total reward [E] and the weighted terms; ``r_smooth`` [E] is the (<= 0) smoothness reward."""
        terms = {name: w * self.dt * _TERMS[name](self, x) for name, w in self.weights.items()
                 if name != "termination"}
        if self.smoothness_weight != 0.0:
            terms["smoothness"] = self.smoothness_weight * r_smooth
        total = np.zeros(len(x.yaw)) if not terms else np.sum(list(terms.values()), axis=0)
        if self.only_positive:
            total = np.maximum(total, 0.0)
        return total, terms

    def termination(self, fell: np.ndarray) -> np.ndarray | None:
        """legged_gym's ``termination`` term, ``w * dt`` on steps that end in a fall, added *after* the zero
        clip (as legged_gym does) so that a fall costs something even when the clip zeroes the step;
        ``None`` when the weight is 0 or absent."""
        w = self.weights.get("termination", 0.0)
        return None if w == 0.0 else w * self.dt * fell.astype(np.float64)

    # --- terms (unweighted) -------------------------------------------------------------------------
    def _tracking_lin_vel(self, x: RewardInputs) -> np.ndarray:
        """exp(-|v_xy,cmd - v_xy|^2 / sigma), base frame (legged_gym)."""
        err = np.sum((x.commands[:, :2] - x.lin_vel[:, :2]) ** 2, axis=-1)
        return np.exp(-err / self.tracking_sigma)

    def _tracking_ang_vel(self, x: RewardInputs) -> np.ndarray:
        """exp(-(yaw_rate_cmd - w_z)^2 / sigma) (legged_gym)."""
        return np.exp(-((x.commands[:, 2] - x.ang_vel[:, 2]) ** 2) / self.tracking_sigma)

    def _tracking_goal_vel(self, x: RewardInputs) -> np.ndarray:
        """min(v . goal direction, speed) / speed (Extreme Parkour)."""
        speed = x.commands[:, 0]
        along = np.sum(x.goal_dir * x.world_vel_xy, axis=-1)
        return np.minimum(along, speed) / (speed + 1e-5)

    def _tracking_yaw(self, x: RewardInputs) -> np.ndarray:
        """exp(-|heading to the waypoint - yaw|) (Extreme Parkour)."""
        return np.exp(-np.abs(wrap_to_pi(x.goal_heading - x.yaw)))

    def _feet_air_time(self, x: RewardInputs) -> np.ndarray:
        """Sum over touch-downs of (air time - 0.5 s), only while moving is commanded (legged_gym)."""
        contact = x.foot_contact
        filtered = contact | self.last_contacts
        self.last_contacts = contact.copy()
        first = (self.feet_air_time > 0) & filtered
        self.feet_air_time += self.dt
        rew = np.sum((self.feet_air_time - 0.5) * first, axis=-1)
        rew *= np.linalg.norm(x.commands[:, :2], axis=-1) > 0.1
        self.feet_air_time *= ~filtered
        return rew

    def _feet_stumble(self, x: RewardInputs) -> np.ndarray:
        """1 when any foot's horizontal contact force exceeds ``STUMBLE_RATIO`` x its vertical one
        (legged_gym / Extreme Parkour ``_reward_feet_stumble``); a foot without contact has zero force."""
        horizontal = np.linalg.norm(x.foot_force[..., :2], axis=-1)
        return np.any(horizontal > STUMBLE_RATIO * np.abs(x.foot_force[..., 2]), axis=-1).astype(np.float64)

    def _dof_pos_limits(self, x: RewardInputs) -> np.ndarray:
        """How far joints are beyond their soft limits (legged_gym)."""
        lo, hi = x.soft_dof_limits[:, 0], x.soft_dof_limits[:, 1]
        return np.sum(np.clip(lo - x.dof_pos, 0, None) + np.clip(x.dof_pos - hi, 0, None), axis=-1)


def _square_sum(values: np.ndarray) -> np.ndarray:
    """Sum of squares over the last axis."""
    return np.sum(values * values, axis=-1)


_TERMS = {
    "tracking_lin_vel": RewardComputer._tracking_lin_vel,
    "tracking_ang_vel": RewardComputer._tracking_ang_vel,
    "tracking_goal_vel": RewardComputer._tracking_goal_vel,
    "tracking_yaw": RewardComputer._tracking_yaw,
    "feet_air_time": RewardComputer._feet_air_time,
    "feet_stumble": RewardComputer._feet_stumble,
    "dof_pos_limits": RewardComputer._dof_pos_limits,
    "lin_vel_z": lambda self, x: x.lin_vel[:, 2] ** 2,
    "ang_vel_xy": lambda self, x: _square_sum(x.ang_vel[:, :2]),
    "orientation": lambda self, x: _square_sum(x.projected_gravity[:, :2]),
    "torques": lambda self, x: _square_sum(x.torques),
    "delta_torques": lambda self, x: _square_sum(x.torques - x.last_torques),
    "dof_acc": lambda self, x: _square_sum((x.last_dof_vel - x.dof_vel) / self.dt),
    "collision": lambda self, x: x.collisions.astype(np.float64),
    "action_rate": lambda self, x: _square_sum(x.last_actions - x.actions),
    "hip_pos": lambda self, x: _square_sum(x.dof_pos[:, HIP_JOINTS] - x.default_dof_pos[HIP_JOINTS]),
    "dof_error": lambda self, x: _square_sum(x.dof_pos - x.default_dof_pos),
}
