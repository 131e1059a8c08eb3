"""Training return and success of `benchmarks/learn.py` runs at equal env-step budgets.

For runs that did not reach their target, "as fast as" is judged at the same budget: this reads the run
directories a learn results file lists and prints the running mean training return and success (last 100
episodes) at the first metrics record at or after each step count.

    python benchmarks/at_steps.py benchmarks/results/learn-cnn.json benchmarks/results/learn-dpnet-corridor.json \\
        --task Corridor-R2 --at 250000 500000 [--plot corridor-curves.png]

``--plot NAME.png`` draws the running return and success against env steps, one colour per results file and
one line per seed, into benchmarks/results/NAME.png (from the run directory, or from the ``curve`` a
results file keeps when the run directory is gone).
"""
from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import read_metrics, save_results  # noqa: E402
from benchmarks.learn import curve  # noqa: E402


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


def run_curve(run: dict, task: str) -> list[list]:
    """``[step, return, success]`` rows of one learn.py run: its run directory's records, else its kept curve."""
    if os.path.isdir(run.get("run_dir") or ""):
        rows = curve(read_metrics(run["run_dir"]), task, points=None)
        if rows:
            return rows
    return run.get("curve") or []


def plot_curves(curves: dict[str, list[list[list]]], task: str, out_png: str) -> None:
    """Return and success against steps: ``curves`` maps a label to one row list per seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for i, (label, runs) in enumerate(curves.items()):
        colour = f"C{i}"
        for j, rows in enumerate(runs):
            steps = [r[0] for r in rows]
            axes[0].plot(steps, [r[1] for r in rows], color=colour, alpha=0.8, lw=1, label=label if j == 0 else None)
            axes[1].plot(steps, [r[2] if r[2] is not None else float("nan") for r in rows], color=colour, alpha=0.8,
                         lw=1)
    for ax, name in zip(axes, ("running mean return (100 episodes)", "running success rate (100 episodes)")):
        ax.set_xlabel("env steps")
        ax.set_title(f"{task}: {name}", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("results", nargs="+", help="learn-*.json files written by benchmarks/learn.py")
    p.add_argument("--task", default="Corridor-R2")
    p.add_argument("--at", type=int, nargs="+", default=[250_000, 500_000])
    p.add_argument("--name", default=None, help="results file name (default: at-steps-TASK)")
    p.add_argument("--plot", default=None, help="NAME.png: draw the curves into benchmarks/results/NAME.png")
    args = p.parse_args()
    table, curves = [], {}
    print(f"| results | seed | " + " | ".join(f"return / success at {s:,}" for s in args.at) + " |")
    print("|---|---|" + "---|" * len(args.at))
    for path in args.results:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
        for run in data["runs"]:
            if run["task"] == args.task:
                curves.setdefault(os.path.basename(path).removesuffix(".json"), []).append(run_curve(run, args.task))
            if run["task"] != args.task or not os.path.isdir(run["run_dir"]):
                continue
            rows = at_steps(run["run_dir"], args.task, args.at)
            table.append({"results": os.path.basename(path), "seed": run["seed"], "at": rows})
            cells = [f"{r['return']:+.3f} / {r['success']:.2f}" if r["step"] is not None else "not reached"
                     for r in rows]
            print(f"| {os.path.basename(path)} | {run['seed']} | " + " | ".join(cells) + " |")
    print(f"written to {save_results(args.name or 'at-steps-' + args.task, {'settings': vars(args), 'rows': table})}")
    if args.plot:
        out_png = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", os.path.basename(args.plot))
        plot_curves(curves, args.task, out_png)
        print(f"drawn to {out_png}")


if __name__ == "__main__":
    main()
