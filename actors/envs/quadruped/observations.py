"""Observation layout of the quadruped tasks (paper Appendix B) and the per-batch history buffers.

One flat float32 vector per robot, ``OBS_SIZE = 921`` values, in this order (``OBS_LAYOUT`` gives the
``(start, size)`` of each block; ``obs_layout()`` gives slices):

=============  =====  ====  ==============================================================================
block          start  size  content
=============  =====  ====  ==============================================================================
``scandots``   0      792   6 sets x 132 points: set 0 is the present, set k the scan of ``6 k`` policy
                            steps ago (k = 1..5). Points in ``heightgrid.SCAN_POINTS`` order (12 x 11 grid
                            in the yaw frame, x-major). Value ``clip(base_z - 0.3 - terrain_height, -1, 1)``
                            metres (Extreme Parkour's convention).
``commands``   792    3     ``(2 vx, 2 vy, 0.25 yaw_rate)`` (legged_gym's command scales); parkour:
                            ``(2 speed, 0, 0.25 yaw_rate)``, the yaw rate steering to the next waypoint.
``imu``        795    6     base angular velocity in the base frame x 0.25 (3), projected gravity (3).
``joint_pos``  801    96    8 sets x 12 joints: set 0 is the present, set k is k policy steps ago; values
                            ``q - q_default`` in ``robot.JOINT_NAMES`` order (Go1 has 12 actuated joints;
                            the paper's robot reported 16 values per set).
``actions``    897    24    the last two actions applied (after clipping), most recent first.
=============  =====  ====  ==============================================================================

Why the two past actions: the action-rate and the progressive-training smoothness rewards depend on
``a_{t-1}`` and ``a_{t-2}``; giving them to the policy keeps the reward a function of what it observes
(legged_gym feeds back the last action for the same reason). Joint velocities and the base linear
velocity are not observed (Appendix B lists neither; the joint history carries the velocity information).
At an episode start every history slot holds the first reading and the past actions are zero.

Privileged block (``QuadrupedConfig.privileged_obs``, off by default): ``PRIVILEGED_SIZE = 15`` more values
after ``actions`` (so at 921..935): the base linear velocity in the base frame x 2.0 (3, legged_gym's
``lin_vel`` scale) and the joint velocities x 0.05 (12, its ``dof_vel`` scale), zero at an episode start.
They are for an asymmetric critic only (``model.actor_obs: 921`` keeps them from the policy); the paper's
robot policy does not observe them.
"""

from __future__ import annotations

import numpy as np

from .heightgrid import NUM_SCANDOTS
from .robot import NUM_JOINTS

SCANDOT_SETS: int = 6
SCANDOT_INTERVAL: int = 6
JOINT_HISTORY: int = 8
ACTION_HISTORY: int = 2
COMMAND_SCALE: np.ndarray = np.array([2.0, 2.0, 0.25], dtype=np.float32)
ANG_VEL_SCALE: float = 0.25
SCAN_OFFSET: float = 0.3

_SIZES: tuple[tuple[str, int], ...] = (
    ("scandots", SCANDOT_SETS * NUM_SCANDOTS),
    ("commands", 3),
    ("imu", 6),
    ("joint_pos", JOINT_HISTORY * NUM_JOINTS),
    ("actions", ACTION_HISTORY * NUM_JOINTS),
)


def _layout() -> dict[str, tuple[int, int]]:
    """Accumulate the block sizes into (start, size) pairs."""
    out, start = {}, 0
    for name, size in _SIZES:
        out[name] = (start, size)
        start += size
    return out


#: name -> (start, size) of each observation block.
OBS_LAYOUT: dict[str, tuple[int, int]] = _layout()
OBS_SIZE: int = sum(size for _, size in _SIZES)
PRIVILEGED_SIZE: int = 3 + NUM_JOINTS
LIN_VEL_SCALE: float = 2.0
DOF_VEL_SCALE: float = 0.05


def obs_size(privileged: bool = False) -> int:
    """Length of the observation vector, with or without the privileged block."""
    return OBS_SIZE + (PRIVILEGED_SIZE if privileged else 0)


def privileged_values(lin_vel: np.ndarray, dof_vel: np.ndarray) -> np.ndarray:
    """The privileged block [E, 15] from base-frame linear velocities [E, 3] and joint velocities [E, 12]."""
    return np.concatenate([lin_vel * LIN_VEL_SCALE, dof_vel * DOF_VEL_SCALE], axis=-1).astype(np.float32)


def obs_layout() -> dict[str, slice]:
    """name -> slice of each observation block (what the DPNet MLP's encoders read)."""
    return {name: slice(start, start + size) for name, (start, size) in OBS_LAYOUT.items()}


class ObservationHistory:
    """Ring buffers of scandots, joint positions and actions for E lockstep robots."""

    def __init__(self, num_envs: int) -> None:
        """Allocate the buffers for ``num_envs`` robots."""
        self.num_envs = num_envs
        self._scan_len = (SCANDOT_SETS - 1) * SCANDOT_INTERVAL + 1
        self.scans = np.zeros((num_envs, self._scan_len, NUM_SCANDOTS), dtype=np.float32)
        self.joints = np.zeros((num_envs, JOINT_HISTORY, NUM_JOINTS), dtype=np.float32)
        self.actions = np.zeros((num_envs, ACTION_HISTORY, NUM_JOINTS), dtype=np.float32)
        self._head = 0  # index of the present scan in the ring
        self._scan_offsets = np.arange(SCANDOT_SETS) * SCANDOT_INTERVAL

    def reset(self, ids: np.ndarray, scans: np.ndarray, joint_pos: np.ndarray) -> None:
        """Start the histories of robots ``ids`` from their first readings (past actions zero)."""
        self.scans[ids] = scans[:, None, :]
        self.joints[ids] = joint_pos[:, None, :]
        self.actions[ids] = 0.0

    def push(self, scans: np.ndarray, joint_pos: np.ndarray, actions: np.ndarray) -> None:
        """Add the readings of one policy step for all robots (after the physics step of ``actions``)."""
        self._head = (self._head + 1) % self._scan_len
        self.scans[:, self._head] = scans
        self.joints[:, 1:] = self.joints[:, :-1]
        self.joints[:, 0] = joint_pos
        self.actions[:, 1:] = self.actions[:, :-1]
        self.actions[:, 0] = actions

    def build(self, commands: np.ndarray, imu: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Assemble the flat observations [E, OBS_SIZE] from the histories and this step's commands/IMU."""
        if out is None:
            out = np.empty((self.num_envs, OBS_SIZE), dtype=np.float32)
        idx = (self._head - self._scan_offsets) % self._scan_len
        s, n = OBS_LAYOUT["scandots"]
        out[:, s:s + n] = self.scans[:, idx].reshape(self.num_envs, -1)
        s, n = OBS_LAYOUT["commands"]
        out[:, s:s + n] = commands * COMMAND_SCALE
        s, n = OBS_LAYOUT["imu"]
        out[:, s:s + n] = imu
        s, n = OBS_LAYOUT["joint_pos"]
        out[:, s:s + n] = self.joints.reshape(self.num_envs, -1)
        s, n = OBS_LAYOUT["actions"]
        out[:, s:s + n] = self.actions.reshape(self.num_envs, -1)
        return out


def scandot_values(base_z: np.ndarray, terrain_heights: np.ndarray) -> np.ndarray:
    """Scandot observation values [E, P] from base heights [E] and terrain heights at the points [E, P]."""
    return np.clip(base_z[:, None] - SCAN_OFFSET - terrain_heights, -1.0, 1.0).astype(np.float32)
