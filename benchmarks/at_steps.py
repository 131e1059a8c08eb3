"""Training return and success of `benchmarks/learn.py` runs at equal env-step budgets.

For runs that did not reach their target, "as fast as" is judged at the same budget: this reads the run
directories a learn results file lists and prints the running mean training return and success (last 100
episodes) at the first metrics record at or after each step count.

    python benchmarks/at_steps.py benchmarks/results/learn-cnn.json benchmarks/results/learn-dpnet-corridor.json \\
        --task Corridor-R2 --at 250000 500000
"""
from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import read_metrics, save_results  # noqa: E402


def at_steps(run_dir: str, task: str, steps: list[int]) -> list[dict]:
    """``{"at", "step", "return", "success", "wall_s"}`` per budget (None where the run stopped earlier)."""
    recs = [r for r in read_metrics(run_dir) if r.get(f"train/{task}/return") is not None]
    t0 = recs[0]["time"] if recs else 0.0
    out = []
    for budget in steps:
        hit = next((r for r in recs if r["step"] >= budget), None)
        out.append({"at": budget, "step": hit and hit["step"], "return": hit and hit[f"train/{task}/return"],
                    "success": hit and hit.get(f"train/{task}/success"), "wall_s": hit and hit["time"] - t0})
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("results", nargs="+", help="learn-*.json files written by benchmarks/learn.py")
    p.add_argument("--task", default="Corridor-R2")
    p.add_argument("--at", type=int, nargs="+", default=[250_000, 500_000])
    args = p.parse_args()
    table = []
    print(f"| results | seed | " + " | ".join(f"return / success at {s:,}" for s in args.at) + " |")
    print("|---|---|" + "---|" * len(args.at))
    for path in args.results:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
        for run in data["runs"]:
            if run["task"] != args.task or not os.path.isdir(run["run_dir"]):
                continue
            rows = at_steps(run["run_dir"], args.task, args.at)
            table.append({"results": os.path.basename(path), "seed": run["seed"], "at": rows})
            cells = [f"{r['return']:+.3f} / {r['success']:.2f}" if r["step"] is not None else "not reached"
                     for r in rows]
            print(f"| {os.path.basename(path)} | {run['seed']} | " + " | ".join(cells) + " |")
    print(f"written to {save_results('at-steps-' + args.task, {'settings': vars(args), 'rows': table})}")


if __name__ == "__main__":
    main()
