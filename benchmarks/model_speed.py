"""Forward and forward+backward throughput (samples/s) of the DPNet model configurations on this CPU.

For every shipped model block (compact and paper) and its plain backbone (the same block with span 0
and no gates), at batch sizes 1, 32 and the learner's batch (32 x 20 = 640 samples by default):

* forward: ``model(obs)`` under ``torch.no_grad()`` in eval mode (what an actor does);
* forward+backward: ``model(obs)``, a scalar loss on policy and value, ``backward()`` (what the learner
  does, without the optimizer step).

Each measurement repeats until ``--min-time`` seconds have passed (after one warm-up call, which is
itself the measurement when it alone takes longer than that). For ``--chunked`` configurations (the
paper CNN by default: ~14 GB of activations at 640 samples) the learner batch's forward+backward is run
as gradient accumulation over micro-batches of 32, which is said in the table.

    python benchmarks/model_speed.py [--threads 1] [--min-time 1.0] [--configs NAME ...]

Prints a table and writes benchmarks/results/model_speed.json.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any, Callable

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402
import torch  # noqa: E402
import yaml  # noqa: E402

from benchmarks.common import save_results  # noqa: E402
from learner.models import build_model  # noqa: E402
from learner.models.info import count_params, forward_flops, plain_config, spaces_from_spec  # noqa: E402

MODELS = os.path.join(ROOT, "curricula", "models")
CONFIGS = ["minihack-quick-glyph", "locomotion-quick-mlp", "locomotion-paper-mlp", "minihack-paper-cnn"]
CHUNKED = {"minihack-paper-cnn"}
MICRO = 32


def timed(fn: Callable[[], Any], min_time: float) -> float:
    """Seconds per call of ``fn``: one warm-up call, then repeats until ``min_time`` has passed."""
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    if first >= min_time:
        return first
    reps, t0 = 0, time.perf_counter()
    while True:
        fn()
        reps += 1
        elapsed = time.perf_counter() - t0
        if elapsed >= min_time:
            return elapsed / reps


def measure(model: torch.nn.Module, obs: torch.Tensor, min_time: float, chunk: int | None) -> dict[str, float]:
    """Forward and forward+backward samples/s of ``model`` on the batch ``obs``."""
    n = obs.shape[0]

    def forward() -> None:
        model.eval()
        with torch.no_grad():
            model(obs)

    def forward_backward() -> None:
        model.train()
        model.zero_grad(set_to_none=True)
        parts = obs.split(chunk) if chunk else (obs,)
        for part in parts:
            out = model(part)
            (out.policy.square().mean() + out.value.square().mean()).backward()

    return {"forward": n / timed(forward, min_time), "forward_backward": n / timed(forward_backward, min_time)}


def bench_config(name: str, batches: list[int], min_time: float) -> list[dict[str, Any]]:
    """Rows of the table for one model file: DPNet and its plain backbone at every batch size."""
    with open(os.path.join(MODELS, f"{name}.yaml"), encoding="utf-8") as fh:
        doc = yaml.safe_load(fh)
    obs_space, action_space = spaces_from_spec(doc["example_spaces"])
    rows = []
    for variant, cfg in (("dpnet", doc["model"]), ("plain", plain_config(doc["model"]))):
        torch.manual_seed(0)
        model = build_model(cfg, obs_space, action_space)
        params, flops = count_params(model), forward_flops(model, obs_space)
        for batch in batches:
            obs = torch.as_tensor(np.stack([obs_space.sample() for _ in range(batch)]))
            chunk = MICRO if name in CHUNKED and batch > MICRO else None
            speed = measure(model, obs, min_time, chunk)
            rows.append({"config": name, "variant": variant, "params": params, "flops_per_sample": flops,
                         "batch": batch, "backward_micro_batch": chunk, **speed})
        del model
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    """The rows as an aligned text table, DPNet next to its plain backbone."""
    head = (f"{'config':22} {'variant':7} {'params':>10} {'MFLOP/smp':>10} {'batch':>6} "
            f"{'fwd smp/s':>11} {'fwd+bwd smp/s':>14}  note")
    lines = [head, "-" * len(head)]
    for r in rows:
        note = f"bwd as {r['batch'] // r['backward_micro_batch']}x{r['backward_micro_batch']}" \
            if r["backward_micro_batch"] else ""
        lines.append(f"{r['config']:22} {r['variant']:7} {r['params']:>10,} {r['flops_per_sample'] / 1e6:>10.2f} "
                     f"{r['batch']:>6} {r['forward']:>11.1f} {r['forward_backward']:>14.1f}  {note}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark, print the table, write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    parser.add_argument("--min-time", type=float, default=1.0, help="seconds per measurement (default 1)")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 32, 640])
    parser.add_argument("--configs", nargs="+", default=CONFIGS, choices=CONFIGS)
    parser.add_argument("--out", default="model_speed", help="results file name under benchmarks/results")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    rows: list[dict[str, Any]] = []
    for name in args.configs:
        t0 = time.perf_counter()
        rows += bench_config(name, args.batches, args.min_time)
        print(table([r for r in rows if r["config"] == name]).split("\n", 2)[-1], flush=True)
        print(f"  ({name}: {time.perf_counter() - t0:.0f} s)", flush=True)
    print()
    print(table(rows))
    path = save_results(args.out, {"threads": args.threads, "min_time_s": args.min_time, "rows": rows})
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
