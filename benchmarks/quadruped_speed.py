"""Quadruped simulation throughput per CPU core, for each terrain at one difficulty.

Two numbers per terrain and physics backend, in policy steps per second (one policy step = 4 physics steps of
5 ms, i.e. 20 ms of simulated time):
- ``physics``: ``PhysicsBatch.step`` only (PD targets held for the decimation; MuJoCo's work);
- ``env``: the full ``QuadrupedBatch.step`` (physics + state read-out, commands, rewards, terminations,
  scandots from the height grid, observation assembly, auto-reset).
Rates are computed from the process CPU time (``time.process_time``), so a shared machine does not lower
them; wall-clock rates are recorded too. BLAS/OpenMP are pinned to one thread before numpy is imported.
The actor-with-policy rate is measured elsewhere.

Usage: ``python benchmarks/quadruped_speed.py [--num-envs 32] [--steps 200] [--difficulty 5]``; writes
``benchmarks/results/quadruped_speed.json`` and prints a table.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from actors.envs.quadruped import TERRAINS, QuadrupedBatch, QuadrupedConfig  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "quadruped_speed.json"


def _timed(fn, steps: int) -> tuple[float, float]:
    """Run ``fn(k)`` for ``steps`` iterations; return (cpu seconds, wall seconds)."""
    cpu, wall = time.process_time(), time.perf_counter()
    for k in range(steps):
        fn(k)
    return time.process_time() - cpu, time.perf_counter() - wall


def measure(terrain: str, backend: str, num_envs: int, steps: int, difficulty: float, seed: int = 0) -> dict:
    """Physics-only and full-step rates of one terrain and backend."""
    cfg = QuadrupedConfig(physics_backend=backend)
    batch = QuadrupedBatch(terrain, num_envs, difficulty, seed=seed, config=cfg)
    rng = np.random.default_rng(seed)
    actions = rng.normal(0.0, 0.5, size=(steps, num_envs, 12))
    for k in range(20):  # leave the spawn drop behind
        batch.step(actions[k])
    targets = batch.default_joint_pos + cfg.robot.action_scale * actions
    phys_cpu, phys_wall = _timed(lambda k: batch.physics.step(targets[k]), steps)
    env_cpu, env_wall = _timed(lambda k: batch.step(actions[k]), steps)
    n = steps * num_envs
    return {
        "physics_steps_per_s": n / phys_cpu, "env_steps_per_s": n / env_cpu,
        "physics_steps_per_s_wall": n / phys_wall, "env_steps_per_s_wall": n / env_wall,
        "mj_steps_per_s": n * cfg.robot.decimation / phys_cpu, "overhead_fraction": 1.0 - phys_cpu / env_cpu,
        "terrain_geoms": {k: v for k, v in batch.scene.geom_counts.items() if v},
    }


def main(argv: list[str] | None = None) -> int:
    """Measure every terrain, write the JSON file and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=32)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--difficulty", type=float, default=5.0)
    parser.add_argument("--terrains", nargs="*", default=list(TERRAINS))
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    results: dict[str, dict] = {}
    for terrain in args.terrains:
        results[terrain] = {b: measure(terrain, b, args.num_envs, args.steps, args.difficulty)
                            for b in ("loop", "rollout")}
    report = {
        "description": "policy steps (20 ms, 4 physics steps) per second per CPU core, from process CPU time",
        "mujoco": mujoco.__version__, "numpy": np.__version__, "python": platform.python_version(),
        "machine": platform.processor() or platform.machine(), "cpu_count": os.cpu_count(),
        "num_envs": args.num_envs, "steps": args.steps, "difficulty": args.difficulty,
        "default_backend": "rollout", "results": results,
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    header = (f"{'terrain':12s} {'backend':8s} {'physics/s':>10s} {'env/s':>9s} {'overhead':>9s} "
              f"{'mj_step/s':>10s}")
    print(f"Go1 policy steps per second per core, difficulty {args.difficulty}, {args.num_envs} envs")
    print(header)
    for terrain, by_backend in results.items():
        for backend, r in by_backend.items():
            print(f"{terrain:12s} {backend:8s} {r['physics_steps_per_s']:10.0f} {r['env_steps_per_s']:9.0f} "
                  f"{100 * r['overhead_fraction']:8.1f}% {r['mj_steps_per_s']:10.0f}")
    print(f"written to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
