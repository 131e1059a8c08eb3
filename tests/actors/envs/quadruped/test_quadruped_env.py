"""The Go1 robot, the batched task environment, observations, rewards, episode rules and the env APIs."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from actors.envs.quadruped import (OBS_LAYOUT, OBS_SIZE, QuadrupedBatch, QuadrupedConfig, make_quadruped,
                                   obs_layout)
from actors.envs.quadruped.heightgrid import NUM_SCANDOTS, SCAN_POINTS
from actors.envs.quadruped.observations import COMMAND_SCALE, SCANDOT_INTERVAL
from actors.envs.quadruped.robot import RobotConfig, default_joint_vector
from actors.envs.quadruped.terrain_map import TERRAINS

_TERRAIN_GROUPS = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)


def _block(obs: np.ndarray, name: str) -> np.ndarray:
    start, size = OBS_LAYOUT[name]
    return obs[..., start:start + size]


def test_observation_layout_matches_spec() -> None:
    expected = [("scandots", 6 * 132), ("commands", 3), ("imu", 6), ("joint_pos", 8 * 12),
                ("actions", 2 * 12)]
    assert [(k, n) for k, (_, n) in OBS_LAYOUT.items()] == expected
    start = 0
    for name, (s, n) in OBS_LAYOUT.items():
        assert s == start, name
        assert obs_layout()[name] == slice(s, s + n)
        start += n
    assert start == OBS_SIZE == 921
    assert NUM_SCANDOTS == 132 and SCAN_POINTS[0].tolist() == [-0.45, -0.75]


def test_frame_helpers_match_mujoco() -> None:
    from actors.envs.quadruped.frames import quat_to_matrix, roll_pitch_yaw, to_base_frame, yaw_quat

    rng = np.random.default_rng(0)
    quats = rng.normal(size=(5, 4))
    quats /= np.linalg.norm(quats, axis=-1, keepdims=True)
    rot = quat_to_matrix(quats)
    vec = rng.normal(size=(5, 3))
    for q, r, v, local in zip(quats, rot, vec, to_base_frame(rot, vec)):
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, q)
        np.testing.assert_allclose(r, mat.reshape(3, 3), atol=1e-12)
        np.testing.assert_allclose(r @ local, v, atol=1e-12)
    yaw = np.array([0.3, -2.0])
    np.testing.assert_allclose(roll_pitch_yaw(yaw_quat(yaw))[2], yaw, atol=1e-12)
    roll, pitch, _ = roll_pitch_yaw(np.array([[np.cos(0.2), np.sin(0.2), 0.0, 0.0]]))
    np.testing.assert_allclose([roll[0], pitch[0]], [0.4, 0.0], atol=1e-12)


def test_pd_actuators_and_torque_limits() -> None:
    batch = QuadrupedBatch("flat", 1, 1.0, tiles=(1, 1))
    model = batch.scene.model
    np.testing.assert_allclose(batch.scene.index.torque_limit, 23.7)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    data.qpos[:] = batch.physics.qpos[0]
    joints = batch.scene.index
    data.qvel[joints.qvel_joints] = rng.normal(0, 2.0, 12)
    data.ctrl[:] = default_joint_vector(RobotConfig()) + rng.normal(0, 0.6, 12)
    mujoco.mj_forward(model, data)
    q, qd = data.qpos[joints.qpos_joints], data.qvel[joints.qvel_joints]
    expected = np.clip(20.0 * (data.ctrl - q) - 0.5 * qd, -23.7, 23.7)
    np.testing.assert_allclose(data.actuator_force, expected, atol=1e-9)
    assert model.opt.timestep == 0.005 and model.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    # only robot-terrain contacts: robot geoms never collide with each other
    robot = joints.robot_geoms
    assert np.all(model.geom_contype[robot] == 0) and np.all(model.geom_conaffinity[robot] == 1)


@pytest.mark.parametrize("terrain", ["flat", "slope", "stairs"])
def test_a_robot_standing_on_its_feet_is_not_charged_for_collisions(terrain: str) -> None:
    """Holding the default pose on the walking terrains, only the feet touch the ground: no thigh or calf
    contact (legged_gym's collision term), none of the contact force sits on a penalised body, and at walking
    weights the reward is not zeroed by the collision term (it was: the Menagerie lower calf capsule
    reaches into the soft foot and bore the front legs' load)."""
    batch = QuadrupedBatch(terrain, 8, 1.0, seed=2, autoreset=True)
    model = batch.scene.model
    calf2 = [g for g in range(model.ngeom) if model.body(model.geom_bodyid[g]).name.endswith("_calf")
             and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE]
    foot = {model.body(model.geom_bodyid[g]).name: g for g in batch.scene.index.robot_geoms
            if model.body(model.geom_bodyid[g]).name.endswith("_foot")}
    data = batch.physics.data_of(0)
    for leg in ("FL", "FR", "RL", "RR"):  # every calf capsule ends a foot radius above the foot centre
        f = foot[f"{leg}_foot"]
        for g in calf2:
            if model.body(model.geom_bodyid[g]).name == f"{leg}_calf":
                axis = data.geom_xmat[g].reshape(3, 3)[:, 2]
                ends = [data.geom_xpos[g] + s * model.geom_size[g, 1] * axis for s in (-1.0, 1.0)]
                gap = min(np.linalg.norm(e - data.geom_xpos[f]) for e in ends) - model.geom_size[g, 0]
                assert gap >= model.geom_size[f, 0] - 1e-4, (leg, g, gap)
    collisions, feet, terms = [], [], []
    for _ in range(100):
        _obs, _r, _term, _trunc, info = batch.step(np.zeros((8, 12)))
        s = batch._read_state()
        collisions.append(s.collisions.copy())
        feet.append(s.foot_contact.copy())
        terms.append(info["reward_terms"].get("collision", np.zeros(8)))
    assert np.sum(collisions) == 0 and np.mean(feet) > 0.9
    assert np.all(np.asarray(terms) == 0.0)



def _standing_foot_sink(robot: RobotConfig) -> np.ndarray:
    """How far (m) each foot sphere's bottom sits below flat ground after 2 s holding the default pose."""
    batch = QuadrupedBatch("flat", 2, 1.0, seed=0, config=QuadrupedConfig(robot=robot), autoreset=False)
    model, feet = batch.scene.model, batch.scene.index.foot_geoms
    for _ in range(100):
        batch.step(np.zeros((2, 12)))
    data = mujoco.MjData(model)
    data.qpos[:] = batch.physics.qpos[0]
    mujoco.mj_kinematics(model, data)
    return model.geom_size[feet, 0] - data.geom_xpos[feet, 2]


def test_foot_solimp_replaces_the_soft_menagerie_pad() -> None:
    """The Menagerie foot (solimp 0.015 1 0.031) sinks about 20 mm into the ground at rest; MuJoCo's default
    solimp as ``foot_solimp`` gives a near-rigid contact (a millimetre or two), and bad values are refused."""
    soft = _standing_foot_sink(RobotConfig())
    stiff = _standing_foot_sink(RobotConfig(foot_solimp=[0.9, 0.95, 0.001]))
    assert np.all((soft > 0.015) & (soft < 0.025)), soft
    assert np.all((stiff > 0.0) & (stiff < 0.004)), stiff
    cfg = QuadrupedConfig.from_kwargs({"robot": {"foot_solimp": [0.9, 0.95, 0.001]}})
    assert cfg.robot.foot_solimp == (0.9, 0.95, 0.001)
    for bad in ([0.9, 0.95], [0.0, 0.95, 0.001], [0.9, 0.95, 0.0]):
        with pytest.raises(ValueError, match="foot_solimp"):
            RobotConfig(foot_solimp=bad)

@pytest.mark.parametrize("terrain", TERRAINS)
def test_spawn_above_surface_and_random_steps(terrain: str) -> None:
    batch = QuadrupedBatch(terrain, 4, 5.0, seed=1)
    grid, model = batch.terrain.grid, batch.scene.model
    for i in range(batch.num_envs):
        data = batch.physics.data_of(i)
        for g in batch.scene.index.robot_geoms:
            lowest = data.geom_xpos[g, 2] - model.geom_rbound[g]
            assert lowest > grid.sample(data.geom_xpos[g, :2]) - 1e-6, (terrain, i, g)
        base = data.qpos[:3]
        dist = mujoco.mj_ray(model, data, base, np.array([0.0, 0.0, -1.0]), _TERRAIN_GROUPS, 1, -1,
                             np.zeros(1, np.int32))
        assert 0.3 < dist < 0.5
    rng = np.random.default_rng(0)
    for _ in range(100):
        obs, reward, terminated, truncated, info = batch.step(rng.normal(0.0, 0.5, (4, 12)))
        assert obs.shape == (4, OBS_SIZE) and obs.dtype == np.float32 and np.isfinite(obs).all()
        assert reward.shape == (4,) and np.isfinite(reward).all()
        assert terminated.dtype == bool and truncated.dtype == bool
    assert set(info) >= {"success", "fell", "progress", "max_progress", "reward_terms", "final_obs"}


def test_backends_agree() -> None:
    runs = []
    for backend in ("loop", "rollout"):
        batch = QuadrupedBatch("stairs", 3, 8.0, seed=2, config=QuadrupedConfig(physics_backend=backend))
        rng = np.random.default_rng(1)
        for _ in range(30):
            obs, reward, *_ = batch.step(rng.normal(0.0, 0.5, (3, 12)))
        runs.append((obs, reward))
    np.testing.assert_allclose(runs[0][0], runs[1][0], atol=1e-4)
    np.testing.assert_allclose(runs[0][1], runs[1][1], atol=1e-5)


def test_observation_contents_and_histories() -> None:
    batch = QuadrupedBatch("hurdle", 2, 10.0, seed=3)
    obs0 = batch.reset()
    np.testing.assert_allclose(_block(obs0, "imu")[:, 3:], [[0, 0, -1]] * 2)
    np.testing.assert_array_equal(_block(obs0, "actions"), 0.0)
    rng = np.random.default_rng(0)
    history, actions = [obs0], []
    for _ in range(2 * SCANDOT_INTERVAL + 1):
        a = rng.normal(0, 0.3, (2, 12))
        obs, *_ = batch.step(a)
        history.append(obs)
        actions.append(a)
    last = history[-1]
    np.testing.assert_allclose(_block(last, "commands"), batch.commands * COMMAND_SCALE, rtol=1e-6)
    acts = _block(last, "actions").reshape(2, 2, 12)
    np.testing.assert_allclose(acts[:, 0], actions[-1], rtol=1e-6)
    np.testing.assert_allclose(acts[:, 1], actions[-2], rtol=1e-6)
    joints = _block(last, "joint_pos").reshape(2, 8, 12)
    for k in range(1, 8):
        then = _block(history[-1 - k], "joint_pos").reshape(2, 8, 12)
        np.testing.assert_array_equal(joints[:, k], then[:, 0])
    q = batch.physics.qpos[:, batch.scene.index.qpos_joints] - default_joint_vector(RobotConfig())
    np.testing.assert_allclose(joints[:, 0], q, atol=1e-6)
    scans = _block(last, "scandots").reshape(2, 6, 132)
    for k in (1, 2):
        past = _block(history[-1 - k * SCANDOT_INTERVAL], "scandots").reshape(2, 6, 132)[:, 0]
        np.testing.assert_array_equal(scans[:, k], past)


def test_scandots_agree_with_ray_casts() -> None:
    batch = QuadrupedBatch("climb", 3, 9.0, seed=4)
    model = batch.scene.model
    batch.physics.set_state(np.arange(3), _advance(batch), np.zeros((3, model.nv)))
    obs, *_ = batch.step(np.zeros((3, 12)))
    scans = _block(obs, "scandots").reshape(3, 6, 132)[:, 0]
    for i in range(3):
        data = batch.physics.data_of(i)
        x, y, z = data.qpos[:3]
        w, qx, qy, qz = data.qpos[3:7]
        yaw = np.arctan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        c, s = np.cos(yaw), np.sin(yaw)
        ground = []
        for px, py in SCAN_POINTS:
            p = np.array([x + c * px - s * py, y + s * px + c * py, 5.0])
            ground.append(5.0 - mujoco.mj_ray(model, data, p, np.array([0, 0, -1.0]), _TERRAIN_GROUPS, 1, -1,
                                              np.zeros(1, np.int32)))
        expected = np.clip(z - 0.3 - np.array(ground), -1, 1)
        np.testing.assert_allclose(scans[i], expected, atol=1e-4)
        assert np.ptp(expected) > 0.2  # the robots do see the boxes


def _advance(batch: QuadrupedBatch) -> np.ndarray:
    """Robot states ~1.2 m further along the course (off cell boundaries), so scandots see obstacles."""
    qpos = batch.physics.qpos.copy()
    qpos[:, 0] += 1.2137
    qpos[:, 1] += 0.0113
    qpos[:, 2] = batch.terrain.grid.sample(qpos[:, :2]) + 0.36
    return qpos


def test_smoothness_reward_hook() -> None:
    cfg = QuadrupedConfig(only_positive_rewards=False)
    batch = QuadrupedBatch("flat", 2, 1.0, seed=0, config=cfg)
    rng = np.random.default_rng(0)
    a = [rng.normal(0, 0.3, (2, 12)) for _ in range(4)]
    batch.step(a[0])
    batch.step(a[1])
    batch.set_smoothness_weight(0.5)
    _, reward, _, _, info = batch.step(a[2])
    expected = -0.5 * np.sum((a[2] - 2 * a[1] + a[0]) ** 2, axis=-1)
    np.testing.assert_allclose(info["reward_terms"]["smoothness"], expected)
    total = np.sum(list(info["reward_terms"].values()), axis=0)
    np.testing.assert_allclose(reward, total, rtol=1e-5, atol=1e-6)
    batch.set_smoothness_weight(0.0)
    _, _, _, _, info = batch.step(a[3])
    assert "smoothness" not in info["reward_terms"]


def test_episode_rules_fall_success_timeout() -> None:
    cfg = QuadrupedConfig(episode_length_s=0.2)  # 10 policy steps
    batch = QuadrupedBatch("gap", 3, 5.0, seed=0, config=cfg)
    qpos = batch.physics.qpos.copy()
    qpos[1, 3:7] = [np.cos(0.7), np.sin(0.7), 0.0, 0.0]  # rolled by 1.4 rad < 1.5: not a fall by itself
    qpos[2, 0] = batch._tile_end_x[batch.env_tile[2]] + 0.1  # beyond the finish line
    qpos[2, 2] = batch.terrain.grid.sample(qpos[2:3, :2])[0] + 0.36
    batch.physics.set_state(np.arange(3), qpos, np.zeros((3, batch.scene.model.nv)))
    obs, _, terminated, truncated, info = batch.step(np.zeros((3, 12)))
    assert info["success"].tolist() == [False, False, True] and terminated[2] and not truncated.any()
    assert not info["fell"].any()
    assert info["progress"][2] > 1.0 and info["max_progress"][2] > 1.0
    assert not np.array_equal(info["final_obs"][2], obs[2])  # env 2 was reset: obs is its next first obs
    np.testing.assert_array_equal(info["final_obs"][0], obs[0])
    assert batch.episode_step.tolist() == [1, 1, 0]
    qpos = batch.physics.qpos.copy()
    qpos[0, 3:7] = [np.cos(0.8), np.sin(0.8), 0.0, 0.0]  # rolled by 1.6 rad: fallen
    batch.physics.set_state(np.array([0]), qpos[:1], np.zeros((1, batch.scene.model.nv)))
    _, _, terminated, _, info = batch.step(np.zeros((3, 12)))
    assert info["fell"][0] and terminated[0] and not info["success"][0]
    for _ in range(20):
        _, _, terminated, truncated, info = batch.step(np.zeros((3, 12)))
        if truncated.any():
            break
    assert truncated.any() and not np.any(terminated & truncated)


def test_walking_tile_edge_truncates() -> None:
    """On a walking tile the edge ends the episode as a truncation (bootstrapped), not a terminal state."""
    batch = QuadrupedBatch("flat", 2, 5.0, seed=0)
    qpos = batch.physics.qpos.copy()
    qpos[1, 0] += 4.5  # more than half a tile (4 m) from the spawn point
    batch.physics.set_state(np.arange(2), qpos, np.zeros((2, batch.scene.model.nv)))
    _, _, terminated, truncated, info = batch.step(np.zeros((2, 12)))
    assert info["success"].tolist() == [False, True]
    assert truncated.tolist() == [False, True] and not terminated.any()
    assert info["final_obs"].shape[0] == 2


def test_env_apis_and_registration() -> None:
    from actors.envs import make_env

    env = make_env("dpnet/Go1-TiltedRamp-v0", None, env_kwargs={"difficulty": 3.0}, seed=5,
                   max_episode_steps=7)
    obs = env.reset()
    assert obs.shape == (OBS_SIZE,) and obs.dtype == np.float32
    assert env.batch.max_episode_steps == 7 and env.batch.tile_levels.tolist() == [3.0]
    for step in range(7):
        obs, reward, terminated, truncated, info = env.step(np.zeros(12))
        assert isinstance(reward, float) and isinstance(info["success"], bool)
    assert truncated and not terminated
    env.close()
    env.close()
    gym_env = gym.make("dpnet/Go1-Stairs-v0", difficulty=8.0, gaps=True)
    obs, info = gym_env.reset(seed=1)
    assert gym_env.observation_space.contains(obs)
    gym_env.close()
    with pytest.raises(ValueError):
        make_quadruped("dpnet/Go1-Moon-v0")
    with pytest.raises(ValueError):
        make_quadruped("dpnet/Go1-Flat-v0", observation="pixel84")
    with pytest.raises(ValueError):
        make_quadruped("dpnet/Go1-Flat-v0", env_kwargs={"no_such_key": 1})
    assert dataclasses.replace(QuadrupedConfig(), episode_length_s=1.0).max_episode_steps == 50
    from actors.envs.quadruped import register_envs

    register_envs()  # idempotent
    assert "dpnet/Go1-Hurdle-v0" in gym.registry


def test_termination_term_is_added_after_the_clip_on_falls_only() -> None:
    """With every other term 0 the clipped sum is 0; a fall then pays exactly termination * dt."""
    cfg = QuadrupedConfig(reward_weights={"termination": -50.0, "lin_vel_z": -2.0})
    batch = QuadrupedBatch("flat", 2, 5.0, seed=0, config=cfg, autoreset=False)
    qpos = batch.physics.qpos.copy()
    qpos[1, 3:7] = [np.cos(0.8), np.sin(0.8), 0.0, 0.0]  # rolled by 1.6 rad: fallen
    batch.physics.set_state(np.arange(2), qpos, np.zeros((2, batch.scene.model.nv)))
    _, reward, terminated, _, info = batch.step(np.zeros((2, 12)))
    assert info["fell"].tolist() == [False, True] and terminated.tolist() == [False, True]
    np.testing.assert_allclose(info["reward_terms"]["termination"], [0.0, -50.0 * batch.dt])
    assert reward[0] >= 0.0  # the clip applies to the other terms
    clipped = max(0.0, float(info["reward_terms"]["lin_vel_z"][1]))
    assert reward[1] == pytest.approx(clipped - 50.0 * batch.dt, rel=1e-5)


def test_privileged_block_holds_scaled_base_and_joint_velocities() -> None:
    from actors.envs.quadruped.observations import PRIVILEGED_SIZE, obs_size

    plain = QuadrupedBatch("flat", 3, 1.0, seed=2)
    batch = QuadrupedBatch("flat", 3, 1.0, seed=2, config=QuadrupedConfig(privileged_obs=True))
    assert obs_size(True) == OBS_SIZE + PRIVILEGED_SIZE == 936 and batch.observation_size == 936
    obs0, ref0 = batch.reset(), plain.reset()
    np.testing.assert_array_equal(obs0[:, :OBS_SIZE], ref0)  # the Appendix B part is untouched
    np.testing.assert_array_equal(obs0[:, OBS_SIZE:], 0.0)  # at rest
    rng = np.random.default_rng(1)
    for _ in range(5):
        a = rng.normal(0, 0.5, (3, 12))
        obs, _, term, trunc, info = batch.step(a)
        ref, *_ = plain.step(a)
    np.testing.assert_allclose(obs[:, :OBS_SIZE], ref, atol=1e-6)
    qvel = batch.physics.qvel
    rot = batch.physics.qpos[:, 3:7]
    # base-frame linear velocity by hand: R^T v with R from the quaternion (w, x, y, z)
    lin = np.zeros((3, 3))
    for i in range(3):
        m = np.zeros(9)
        mujoco.mju_quat2Mat(m, rot[i])
        lin[i] = m.reshape(3, 3).T @ qvel[i, :3]
    np.testing.assert_allclose(obs[:, OBS_SIZE:OBS_SIZE + 3], 2.0 * lin, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(obs[:, OBS_SIZE + 3:], 0.05 * qvel[:, batch.scene.index.qvel_joints], rtol=1e-5,
                               atol=1e-6)
    # a robot reset by hand starts its privileged block at rest again, the others keep theirs
    before = obs[:, OBS_SIZE:].copy()
    after = batch.reset(np.array([1]))
    np.testing.assert_array_equal(after[1, OBS_SIZE:], 0.0)
    np.testing.assert_array_equal(after[[0, 2], OBS_SIZE:], before[[0, 2]])
    env = make_quadruped("dpnet/Go1-Flat-v0", env_kwargs={"privileged_obs": True})
    assert env.reset().shape == (936,) and env.observation_space.shape == (936,)


def test_foot_force_is_the_net_contact_force_on_each_foot() -> None:
    """The foot sensors' net force (world frame) equals the sum over the foot's contacts of
    ``mj_contactForce`` rotated out of each contact frame, with random actions on stairs."""
    from actors.envs.quadruped.robot import LEGS

    batch = QuadrupedBatch("stairs", 6, 8.0, seed=0)
    rng = np.random.default_rng(0)
    for _ in range(40):
        batch.step(rng.normal(0.0, 0.8, (6, 12)))
    model, idx = batch.scene.model, batch.scene.index
    data = mujoco.MjData(model)
    forces = batch._read_state().foot_force
    touching = 0
    for e in range(6):
        data.qpos[:], data.qvel[:], data.ctrl[:] = batch.physics.qpos[e], batch.physics.qvel[e], 0.0
        mujoco.mj_forward(model, data)
        sensed = -data.sensordata[batch._foot_force]
        for k, geom in enumerate(idx.foot_geoms[:len(LEGS)]):
            expected = np.zeros(3)
            for i in range(data.ncon):
                contact = data.contact[i]
                if geom not in (contact.geom1, contact.geom2):
                    continue
                local = np.zeros(6)
                mujoco.mj_contactForce(model, data, i, local)
                world = contact.frame.reshape(3, 3).T @ local[:3]  # the force on geom2
                expected += world if contact.geom2 == geom else -world
            touching += bool(np.any(expected))
            np.testing.assert_allclose(sensed[k], expected, atol=1e-6)
    assert touching >= 12  # most feet are on the ground
    assert forces.shape == (6, 4, 3) and forces[..., 2].sum() > 0.0  # the ground pushes the feet up


def test_feet_stumble_flags_a_foot_pushed_sideways() -> None:
    """``feet_stumble`` is 1 when some foot's |F_xy| > 4 |F_z| (strictly), against a loop reference."""
    from actors.envs.quadruped.rewards import STUMBLE_RATIO, RewardComputer, RewardInputs

    forces = np.zeros((6, 4, 3))
    forces[1, :, 2] = 30.0  # standing: vertical only
    forces[2, 0] = [40.0, 30.0, 10.0]  # |F_xy| 50 > 40: a riser strike
    forces[3, 2] = [40.0, 0.0, 10.0]  # exactly 4x: not a stumble
    forces[4, 3] = [0.0, -30.0, 10.0]  # 3x: not a stumble
    forces[5, 1] = [0.0, 5.0, 0.0]  # sideways with no vertical force at all
    e = len(forces)
    zeros3, zeros12 = np.zeros((e, 3)), np.zeros((e, 12))
    x = RewardInputs(
        lin_vel=zeros3, ang_vel=zeros3, projected_gravity=zeros3, commands=zeros3, dof_pos=zeros12,
        default_dof_pos=np.zeros(12), soft_dof_limits=np.zeros((12, 2)), dof_vel=zeros12, last_dof_vel=zeros12,
        torques=zeros12, last_torques=zeros12, actions=zeros12, last_actions=zeros12, collisions=np.zeros(e),
        foot_contact=forces[..., 2] > 0, foot_force=forces, world_vel_xy=np.zeros((e, 2)),
        goal_dir=np.zeros((e, 2)), goal_heading=np.zeros(e), yaw=np.zeros(e))
    computer = RewardComputer({"feet_stumble": -1.0}, e, dt=0.02, only_positive_rewards=False)
    _, terms = computer.compute(x, np.zeros(e))
    reference = [float(any(np.hypot(f[0], f[1]) > STUMBLE_RATIO * abs(f[2]) for f in robot)) for robot in forces]
    assert reference == [0.0, 0.0, 1.0, 0.0, 0.0, 1.0]
    np.testing.assert_allclose(terms["feet_stumble"], -0.02 * np.array(reference))
