"""Actor steps/s with policy inference on the Go1 terrains (issue 6 benchmark, third column).

Per terrain at difficulty 5: one actor's inner loop -- a batched policy forward (the locomotion-quick
MLP, 128x128 with observation normalisation) and one step of a 32-robot MuJoCo batch -- on one core.
Compare with benchmarks/results/quadruped_speed.json (physics only, full env step).

    python benchmarks/quadruped_actor.py [--seconds 10] [--envs 32]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import save_results  # noqa: E402

TERRAINS = {"flat": "Flat", "slope": "Slope", "stairs": "Stairs", "gap": "Gap", "climb": "Climb",
            "hurdle": "Hurdle", "tilted_ramp": "TiltedRamp"}


def actor_sps(env_id: str, seconds: float, envs: int) -> float:
    """Steps/s of policy forward + batched env step on one core."""
    import gymnasium as gym
    import numpy as np

    from actors.policy import ActorPolicy
    from actors.quadruped_vector import BatchedQuadrupedEnvs
    from actors.envs.tasks import TaskSetInfo

    vec = BatchedQuadrupedEnvs(env_id, envs, {"difficulty": 5.0}, seed=0)
    info = TaskSetInfo(vec.observation_space, gym.spaces.Box(-1, 1, (12,), np.float32), None, {})
    pol = ActorPolicy({"arch": "mlp", "hidden": [128, 128], "normalize_obs": True}, info.space_meta(), 0)
    pol.version = 0
    obs = vec.reset()
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        a, _lp, _out = pol.act(obs)
        obs = vec.step(a).obs
        steps += envs
    rate = steps / (time.perf_counter() - t0)
    vec.close()
    return rate


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--envs", type=int, default=32)
    args = p.parse_args()
    import torch

    torch.set_num_threads(1)
    out = {"settings": vars(args), "actor_steps_per_s": {}}
    print("| terrain | actor steps/s (policy + env, one core) |\n|---|---|")
    for terrain, name in TERRAINS.items():
        rate = actor_sps(f"dpnet/Go1-{name}-v0", args.seconds, args.envs)
        out["actor_steps_per_s"][terrain] = rate
        print(f"| {terrain} | {rate:,.0f} |", flush=True)
    print(f"written to {save_results('quadruped_actor', out)}")


if __name__ == "__main__":
    main()
