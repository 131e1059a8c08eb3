"""Learning curve of a locomotion run (issue 6 benchmark): velocity-tracking reward, return and episode
length against env steps, from the run's metrics.jsonl. Writes a PNG and a JSON summary.

    python benchmarks/locomotion_curve.py RUN_DIR [--task Flat] [--out benchmarks/results/locomotion-quick-curve.png]
"""
from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import RESULTS, read_metrics, save_results  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir")
    p.add_argument("--task", default="Flat")
    p.add_argument("--out", default=os.path.join(RESULTS, "locomotion-quick-curve.png"))
    args = p.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    recs = read_metrics(args.run_dir)
    pre = f"train/{args.task}/"
    keys = {"tracking_lin_vel": f"{pre}reward/tracking_lin_vel", "tracking_ang_vel": f"{pre}reward/tracking_ang_vel",
            "return": f"{pre}return", "length": f"{pre}length", "smoothness": f"{pre}reward/smoothness",
            "success": f"{pre}success"}
    series = {k: [(r["step"], r[v]) for r in recs if r.get(v) is not None] for k, v in keys.items()}
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2), constrained_layout=True)
    for name in ("tracking_lin_vel", "tracking_ang_vel", "smoothness"):
        if series[name]:
            xs, ys = zip(*series[name])
            axes[0].plot([x / 1e6 for x in xs], ys, label=name)
    axes[0].set(title="reward components (mean per step, last 100 episodes)", xlabel="env steps (millions)",
                ylabel="reward per policy step")
    axes[0].legend()
    for ax, name, label in ((axes[1], "return", "episode return"), (axes[2], "length", "episode length (steps, 50/s)")):
        if series[name]:
            xs, ys = zip(*series[name])
            ax.plot([x / 1e6 for x in xs], ys)
        ax.set(title=label + " (last 100 episodes)", xlabel="env steps (millions)", ylabel=label)
    if series["success"]:  # walking episodes also end at the tile edge (4 m walked): a success, not a fall
        xs, ys = zip(*series["success"])
        twin = axes[2].twinx()
        twin.plot([x / 1e6 for x in xs], ys, color="tab:green", label="reached the tile edge")
        twin.set(ylabel="fraction of episodes reaching the tile edge", ylim=(0, 1.05))
        twin.legend(loc="lower right")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(f"Go1 {args.task}: {os.path.basename(os.path.normpath(args.run_dir))}")
    fig.savefig(args.out, dpi=100)
    summary = {k: {"first": v[0][1], "last": v[-1][1], "max": max(y for _, y in v), "steps": v[-1][0]}
               for k, v in series.items() if v}
    print(json.dumps(summary, indent=1))
    print(f"figure {args.out}; written to {save_results(os.path.splitext(os.path.basename(args.out))[0], {'run_dir': args.run_dir, 'summary': summary})}")


if __name__ == "__main__":
    main()
