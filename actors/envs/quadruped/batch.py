"""QuadrupedBatch: E Go1 robots on one terrain world, stepped in lockstep in one process.

One MjModel (terrain + one robot) and E robot states (``physics.PhysicsBatch``); observations from the numpy
height grid (``heightgrid``), rewards (``rewards``), commands (``commands``) and episode rules (``config``).
Robots are assigned to tiles round-robin (``set_tiles`` changes it). With ``autoreset`` (default), a robot
whose episode ended is reset inside ``step``: the returned ``obs`` row is the first observation of its next
episode and ``info["final_obs"]`` holds the real last observations (bootstrap truncated episodes from it),
the convention of ``actors.vector``. BLAS is never touched here: the actor process sets its threads.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from actors.envs.smoothness import SmoothnessTracker

from .commands import advance_goals, parkour_commands, sample_speed, sample_walking
from .config import QuadrupedConfig
from .curriculum import CommandCurriculum, TerrainCurriculum, parkour_moves, walking_moves, widen_commands
from .frames import quat_to_matrix, roll_pitch_yaw, to_base_frame, yaw_quat
from .heightgrid import scandot_points
from .observations import ANG_VEL_SCALE, OBS_SIZE, ObservationHistory, obs_size, privileged_values, scandot_values
from .physics import PhysicsBatch
from .rewards import RewardComputer, RewardInputs
from .robot import LEGS, NUM_JOINTS, default_joint_vector
from .scene import build_scene
from .terrain_map import TerrainMap, build_terrain_map, is_parkour

_GRID9 = np.linspace(-0.4, 0.4, 9)
_SPAWN_FOOTPRINT = np.stack(np.meshgrid(_GRID9, _GRID9), -1).reshape(-1, 2)  # where the spawn height looks


@dataclass
class RobotState:
    """Quantities derived from the physics state of all robots after a step."""

    pos: np.ndarray
    rot: np.ndarray
    lin_vel: np.ndarray
    ang_vel: np.ndarray
    gravity: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    yaw: np.ndarray
    dof_pos: np.ndarray
    dof_vel: np.ndarray
    torques: np.ndarray
    trunk_contact: np.ndarray
    collisions: np.ndarray
    foot_contact: np.ndarray
    foot_force: np.ndarray  # [E, 4, 3] net contact force on each foot, world frame (last substep; the
    # sensor gives the force the foot exerts, so its sign is flipped)
    world_vel: np.ndarray


class QuadrupedBatch:
    """E robots doing one quadruped task (terrain in ``terrain_map.TERRAINS``) at given difficulties."""

    def __init__(
        self, task: str, num_envs: int, difficulty: float | np.ndarray | list = 5.0, seed: int = 0, *,
        gaps: bool = False, tiles: tuple[int, int] = (2, 2), config: QuadrupedConfig | None = None,
        terrain_map: TerrainMap | None = None, tile_options: dict[str, Any] | None = None,
        autoreset: bool = True, terrain_curriculum: bool = False, curriculum_levels: int = 10,
        max_init_level: int = 4, curriculum_top: str = "random", command_curriculum: Any = None,
    ) -> None:
        """Build the terrain world (or use ``terrain_map``), compile the scene and reset every robot.

        ``terrain_curriculum`` (with ``curriculum_levels``, ``max_init_level``, ``curriculum_top``) and
        ``command_curriculum``: see ``curriculum.py`` (``difficulty`` is then unused; ``tiles[0]`` rows)."""
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.cfg = cfg = config or QuadrupedConfig()
        if terrain_map is not None and terrain_map.terrain != task:
            raise ValueError(f"terrain_map holds {terrain_map.terrain!r} tiles, not {task!r}")
        self.task = task
        self.parkour = is_parkour(task)
        self.curriculum = TerrainCurriculum(num_envs, tiles[0], curriculum_levels, max_init_level, seed,
                                            curriculum_top) if terrain_curriculum else None
        if self.curriculum is not None and terrain_map is None:
            difficulty = np.tile(TerrainCurriculum.difficulties(curriculum_levels), (tiles[0], 1))
        self.terrain = terrain_map or build_terrain_map(
            task, difficulty, seed, rows=tiles[0], cols=tiles[1], gaps=gaps, tile_options=tile_options)
        if self.curriculum is not None and self.terrain.levels.shape != (tiles[0], curriculum_levels):
            raise ValueError("terrain_curriculum needs the batch's own rows x curriculum_levels world")
        self.scene = build_scene(self.terrain, cfg.robot)
        self.physics = PhysicsBatch(self.scene.model, num_envs, cfg.robot.decimation, cfg.physics_backend)
        self.num_envs = num_envs
        self.autoreset = autoreset
        self.rng = np.random.default_rng([seed, 7919])
        self.dt = cfg.robot.policy_dt
        self.max_episode_steps = cfg.max_episode_steps
        idx = self.scene.index
        self._q_default = default_joint_vector(cfg.robot)
        self.default_joint_pos = self._q_default.copy()  # joint targets of a zero action [12]
        rng_lo, rng_hi = idx.joint_range[:, 0], idx.joint_range[:, 1]
        mid, half = (rng_lo + rng_hi) / 2, (rng_hi - rng_lo) / 2 * 0.9  # legged_gym soft_dof_pos_limit 0.9
        self._soft_limits = np.stack([mid - half, mid + half], axis=-1)
        legs = [f"{leg}_{part}" for leg in LEGS for part in ("thigh", "calf")]
        self._contact_leg = np.array([idx.contact_sensor[name] for name in legs])
        self._contact_foot = np.array([idx.contact_sensor[f"foot_{leg}"] for leg in LEGS])
        self._foot_force = self._contact_foot[:, None] + np.arange(1, 4)  # fx, fy, fz after "found"
        self._contact_trunk = idx.contact_sensor["trunk"]
        self._tile_tables()
        self.rewards = RewardComputer(cfg.weights_for(self.parkour), num_envs, self.dt, cfg.tracking_sigma,
                                      cfg.only_positive_rewards)
        self.rewards.smoothness_weight = cfg.smoothness_weight
        self.smoothness = SmoothnessTracker(num_envs, NUM_JOINTS)
        self.history = ObservationHistory(num_envs)
        e = num_envs
        self.env_tile = np.arange(e) % self.num_tiles if self.curriculum is None else self.curriculum.tiles()
        self.command_curriculum = None if self.parkour else CommandCurriculum.from_kwargs(command_curriculum)
        self.command_ranges = cfg.commands  # the walking ranges now (widened by the command curriculum)
        self._track_sum = np.zeros((e, 2))  # per-episode sums of the linear / angular tracking terms
        self._steps_since_check = 0
        self.commands = np.zeros((e, 3))
        self._speed = np.zeros(e)
        self._goal_index = np.zeros(e, dtype=np.int64)
        self._spawn_xy = np.zeros((e, 2))
        self.episode_step = np.zeros(e, dtype=np.int64)
        self.max_progress = np.zeros(e)
        self._last_actions = np.zeros((e, NUM_JOINTS))
        self._last_dof_vel = np.zeros((e, NUM_JOINTS))
        self._last_torques = np.zeros((e, NUM_JOINTS))
        self._imu = np.zeros((e, 6))
        self._goal_heading = np.zeros(e)
        self._obs = np.zeros((e, obs_size(cfg.privileged_obs)), dtype=np.float32)
        self.fixed_command: np.ndarray | None = None
        self.fixed_speed: float | None = None
        self.reset()

    # --- set-up ------------------------------------------------------------------------------------------
    def _tile_tables(self) -> None:
        """Per-tile spawn points, waypoints and finish lines in world coordinates."""
        tm = self.terrain
        tiles = [(r, c) for r in range(tm.rows) for c in range(tm.cols)]
        self.num_tiles = len(tiles)
        self.tile_levels = np.array([tm.tile(r, c).level for r, c in tiles])
        self._tile_spawn = np.array([tm.to_world(r, c, tm.tile(r, c).spawn) for r, c in tiles])
        self._tile_random_yaw = np.array([tm.tile(r, c).random_yaw for r, c in tiles])
        self._tile_half_length = np.array([tm.tile(r, c).length / 2 for r, c in tiles])
        n_goals = max([len(tm.tile(r, c).goals) for r, c in tiles] + [1])
        self._tile_goals = np.zeros((self.num_tiles, n_goals, 2))
        self._tile_end_x = np.full(self.num_tiles, np.nan)
        for k, (r, c) in enumerate(tiles):
            tile = tm.tile(r, c)
            if len(tile.goals):
                goals = tm.to_world(r, c, tile.goals)
                self._tile_goals[k] = np.concatenate([goals, np.repeat(goals[-1:], n_goals - len(goals), 0)])
            if tile.course_end is not None:
                self._tile_end_x[k] = tm.origins[r, c, 0] + tile.course_end

    @property
    def observation_size(self) -> int:
        """Length of one observation vector (``observations.obs_size``: 921, or 936 with the privileged block)."""
        return obs_size(self.cfg.privileged_obs)

    @property
    def action_size(self) -> int:
        """Number of action components (12 joint targets)."""
        return NUM_JOINTS

    def set_smoothness_weight(self, weight: float) -> None:
        """Set the per-step weight of the progressive-training smoothness reward (0 disables it)."""
        self.rewards.smoothness_weight = float(weight)

    def set_fixed_command(self, command: tuple[float, float, float] | None) -> None:
        """Walking tiles: use this (vx, vy, yaw_rate) instead of random commands from the next reset on."""
        self.fixed_command = None if command is None else np.asarray(command, dtype=np.float64)

    def set_fixed_speed(self, speed: float | None) -> None:
        """Parkour tiles: use this forward speed (m/s) instead of a random one from the next reset on."""
        self.fixed_speed = None if speed is None else float(speed)

    def _walking_commands(self, n: int) -> np.ndarray:
        """Fresh walking commands for ``n`` robots (random, or the fixed command)."""
        if self.fixed_command is not None:
            return np.tile(self.fixed_command, (n, 1))
        return sample_walking(self.rng, n, self.command_ranges)

    def set_tiles(self, env_tile: np.ndarray) -> None:
        """Assign robots to tiles (flat index ``r * cols + c``); takes effect at each robot's next reset."""
        env_tile = np.asarray(env_tile, dtype=np.int64)
        if env_tile.shape != (self.num_envs,) or env_tile.min() < 0 or env_tile.max() >= self.num_tiles:
            raise ValueError(f"env_tile must be {self.num_envs} tile indices in [0, {self.num_tiles})")
        self.env_tile = env_tile.copy()

    # --- state -------------------------------------------------------------------------------------------
    def _read_state(self) -> RobotState:
        """Derive base, joint and contact quantities from the physics batch."""
        ph, idx = self.physics, self.scene.index
        qpos, qvel, sd = ph.qpos, ph.qvel, ph.sensordata
        rot = quat_to_matrix(qpos[:, 3:7])
        roll, pitch, yaw = roll_pitch_yaw(qpos[:, 3:7])
        return RobotState(
            pos=qpos[:, :3].copy(), rot=rot, lin_vel=to_base_frame(rot, qvel[:, :3]),
            ang_vel=qvel[:, 3:6].copy(), gravity=-rot[:, 2, :], roll=roll, pitch=pitch, yaw=yaw,
            dof_pos=qpos[:, idx.qpos_joints], dof_vel=qvel[:, idx.qvel_joints],
            torques=sd[:, idx.torque_sensor], trunk_contact=sd[:, self._contact_trunk] > 0,
            collisions=np.sum(sd[:, self._contact_leg] > 0, axis=-1),
            foot_contact=sd[:, self._contact_foot] > 0, foot_force=-sd[:, self._foot_force],
            world_vel=qvel[:, :2].copy(),
        )

    def _scans(self, pos: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """Scandot values [n, 132] for base positions [n, 3] and yaws [n]."""
        heights = self.terrain.grid.sample(scandot_points(pos[:, :2], yaw), self.cfg.scan_method)
        return scandot_values(pos[:, 2], heights)

    def _progress(self, pos: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """Fraction of the tile crossed by robots ``ids`` (see ``config``)."""
        tiles = self.env_tile[ids]
        if self.parkour:
            start = self._spawn_xy[ids, 0]
            return (pos[:, 0] - start) / (self._tile_end_x[tiles] - start)
        return np.linalg.norm(pos[:, :2] - self._spawn_xy[ids], axis=-1) / self._tile_half_length[tiles]

    # --- episode API -------------------------------------------------------------------------------------
    def reset(self, ids: np.ndarray | None = None) -> np.ndarray:
        """Reset robots ``ids`` (all by default) and return the observations of all robots [E, OBS]."""
        ids = np.arange(self.num_envs) if ids is None else np.asarray(ids, dtype=np.int64)
        if ids.size:
            self._reset_ids(ids)
        return self.history.build(self.commands, self._imu, out=self._obs).copy()

    def _reset_ids(self, ids: np.ndarray) -> None:
        """Place robots at their tiles' spawn points and clear their episode state."""
        n, tiles, cfg = len(ids), self.env_tile[ids], self.cfg
        xy = self._tile_spawn[tiles].copy()
        random_yaw = self._tile_random_yaw[tiles]
        jitter = self.rng.uniform(-cfg.spawn_jitter, cfg.spawn_jitter, (n, 2))
        xy[random_yaw] += jitter[random_yaw]
        yaw = np.where(random_yaw, self.rng.uniform(-np.pi, np.pi, n), 0.0)
        ground = self.terrain.grid.sample(xy[:, None, :] + _SPAWN_FOOTPRINT[None], "nearest").max(axis=1)
        qpos = np.zeros((n, self.scene.model.nq))
        qpos[:, :2] = xy
        qpos[:, 2] = ground + cfg.spawn_height
        qpos[:, 3:7] = yaw_quat(yaw)
        qpos[:, self.scene.index.qpos_joints] = self._q_default
        self.physics.set_state(ids, qpos, np.zeros((n, self.scene.model.nv)))
        self._spawn_xy[ids] = xy
        self.episode_step[ids] = 0
        self.max_progress[ids] = 0.0
        self._track_sum[ids] = 0.0
        self._last_actions[ids] = 0.0
        self._last_dof_vel[ids] = 0.0
        self._last_torques[ids] = 0.0
        self.rewards.reset(ids)
        self.smoothness.reset(ids)
        if self.parkour:
            self._speed[ids] = sample_speed(self.rng, n, cfg.commands) if self.fixed_speed is None \
                else self.fixed_speed
            self._goal_index[ids] = 0
            first_goal = self._tile_goals[tiles, 0]
            cmd, heading = parkour_commands(xy, yaw, first_goal, self._speed[ids], cfg.commands)
            self.commands[ids], self._goal_heading[ids] = cmd, heading
        else:
            self.commands[ids] = self._walking_commands(n)
        gravity = np.zeros((n, 3))
        gravity[:, 2] = -1.0
        self._imu[ids] = np.concatenate([np.zeros((n, 3)), gravity], axis=-1)
        self.history.reset(ids, self._scans(qpos[:, :3], yaw), np.zeros((n, NUM_JOINTS), dtype=np.float32))
        self._obs[ids, OBS_SIZE:] = 0.0  # privileged block (if any): the robot starts at rest

    def step(
        self, actions: np.ndarray, rows: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Apply actions [E, 12]; return ``(obs, reward, terminated, truncated, info)`` (see module doc).

        ``rows`` (with ``autoreset=False``): simulate only these robots; the others' bodies stand still
        and their outputs are meaningless (the TLR evaluation skips robots whose outcome is known)."""
        cfg, e = self.cfg, self.num_envs
        if rows is not None and self.autoreset:
            raise ValueError("step(rows=...) needs autoreset=False")
        a = np.asarray(actions, dtype=np.float64).reshape(e, NUM_JOINTS)
        a = np.clip(a, -cfg.clip_actions, cfg.clip_actions)
        self.physics.step(self._q_default + cfg.robot.action_scale * a, rows)
        self.episode_step += 1
        s = self._read_state()
        all_ids = np.arange(e)
        goal_dir = np.zeros((e, 2))
        if self.parkour:
            goals = self._tile_goals[self.env_tile]
            self._goal_index = advance_goals(s.pos[:, :2], goals, self._goal_index,
                                             cfg.commands.goal_threshold)
            goal = goals[all_ids, self._goal_index]
            self.commands, self._goal_heading = parkour_commands(s.pos[:, :2], s.yaw, goal, self._speed,
                                                                 cfg.commands)
            delta = goal - s.pos[:, :2]
            goal_dir = delta / (np.linalg.norm(delta, axis=-1, keepdims=True) + 1e-5)
        inputs = RewardInputs(
            lin_vel=s.lin_vel, ang_vel=s.ang_vel, projected_gravity=s.gravity, commands=self.commands,
            dof_pos=s.dof_pos, default_dof_pos=self._q_default, soft_dof_limits=self._soft_limits,
            dof_vel=s.dof_vel, last_dof_vel=self._last_dof_vel, torques=s.torques,
            last_torques=self._last_torques,
            actions=a, last_actions=self._last_actions, collisions=s.collisions, foot_contact=s.foot_contact,
            foot_force=s.foot_force,
            world_vel_xy=s.world_vel, goal_dir=goal_dir, goal_heading=self._goal_heading, yaw=s.yaw,
        )
        reward, terms = self.rewards.compute(inputs, self.smoothness.reward(a))
        progress = self._progress(s.pos, all_ids)
        self.max_progress = np.maximum(self.max_progress, progress)
        terrain_z = self.terrain.grid.sample(s.pos[:, :2], "nearest")
        rim = self.terrain.grid.pit_rim_at(s.pos[:, :2])
        tilt = cfg.tilt_limit(self.parkour)
        fell = (s.trunk_contact | (s.pos[:, 2] - terrain_z < cfg.min_base_height)
                | (np.abs(s.roll) > tilt) | (np.abs(s.pitch) > tilt)
                | (np.isfinite(rim) & (s.pos[:, 2] < np.nan_to_num(rim) - cfg.pit_fall_depth)))
        penalty = self.rewards.termination(fell)
        if penalty is not None:
            reward = reward + penalty
            terms["termination"] = penalty
        success = (progress >= 1.0) & ~fell
        if self.command_curriculum is not None:
            self._track_sum[:, 0] += terms.get("tracking_lin_vel", 0.0)
            self._track_sum[:, 1] += terms.get("tracking_ang_vel", 0.0)
        command_xy = self.commands[:, :2].copy()  # the commands the episodes ended with
        # parkour: the finish line ends the task (terminal); walking: the tile edge only ends the episode
        # (velocity tracking would go on), so it is a truncation and the learner bootstraps there
        terminated = fell | (success if self.parkour else False)
        truncated = ((self.episode_step >= self.max_episode_steps) | success) & ~terminated
        if not self.parkour:
            due = self.episode_step % max(int(round(cfg.commands.resample_s / self.dt)), 1) == 0
            if due.any():
                self.commands[due] = self._walking_commands(int(due.sum()))
        self._imu = np.concatenate([s.ang_vel * ANG_VEL_SCALE, s.gravity], axis=-1)
        self.history.push(self._scans(s.pos, s.yaw), (s.dof_pos - self._q_default).astype(np.float32), a)
        if self.cfg.privileged_obs:
            self._obs[:, OBS_SIZE:] = privileged_values(s.lin_vel, s.dof_vel)
        obs = self.history.build(self.commands, self._imu, out=self._obs)
        self._last_actions, self._last_dof_vel, self._last_torques = a, s.dof_vel, s.torques
        info: dict[str, Any] = {
            "success": success, "fell": fell, "progress": progress, "max_progress": self.max_progress.copy(),
            "reward_terms": terms, "tile": self.env_tile.copy(), "level": self.tile_levels[self.env_tile],
        }
        done = np.flatnonzero(terminated | truncated)
        if self.autoreset:
            info["final_obs"] = obs.copy()
            self._steps_since_check += 1
            if done.size:
                self._curricula(done, s.pos, success, progress, command_xy)
                obs = self.reset(done)
            else:
                obs = obs.copy()
        else:
            obs = obs.copy()
        return obs, reward.astype(np.float32), terminated, truncated, info

    def _curricula(self, done: np.ndarray, pos: np.ndarray, success: np.ndarray, progress: np.ndarray,
                   command_xy: np.ndarray) -> None:
        """Terrain and command curricula at the end of robots ``done``'s episodes (``curriculum.py``)."""
        if self.curriculum is not None:
            if self.parkour:
                walked = pos[done, 0] - self._spawn_xy[done, 0]
                up, down = parkour_moves(walked, self._speed[done], self.cfg.episode_length_s, success[done])
            else:
                distance = np.linalg.norm(pos[done, :2] - self._spawn_xy[done], axis=-1)
                up, down = walking_moves(distance, 2 * self._tile_half_length[self.env_tile[done]],
                                         command_xy[done], self.cfg.episode_length_s)
            self.curriculum.update(done, up, down)
            self.env_tile[done] = self.curriculum.tiles()[done]
        cur = self.command_curriculum
        if cur is not None and self._steps_since_check >= self.max_episode_steps:
            self._steps_since_check = 0
            best = np.array([self.rewards.weights.get(k, 0.0) for k in ("tracking_lin_vel", "tracking_ang_vel")])
            best = best * self.dt * self.max_episode_steps
            scores = np.mean(self._track_sum[done], axis=0) / np.where(best > 0, best, np.inf)
            self.command_ranges = widen_commands(self.command_ranges, cur, float(scores[0]), float(scores[1]))

    def close(self) -> None:
        """Release the simulation data (idempotent)."""
        self.physics.datas = []
