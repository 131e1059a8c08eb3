"""Env-only steps/s of MiniHack observation presets (random legal actions, one process, one core).

Three variants per (task, preset), each E envs stepped one after another with random actions and reset
where an episode ends:

- ``dpnet``: our lockstep envs (``actors.vector.LockstepEnvs``: ``MiniHackEnv`` on its default path, the
  preset's array stacked into one batch, episode bookkeeping);
- ``dpnet-ref``: the same with ``fast=False`` (MiniHack's own ``step``/``reset``: the path before issue 16);
- ``minihack``: raw MiniHack as its users get it, ``gym.make(id, observation_keys=<the preset's MiniHack
  keys>)`` (``glyphs_crop``; ``glyphs``, ``glyphs_crop``, ``blstats``; ``pixel_crop`` for pixel84), stepping
  and resetting only: no transform, no batch.

The variants' bursts alternate over several rounds so a busy machine slows them alike; the table gives the
median burst per CPU second of this process (what one free core would give) and per wall second, and
each variant's ratio to raw MiniHack:

    python benchmarks/env_speed.py [--tasks Room-Random-5x5 Corridor-R2] [--presets glyph-crop glyph-map]
                                   [--variants dpnet dpnet-ref minihack] [--seconds 1] [--rounds 15]
                                   [--envs 8] [--out benchmarks/results/env_speed.json]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
import warnings

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

VARIANTS = ("dpnet", "dpnet-ref", "minihack")
RAW_KEYS = {"glyph-crop": ("glyphs_crop",), "glyph-map": ("glyphs", "glyphs_crop", "blstats"),
            "pixel84": ("pixel_crop",)}


class RawMiniHack:
    """``num_envs`` envs from ``gym.make``, stepped in turn and reset where an episode ends."""

    def __init__(self, env_id: str, keys: tuple[str, ...], num_envs: int) -> None:
        import gymnasium as gym

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import minihack  # noqa: F401  (registers the ids)

            self.envs = [gym.make(env_id, observation_keys=keys) for _ in range(num_envs)]
        self.num_actions = int(self.envs[0].action_space.n)

    def reset(self) -> None:
        for env in self.envs:
            env.reset()

    def step(self, actions: np.ndarray) -> None:
        for env, action in zip(self.envs, actions):
            _, _, terminated, truncated, _ = env.step(int(action))
            if terminated or truncated:
                env.reset()

    def close(self) -> None:
        for env in self.envs:
            env.close()


def build(variant: str, task: str, preset: str, num_envs: int):
    """The variant's batch of ``num_envs`` envs, its action count and whether its envs took the direct path
    (None for raw MiniHack; False for a tree from before the direct path, where ``dpnet`` is the old path)."""
    if variant == "minihack":
        raw = RawMiniHack(task, RAW_KEYS[preset], num_envs)
        return raw, raw.num_actions, None
    from actors.envs.minihack import make_minihack
    from actors.vector import LockstepEnvs

    if variant == "dpnet":
        vec = LockstepEnvs.from_task(task, preset, num_envs, seed=0)
    else:
        vec = LockstepEnvs([make_minihack(task, preset, seed=i, fast=False) for i in range(num_envs)])
    return vec, vec.envs[0].num_actions, all(getattr(env, "fast_path", False) for env in vec.envs)


def burst(envs, n_act: int, rng: np.random.Generator, seconds: float) -> tuple[float, float]:
    """(steps per wall second, steps per CPU second) of ``seconds`` CPU seconds of random actions."""
    num_envs = len(envs.envs)
    steps, t0, c0 = 0, time.perf_counter(), time.process_time()
    while time.process_time() - c0 < seconds:
        envs.step(rng.integers(0, n_act, num_envs))
        steps += num_envs
    return steps / (time.perf_counter() - t0), steps / (time.process_time() - c0)


def compare(task: str, presets: list[str], variants: list[str], seconds: float, rounds: int,
            num_envs: int) -> dict[tuple[str, str], tuple[bool | None, list[tuple[float, float]]]]:
    """Per (preset, variant): the direct-path flag and ``rounds`` bursts of ``num_envs`` envs of ``task``,
    all of them alternating."""
    rng = np.random.default_rng(0)
    built = {(p, v): build(v, task, p, num_envs) for p in presets for v in variants}
    try:
        for envs, _, _ in built.values():
            envs.reset()
        out: dict[tuple[str, str], list[tuple[float, float]]] = {k: [] for k in built}
        for _ in range(rounds):
            for key, (envs, n_act, _) in built.items():
                out[key].append(burst(envs, n_act, rng, seconds))
        return {key: (built[key][2], values) for key, values in out.items()}
    finally:
        for envs, _, _ in built.values():
            envs.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["Room-Random-5x5", "Corridor-R2"])
    parser.add_argument("--presets", nargs="+", default=["glyph-crop", "glyph-map"], choices=sorted(RAW_KEYS))
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    parser.add_argument("--seconds", type=float, default=1.0)
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--envs", type=int, default=8)
    parser.add_argument("--out", default=None, help="write the figures as JSON here")
    args = parser.parse_args()
    load_before = os.getloadavg()
    rows = []
    for task in args.tasks:
        results = compare(f"MiniHack-{task}-v0", args.presets, args.variants, args.seconds, args.rounds, args.envs)
        for (preset, variant), (direct, values) in results.items():
            wall, cpu = [v[0] for v in values], [v[1] for v in values]
            rows.append({"task": task, "preset": preset, "variant": variant, "direct_path": direct,
                         "cpu_median": statistics.median(cpu), "cpu_min": min(cpu), "cpu_max": max(cpu),
                         "wall_median": statistics.median(wall), "bursts": values})
    raw = {(r["task"], r["preset"]): r for r in rows if r["variant"] == "minihack"}
    print("| task | preset | variant (direct path) | steps per CPU second (median) | range over bursts | "
          "per wall second (median) | per CPU second / raw MiniHack |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        base = raw.get((r["task"], r["preset"]))
        r["vs_minihack"] = r["cpu_median"] / base["cpu_median"] if base else None
        ratio = f"{r['vs_minihack']:.2f}" if base else "-"
        flag = "" if r["direct_path"] is None else f" ({'yes' if r['direct_path'] else 'no'})"
        print(f"| {r['task']} | {r['preset']} | {r['variant']}{flag} | {r['cpu_median']:,.0f} | "
              f"{r['cpu_min']:,.0f}-{r['cpu_max']:,.0f} | {r['wall_median']:,.0f} | {ratio} |")
    load_after = os.getloadavg()
    print(f"load average before {load_before[0]:.2f}, after {load_after[0]:.2f}")
    if args.out:
        meta = {"command": " ".join(sys.argv), "envs": args.envs, "seconds": args.seconds, "rounds": args.rounds,
                "loadavg_before": load_before, "loadavg_after": load_after, "cpus": os.cpu_count(),
                "python": platform.python_version(), "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
        with open(args.out, "w") as f:
            json.dump({"meta": meta, "rows": rows}, f, indent=1)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
