"""Env-only steps/s of MiniHack observation presets (random legal actions, one process, one core).

Alternates short bursts of the presets' envs (built once) over several rounds so a busy machine slows
them alike, and reports the median burst per (task, preset), both per wall-clock second and per CPU second of this process (the latter is
what one free core would give when other processes share the machine):

    python benchmarks/env_speed.py [--tasks Room-Random-5x5 Corridor-R2] [--presets glyph-crop glyph-map]
                                   [--seconds 1] [--rounds 15] [--envs 8]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def burst(envs, n_act: int, rng: np.random.Generator, seconds: float) -> tuple[float, float]:
    """(steps per wall second, steps per CPU second) of ``seconds`` CPU seconds of random actions."""
    num_envs = len(envs.envs)
    steps, t0, c0 = 0, time.perf_counter(), time.process_time()
    while time.process_time() - c0 < seconds:
        envs.step(rng.integers(0, n_act, num_envs))
        steps += num_envs
    return steps / (time.perf_counter() - t0), steps / (time.process_time() - c0)


def compare(task: str, presets: list[str], seconds: float, rounds: int, num_envs: int) -> dict[str, list]:
    """Per preset, ``rounds`` bursts of ``num_envs`` lockstep envs of ``task``, the presets alternating."""
    from actors.vector import LockstepEnvs

    rng = np.random.default_rng(0)
    vecs = {p: LockstepEnvs.from_task(task, p, num_envs, seed=0) for p in presets}
    try:
        for v in vecs.values():
            v.reset()
        out: dict[str, list] = {p: [] for p in presets}
        for _ in range(rounds):
            for p, v in vecs.items():
                out[p].append(burst(v, v.envs[0].num_actions, rng, seconds))
        return out
    finally:
        for v in vecs.values():
            v.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["Room-Random-5x5", "Corridor-R2"])
    parser.add_argument("--presets", nargs="+", default=["glyph-crop", "glyph-map"])
    parser.add_argument("--seconds", type=float, default=1.0)
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--envs", type=int, default=8)
    args = parser.parse_args()
    results: dict[tuple[str, str], list[tuple[float, float]]] = {}
    for task in args.tasks:
        for preset, values in compare(f"MiniHack-{task}-v0", args.presets, args.seconds, args.rounds,
                                      args.envs).items():
            results[(task, preset)] = values
    print("| task | preset | steps per CPU second (median) | range over bursts | per wall second (median) |")
    print("|---|---|---|---|---|")
    for (task, preset), values in results.items():
        wall, cpu = [v[0] for v in values], [v[1] for v in values]
        print(f"| {task} | {preset} | {statistics.median(cpu):,.0f} | {min(cpu):,.0f}-{max(cpu):,.0f} | "
              f"{statistics.median(wall):,.0f} |")


if __name__ == "__main__":
    main()
