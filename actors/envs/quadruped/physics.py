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
        self._groups: list[tuple[mujoco.MjModel, mujoco.MjData, np.ndarray]] = []  # see split()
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

    def step(self, ctrl: np.ndarray, rows: np.ndarray | None = None) -> None:
        """Hold controls ``ctrl`` [E, nu] for ``decimation`` physics steps on every robot, or only on robots
        ``rows`` (the others keep their state; each robot's trajectory does not depend on which others are
        stepped with it: ``rollout`` starts every row from its own state with a cold warm start)."""
        if self.backend == "rollout" and self._groups:
            wanted = np.ones(self.num_envs, dtype=bool) if rows is None else np.isin(np.arange(self.num_envs), rows)
            for model, data, members in self._groups:
                self._rollout_rows(model, data, ctrl, members[wanted[members]])
            return
        if self.backend == "rollout":
            if rows is None:
                self._ctrl[:, 0] = ctrl
                rollout.rollout(
                    self.model, self.datas[0], self.state, self._ctrl, nstep=self.decimation,
                    state=self._state_out, sensordata=self._sensor_out,
                )
                self.state[:] = self._state_out[:, -1]
                self.sensordata[:] = self._sensor_out[:, -1]
                return
            self._rollout_rows(self.model, self.datas[0], ctrl, np.asarray(rows, dtype=np.int64))
            return
        model, n = self.model, self.decimation
        for i in (range(self.num_envs) if rows is None else np.asarray(rows).tolist()):
            d = self.datas[i]
            d.ctrl[:] = ctrl[i]
            mujoco.mj_step(model, d, nstep=n)
            self.qpos[i] = d.qpos
            self.qvel[i] = d.qvel
            self.sensordata[i] = d.sensordata

    def _rollout_rows(self, model: mujoco.MjModel, data: mujoco.MjData, ctrl: np.ndarray, rows: np.ndarray) -> None:
        """Step robots ``rows`` against ``model`` in one rollout call."""
        k = len(rows)
        if k == 0:
            return
        self._ctrl[:k, 0] = ctrl[rows]
        rollout.rollout(
            model, data, self.state[rows], self._ctrl[:k], nstep=self.decimation,
            state=self._state_out[:k], sensordata=self._sensor_out[:k],
        )
        self.state[rows] = self._state_out[:k, -1]
        self.sensordata[rows] = self._sensor_out[:k, -1]

    def split(self, models: list[mujoco.MjModel], model_of: np.ndarray) -> None:
        """From now on step robot ``i`` against ``models[model_of[i]]``: the same robot in another static
        world (e.g. ``terrain_map.column_world``, fewer geoms), same state layout (rollout backend only)."""
        if self.backend != "rollout":
            raise ValueError("split() needs the rollout backend")
        for m in models:
            if (m.nq, m.nv, m.nu, m.nsensordata) != (self.model.nq, self.model.nv, self.model.nu,
                                                     self.model.nsensordata):
                raise ValueError("split(): the models must hold the same robot (nq, nv, nu, sensors)")
        model_of = np.asarray(model_of, dtype=np.int64)
        self._groups = [(m, mujoco.MjData(m), np.flatnonzero(model_of == g)) for g, m in enumerate(models)]

    def data_of(self, i: int) -> mujoco.MjData:
        """An MjData holding robot ``i``'s current state (forward kinematics done), e.g. for rendering."""
        d = self.datas[i] if self.backend == "loop" else self.datas[0]
        if self.backend == "rollout":
            mujoco.mj_setState(self.model, d, self.state[i], self._spec)
        mujoco.mj_forward(self.model, d)
        return d
