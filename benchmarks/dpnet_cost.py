"""Where DPNet's extra time goes on the quick MiniHack model: the learner's update and the actor's forward of
the shipped compact DPNet-CNN, its one-convolution-per-branch variant (``proc_layers: 1``) and its
parameter-matched plain twin, on one thread.

Per network (11 actions, the ten tasks' union; the quick curriculum's RMSProp):

* the learner's samples/s: ``apply_update`` (forward, V-trace, backward, optimiser) on a synthetic batch of
  32 x 20 steps (``benchmarks/throughput.py``'s), thread CPU time;
* an actor's step: CPU microseconds of one 16-observation forward under ``torch.inference_mode``;
* FLOPs per sample (``dpnet model-info``'s count) and the number of convolutions a forward runs;
* the learner update's self-CPU time by operator (``torch.profiler``), the largest few and their share.

With ``--compile`` it also times the actor forward after ``torch.compile`` (inductor, a C++ compiler needed),
with the compile time. It prints a table and writes ``benchmarks/results/dpnet_cost.json``.

    python benchmarks/dpnet_cost.py [--seconds 8] [--profile-updates 10] [--compile]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import ROOT, save_results  # noqa: E402

NETWORKS = {"dpnet": "curricula/models/minihack-quick-glyph.yaml",
            "dpnet proc1": "curricula/models/ablations/minihack-quick-glyph-proc1.yaml",
            "plain twin": "curricula/models/ablations/minihack-quick-glyph-plain-twin.yaml"}
ACTIONS = 11


def build(path: str) -> tuple[Any, Any, Any]:
    """The network of model file ``path`` for the 9x9 glyph crop and 11 actions, with the quick optimiser."""
    import gymnasium as gym
    import numpy as np

    from benchmarks.compare import load_model_block
    from learner.algo.update import make_optimizer
    from learner.models import build_model

    block = load_model_block(os.path.join(ROOT, path))
    obs_space = gym.spaces.Box(0, 5976, (9, 9), dtype=np.int16)
    model = build_model(block, obs_space, gym.spaces.Discrete(ACTIONS))
    return model, make_optimizer(model, "rmsprop", 3e-4, 0.01, 0.99, 0.0, (0.9, 0.999), 0.0), obs_space


def op_shares(model: Any, opt: Any, batch: Any, updates: int, top: int = 6) -> list[dict[str, Any]]:
    """The learner update's largest operators by self-CPU time: name, share of the total, calls per update."""
    from torch.profiler import ProfilerActivity, profile

    from learner.algo.losses import LossConfig
    from learner.algo.update import apply_update

    cfg = LossConfig()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(updates):
            apply_update(model, opt, batch, cfg, 1.0, 40.0)
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events)
    rows = sorted(events, key=lambda e: e.self_cpu_time_total, reverse=True)[:top]
    return [{"op": e.key, "share": e.self_cpu_time_total / total, "calls_per_update": e.count / updates}
            for e in rows]


def measure(name: str, path: str, seconds: float, profile_updates: int, compile_: bool) -> dict[str, Any]:
    """Every figure of one network."""
    import torch

    from benchmarks.throughput import forward_cpu_us, random_batch, update_rate
    from learner.models.info import count_params, forward_flops

    model, opt, obs_space = build(path)
    batch = random_batch(obs_space, ACTIONS)
    obs16 = batch.obs[0, :16]
    convs = sum(isinstance(m, torch.nn.Conv2d) for m in model.modules())
    out: dict[str, Any] = {"model": path, "parameters": count_params(model), "flops_per_sample": forward_flops(model, obs_space),
                           "convolutions": convs, "learner_samples_per_s": update_rate(model, opt, batch, seconds, 3, time.thread_time),
                           "actor_forward16_us": forward_cpu_us(model.eval(), obs16, seconds / 2, 10)}
    model.train()
    out["learner_ops"] = op_shares(model, opt, batch, profile_updates)
    if compile_:
        t0 = time.perf_counter()
        compiled = torch.compile(model.eval())
        with torch.inference_mode():
            compiled(obs16)
        out["compile_s"] = time.perf_counter() - t0
        out["actor_forward16_us_compiled"] = forward_cpu_us(compiled, obs16, seconds / 2, 10)
    print(f"  {name}: {out['learner_samples_per_s']:,.0f} learner samples/s, actor forward "
          f"{out['actor_forward16_us']:,.0f} us", flush=True)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=8.0, help="timing of each learner measurement (forward: half)")
    p.add_argument("--profile-updates", type=int, default=10)
    p.add_argument("--compile", action="store_true", help="also time the actor forward under torch.compile")
    p.add_argument("--out", default="dpnet_cost")
    args = p.parse_args()
    import torch

    torch.set_num_threads(1)
    res = {name: measure(name, path, args.seconds, args.profile_updates, args.compile) for name, path in NETWORKS.items()}
    d, q = res["dpnet"], res["plain twin"]
    lines = ["| network | parameters | FLOPs / sample | convolutions | learner samples/s | actor 16-obs forward (us) |",
             "|---|---|---|---|---|---|"]
    for name, r in res.items():
        lines.append(f"| {name} | {r['parameters']:,} | {r['flops_per_sample']:,} | {r['convolutions']} | "
                     f"{r['learner_samples_per_s']:,.0f} | {r['actor_forward16_us']:,.0f} |")
    lines.append(f"| ratio dpnet / plain | | {d['flops_per_sample'] / q['flops_per_sample']:.2f}x | | "
                 f"{q['learner_samples_per_s'] / d['learner_samples_per_s']:.2f}x slower | "
                 f"{d['actor_forward16_us'] / q['actor_forward16_us']:.2f}x |")
    print("\n".join(lines))
    for name, r in res.items():
        print(f"{name}, learner self-CPU by operator: " + ", ".join(
            f"{o['op']} {o['share']:.0%} ({o['calls_per_update']:.0f}/update)" for o in r["learner_ops"]))
        if "compile_s" in r:
            print(f"{name}, torch.compile: actor forward {r['actor_forward16_us_compiled']:,.0f} us after "
                  f"{r['compile_s']:.0f} s of compiling")
    print("written to", save_results(args.out, {"settings": vars(args), "networks": res, "table": lines}))


if __name__ == "__main__":
    main()
