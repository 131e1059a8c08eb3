"""Stepping E simulations of one MjModel in one process: two interchangeable backends.

- ``"loop"``: one ``MjData`` per robot and ``mujoco.mj_step(model, data, nstep=decimation)`` per robot and
  policy step (one Python call per robot), then the state is gathered into batch arrays. Each robot keeps
  its solver warm start.
- ``"rollout"``: the robots' states live in one ``[E, nstate]`` array and ``mujoco.rollout.rollout`` steps
  all of them ``decimation`` times in a single C call on the calling thread (controls are held over the
  substeps, which is exactly the PD-target hold of legged_gym's decimation loop). It starts each call from a
  cold solver warm start.

Both expose the same batch views (``qpos``, ``qvel``, ``sensordata``) after each step.
``benchmarks/quadruped_speed.py`` measures the two; ``"auto"`` picks ``rollout``, the faster one there.
Neither starts threads: the calling process decides its BLAS/OpenMP threads (the actor sets them to one).
"""

from __future__ import annotations

import mujoco
import numpy as np
from mujoco import rollout

BACKENDS: tuple[str, ...] = ("loop", "rollout")


class PhysicsBatch:
    """E robots of one model; ``step(ctrl)`` advances every robot by ``decimation`` physics steps."""

    def __init__(self, model: mujoco.MjModel, num_envs: int, decimation: int, backend: str = "auto") -> None:
        """Allocate the robots' data for ``backend`` in ``BACKENDS`` (or ``"auto"``)."""
        if backend == "auto":
            backend = "rollout"
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS} or 'auto', got {backend!r}")
        self.model = model
        self.num_envs = num_envs
        self.decimation = decimation
        self.backend = backend
        nq, nv, ns, nu = model.nq, model.nv, model.nsensordata, model.nu
        self._spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.nstate = mujoco.mj_stateSize(model, self._spec)
        self._qpos_at = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_TIME)
        self._qvel_at = self._qpos_at + nq
        self.sensordata = np.zeros((num_envs, ns))
        self._ctrl = np.zeros((num_envs, 1, nu))
        if backend == "loop":
            self.datas = [mujoco.MjData(model) for _ in range(num_envs)]
            self.qpos = np.zeros((num_envs, nq))
            self.qvel = np.zeros((num_envs, nv))
        else:
            self.datas = [mujoco.MjData(model)]
            self.state = np.zeros((num_envs, self.nstate))
            mujoco.mj_getState(model, self.datas[0], self.state[0], self._spec)
            self.state[:] = self.state[0]
            self._state_out = np.zeros((num_envs, decimation, self.nstate))
            self._sensor_out = np.zeros((num_envs, decimation, ns))
            self.qpos = self.state[:, self._qpos_at:self._qpos_at + nq]
            self.qvel = self.state[:, self._qvel_at:self._qvel_at + nv]

    def set_state(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Place robots ``ids`` at ``qpos`` [n, nq] with ``qvel`` [n, nv] (their sensor rows are cleared)."""
        self.sensordata[ids] = 0.0
        if self.backend == "rollout":
            self.qpos[ids] = qpos
            self.qvel[ids] = qvel
            return
        for k, i in enumerate(np.asarray(ids).tolist()):
            d = self.datas[i]
            mujoco.mj_resetData(self.model, d)
            d.qpos[:] = qpos[k]
            d.qvel[:] = qvel[k]
            self.qpos[i] = qpos[k]
            self.qvel[i] = qvel[k]

    def step(self, ctrl: np.ndarray) -> None:
        """Hold controls ``ctrl`` [E, nu] for ``decimation`` physics steps on every robot."""
        if self.backend == "rollout":
            self._ctrl[:, 0] = ctrl
            rollout.rollout(
                self.model, self.datas[0], self.state, self._ctrl, nstep=self.decimation,
                state=self._state_out, sensordata=self._sensor_out,
            )
            self.state[:] = self._state_out[:, -1]
            self.sensordata[:] = self._sensor_out[:, -1]
            return
        model, n = self.model, self.decimation
        for i, d in enumerate(self.datas):
            d.ctrl[:] = ctrl[i]
            mujoco.mj_step(model, d, nstep=n)
            self.qpos[i] = d.qpos
            self.qvel[i] = d.qvel
            self.sensordata[i] = d.sensordata

    def data_of(self, i: int) -> mujoco.MjData:
        """An MjData holding robot ``i``'s current state (forward kinematics done), e.g. for rendering."""
        d = self.datas[i] if self.backend == "loop" else self.datas[0]
        if self.backend == "rollout":
            mujoco.mj_setState(self.model, d, self.state[i], self._spec)
        mujoco.mj_forward(self.model, d)
        return d
