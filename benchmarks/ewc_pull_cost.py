"""CPU cost of one learner update without EWC, with EWC, and with EWC plus the pull measurement (issue 13).

The quick MiniHack DPNet-CNN (``curricula/models/minihack-quick-glyph.yaml``) on a random 9x9 glyph batch of
the quick config's shape (unroll 20 x batch 32), RMSProp, EWC lambda 100 with ``--snapshots`` stored task
snapshots (random Fisher; the penalty's cost does not depend on the values). Process CPU time per update,
one torch thread, the three variants interleaved ``--repeats`` times; medians. Results:
``benchmarks/results/ewc_pull_cost.json``.

    python benchmarks/ewc_pull_cost.py [--snapshots 10] [--updates 5] [--repeats 5]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from statistics import median

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import ROOT, run_main, save_results  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--snapshots", type=int, default=10)
    p.add_argument("--updates", type=int, default=5, help="updates per timed block")
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    import gymnasium as gym
    import numpy as np
    import torch
    import yaml

    from learner.algo.ewc import EWCState, ewc_penalty
    from learner.algo.losses import LossConfig
    from learner.algo.update import apply_update
    from learner.models import build_model
    from learner.transport.batching import Batch

    torch.set_num_threads(1)
    with open(os.path.join(ROOT, "curricula", "models", "minihack-quick-glyph.yaml"), encoding="utf-8") as f:
        model = build_model(yaml.safe_load(f)["model"], gym.spaces.Box(0, 5976, (9, 9), np.int16),
                            gym.spaces.Discrete(8))
    T, B = 20, 32
    g = torch.Generator().manual_seed(0)
    obs = torch.randint(0, 5976, (T + 1, B, 9, 9), generator=g).to(torch.int16)
    flags = torch.zeros(T, B, dtype=torch.bool)
    batch = Batch(obs=obs, actions=torch.randint(0, 8, (T, B), generator=g), behaviour_logp=torch.full((T, B), -2.0),
                  rewards=torch.randn(T, B, generator=g), terminated=flags, truncated=flags.clone(),
                  trunc_obs=obs[:0, 0], trunc_index=torch.zeros(0, 2, dtype=torch.long), mask=None,
                  tasks=["a"] * B, versions=torch.zeros(B, dtype=torch.int64))
    state = EWCState()
    for k in range(args.snapshots):
        state.add({n: torch.rand(q.shape, generator=g) for n, q in model.named_parameters()},
                  {n: q.detach() + 0.01 for n, q in model.named_parameters()}, f"task{k}", 1)
    extra = (lambda m: ("ewc", ewc_penalty(dict(m.named_parameters()), state, 100.0)),)
    opt = torch.optim.RMSprop(model.parameters(), lr=1e-6, eps=0.01)
    cfg = LossConfig()
    variants = {"no EWC": ((), False), "EWC": (extra, False), "EWC + pull": (extra, True)}

    def block(ex: tuple, pull: bool) -> float:
        t = time.process_time()
        for _ in range(args.updates):
            apply_update(model, opt, batch, cfg, 1.0, 40.0, extra_losses=ex, pull=pull)
        return (time.process_time() - t) / args.updates * 1000.0

    block(extra, True)  # warm-up
    times: dict[str, list[float]] = {k: [] for k in variants}
    for r in range(args.repeats):
        for name, (ex, pull) in variants.items():
            times[name].append(block(ex, pull))
        print(f"repeat {r + 1}/{args.repeats}: " + ", ".join(f"{k} {v[-1]:.1f} ms" for k, v in times.items()),
              flush=True)
    med = {k: median(v) for k, v in times.items()}
    params = sum(q.numel() for q in model.parameters())
    print(f"CPU ms per update (median; T={T}, B={B}, {params:,} params, {args.snapshots} snapshots): "
          + ", ".join(f"{k} {v:.1f}" for k, v in med.items()))
    print(f"EWC costs +{med['EWC'] / med['no EWC'] - 1:.0%} of an update, measuring the pull "
          f"+{med['EWC + pull'] / med['EWC'] - 1:.0%} more on the updates that measure it")
    path = save_results("ewc_pull_cost", {"settings": vars(args) | {"T": T, "B": B, "params": params},
                                          "ms_per_update": med, "samples": times})
    print(f"written to {path}")
    return 0


if __name__ == "__main__":
    run_main(main)
