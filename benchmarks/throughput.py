"""Throughput of dpnet on this machine (issue 2 benchmark).

Measures, in one run: env-only steps/s (random legal actions), actor steps/s with batched policy
inference, learner samples/s on synthetic batches, and end-to-end SPS of `dpnet run` over 3 minutes
from a fresh start, for both observation presets, with the peers' 213k-parameter glyph model
(the `cnn` arch defaults; for pixel84 the same conv stack on pixels). Prints a table and writes
benchmarks/results/throughput.json.

    python benchmarks/throughput.py [--seconds 180] [--presets glyph-crop pixel84] [--quick]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

from typing import Any

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import PEER_MODEL, RESULTS, bench_dir, run_dpnet, save_results  # noqa: E402

TASK = "MiniHack-Room-Random-5x5-v0"
#: pixel84 gets the same conv stack with stride 2 (84 -> 41 -> 20): with stride 1 the FC layer alone would
#: hold 26M parameters (32 x 80 x 80 inputs), which measures that layer rather than the pipe.
MODELS = {"glyph-crop": PEER_MODEL, "pixel84": {"arch": "cnn", "channels": [32, 32], "stride": 2, "hidden": [128]}}


def _spaces(preset: str):
    from actors.envs.tasks import TaskSpecLite, describe_task_set

    return describe_task_set([TaskSpecLite("room", TASK, {}, None)], preset)


def env_only(preset: str, seconds: float, num_envs: int) -> float:
    """Steps/s of E lockstep envs with random legal actions (one process, one core)."""
    from actors.vector import LockstepEnvs

    rng = np.random.default_rng(0)
    with LockstepEnvs.from_task(TASK, preset, num_envs, seed=0) as envs:
        n_act = envs.envs[0].num_actions
        envs.reset()
        steps, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            envs.step(rng.integers(0, n_act, num_envs))
            steps += num_envs
        return steps / (time.perf_counter() - t0)


def actor_steps(preset: str, seconds: float, num_envs: int) -> float:
    """Steps/s of E lockstep envs driven by one batched policy forward per step (the actor's inner loop)."""
    import torch

    from actors.policy import ActorPolicy
    from actors.vector import LockstepEnvs

    info = _spaces(preset)
    pol = ActorPolicy(MODELS[preset], info.space_meta(), 0)
    pol.set_mask(info.masks["room"])
    with LockstepEnvs.from_task(TASK, preset, num_envs, seed=0) as envs:
        obs = envs.reset()
        steps, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            a, _lp, _out = pol.act(obs)
            obs = envs.step(info.union.to_local(TASK, a)).obs
            steps += num_envs
        return steps / (time.perf_counter() - t0)


def random_batch(obs_space: Any, actions: int, unroll: int = 20, batch: int = 32) -> Any:
    """A learner :class:`~learner.transport.batching.Batch` of random observations of ``obs_space`` (glyph ids
    or pixels), random actions of ``actions`` and rewards, episode ends at 10% of the steps; seeded."""
    import torch

    from learner.transport.batching import Batch

    shape, dtype = obs_space.shape, obs_space.dtype
    high = 5976 if np.issubdtype(dtype, np.integer) and dtype != np.uint8 else 255
    tdtype = getattr(torch, np.dtype(dtype).name)
    g = torch.Generator().manual_seed(0)
    T, B, A = unroll, batch, int(actions)
    return Batch(obs=torch.randint(0, high, (T + 1, B, *shape), generator=g).to(tdtype),
                 actions=torch.randint(0, A, (T, B), generator=g), behaviour_logp=torch.full((T, B), -float(np.log(A))),
                 rewards=torch.rand(T, B, generator=g), terminated=torch.rand(T, B, generator=g) < 0.1,
                 truncated=torch.zeros(T, B, dtype=torch.bool), trunc_obs=torch.zeros((0, *shape)).to(tdtype),
                 trunc_index=torch.zeros((0, 2), dtype=torch.int64), mask=torch.ones(B, A, dtype=torch.bool),
                 tasks=["room"] * B, versions=torch.zeros(B, dtype=torch.int64))


def learner_samples(preset: str, seconds: float, batch: int = 32, unroll: int = 20) -> float:
    """Samples/s of the learner's update (forward, V-trace, backward, RMSProp) on synthetic batches."""
    from learner.models import build_model
    from learner.algo.update import make_optimizer

    info = _spaces(preset)
    model = build_model(MODELS[preset], info.obs_space, info.action_space)
    opt = make_optimizer(model, "rmsprop", 6e-4, 0.01, 0.99, 0.0, (0.9, 0.999), 0.0)
    T, B = unroll, batch
    b = random_batch(info.obs_space, info.action_space.n, T, B)
    return update_rate(model, opt, b, seconds, warmup=2)


def update_rate(model: Any, opt: Any, batch: Any, seconds: float, warmup: int = 2,
                clock: Any = time.perf_counter) -> float:
    """Samples/s of ``apply_update`` (default loss, reward clip 1, gradient clip 40) on ``batch``, timed by
    ``clock`` (wall by default; ``time.thread_time`` for CPU) after ``warmup`` updates."""
    from learner.algo.losses import LossConfig
    from learner.algo.update import apply_update

    cfg = LossConfig()
    for _ in range(warmup):
        apply_update(model, opt, batch, cfg, 1.0, 40.0)
    n, t0 = 0, clock()
    while clock() - t0 < seconds:
        apply_update(model, opt, batch, cfg, 1.0, 40.0)
        n += batch.rewards.numel()
    return n / (clock() - t0)


def forward_cpu_us(model: Any, obs: Any, seconds: float, warmup: int = 5) -> float:
    """Thread-CPU microseconds of one ``model(obs)`` under ``torch.inference_mode`` (an actor's step)."""
    import torch

    with torch.inference_mode():
        for _ in range(warmup):
            model(obs)
        n, t0 = 0, time.thread_time()
        while time.thread_time() - t0 < seconds:
            model(obs)
            n += 1
    return (time.thread_time() - t0) / n * 1e6


def end_to_end(preset: str, seconds: float, actors: int, envs: int) -> dict:
    """`dpnet run` for ``seconds`` from a fresh start: env steps / wall seconds (start-up included)."""
    config = {"name": f"throughput-{preset}", "seed": 1, "tasks": [{"id": TASK, "type": "room"}],
              "env": {"observation": preset}, "actors": {"count": actors, "envs_per_actor": envs, "unroll_length": 20},
              "learner": {"batch_size": 32, "log_every_s": 10}, "model": MODELS[preset],
              "curriculum": {"steps_per_task": 50_000_000}}
    run_dir = tempfile.mkdtemp(dir=bench_dir(), prefix=f"dpnet-throughput-{preset}-")
    res = run_dpnet(config, run_dir, max_seconds=seconds)
    m = [r for r in res["metrics"] if "perf/sps" in r]
    steps = max((r["step"] for r in m), default=0)
    steady = [r["perf/sps"] for r in m[1:-1]]
    return {"env_steps": steps, "wall_s": res["wall_s"], "sps_from_start": steps / seconds,
            "sps_steady_median": float(np.median(steady)) if steady else 0.0, "run_dir": run_dir}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=180.0, help="end-to-end run length")
    p.add_argument("--micro-seconds", type=float, default=10.0, help="length of each micro benchmark")
    p.add_argument("--presets", nargs="+", default=["glyph-crop", "pixel84"])
    p.add_argument("--actors", type=int, default=2)
    p.add_argument("--envs", type=int, default=16)
    p.add_argument("--merge", action="store_true", help="keep the other presets' figures already in the results file")
    args = p.parse_args()
    import torch

    torch.set_num_threads(1)
    peers = {"Sample Factory 2.1.1 APPO (2x8 envs)": 2039, "TorchBeast monobeast": 1432, "RLlib 2.60 IMPALA": 910}
    results = {"settings": vars(args), "peers_reported_sps": peers, "models": MODELS, "presets": {}}
    if args.merge and os.path.exists(os.path.join(RESULTS, "throughput.json")):
        with open(os.path.join(RESULTS, "throughput.json"), encoding="utf-8") as f:
            results["presets"].update(json.load(f).get("presets", {}))
    for preset in args.presets:
        print(f"[{preset}] micro benchmarks ({args.micro_seconds:.0f} s each)", flush=True)
        r = {"env_only_sps_per_core": env_only(preset, args.micro_seconds, args.envs)}
        r["actor_sps_per_core"] = actor_steps(preset, args.micro_seconds, args.envs)
        r["learner_samples_per_s"] = learner_samples(preset, args.micro_seconds)
        print(f"  env-only {r['env_only_sps_per_core']:,.0f}/s per core, actor {r['actor_sps_per_core']:,.0f}/s per "
              f"core, learner {r['learner_samples_per_s']:,.0f} samples/s", flush=True)
        print(f"[{preset}] dpnet run for {args.seconds:.0f} s", flush=True)
        r["end_to_end"] = e2e = end_to_end(preset, args.seconds, args.actors, args.envs)
        ceiling = r["env_only_sps_per_core"] * (os.cpu_count() or 1)
        e2e["fraction_of_env_only_ceiling"] = e2e["sps_from_start"] / ceiling
        results["presets"][preset] = r
        save_results("throughput", results)
    print("\n| preset | env-only /core | actor /core | learner samples/s | dpnet run SPS (3 min from start) | "
          "steady SPS | of env-only ceiling |")
    print("|---|---|---|---|---|---|---|")
    for preset, r in results["presets"].items():
        e = r["end_to_end"]
        print(f"| {preset} | {r['env_only_sps_per_core']:,.0f} | {r['actor_sps_per_core']:,.0f} | "
              f"{r['learner_samples_per_s']:,.0f} | {e['sps_from_start']:,.0f} | {e['sps_steady_median']:,.0f} | "
              f"{100 * e['fraction_of_env_only_ceiling']:.0f}% |")
    print("peers (reported on this machine type, glyph model): " + ", ".join(f"{k} {v:,}" for k, v in peers.items()))
    print(f"written to {save_results('throughput', results)}")


if __name__ == "__main__":
    main()
