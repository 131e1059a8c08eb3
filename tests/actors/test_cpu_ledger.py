"""The actor's part of the CPU-time ledger: the environments' own timers, the vector env's, the heartbeat."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from actors.actor import Actor
from actors.vector import LockstepEnvs
from learner.transport.control_server import small_scalars
from protocol.cputime import ACTOR_COMPONENTS, STATUS_PREFIX, clock


def test_lockstep_envs_account_their_cpu_within_the_threads_clock(nle_tmp: Path) -> None:
    rng = np.random.default_rng(0)
    c0 = clock()
    with LockstepEnvs.from_task("MiniHack-Room-Random-5x5-v0", "glyph-crop", 2, seed=3, max_episode_steps=5) as vec:
        vec.reset()
        for _ in range(40):  # episodes of at most 5 steps: auto-resets happen
            vec.step(rng.integers(0, 8, size=2))
        cpu = vec.cpu_seconds()
    spent = clock() - c0
    assert set(cpu) == {"env_step", "env_reset", "obs", "env_loop"} <= set(ACTOR_COMPONENTS)
    assert all(v >= 0 for v in cpu.values())
    assert cpu["env_step"] > 0 and cpu["env_reset"] > 0 and cpu["obs"] > 0
    assert sum(cpu.values()) <= spent  # construction and closing are outside reset/step: strictly less


def test_an_actors_heartbeat_carries_the_whole_ledger_through_the_registrys_bounds() -> None:
    actor = Actor("tcp://127.0.0.1:1", name="ledger")  # never started: no sockets are used
    try:
        status = actor._status()
    finally:
        actor.ctx.destroy(linger=0)
    wanted = {f"{STATUS_PREFIX}{c}" for c in (*ACTOR_COMPONENTS, "process")}
    assert wanted <= set(status)
    assert small_scalars(status) == status  # the learner keeps every field (at most 16 short scalars)


def test_the_quadruped_batch_accounts_its_step_and_reset() -> None:
    from actors.quadruped_vector import BatchedQuadrupedEnvs

    envs = BatchedQuadrupedEnvs("dpnet/Go1-Flat-v0", 2, seed=1, max_episode_steps=5)
    try:
        c0 = clock()
        envs.reset()
        for _ in range(8):
            envs.step(np.zeros((2, 12)))
        spent = clock() - c0
        cpu = envs.cpu_seconds()
    finally:
        envs.close()
    assert set(cpu) == {"env_step", "env_reset", "env_loop"}
    assert cpu["env_step"] > 0 and cpu["env_reset"] > 0 and cpu["env_loop"] >= 0
    assert sum(cpu.values()) <= spent
