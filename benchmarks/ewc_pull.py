"""How hard EWC's penalty pulls over a continual run, from the runs' metrics.jsonl (issue 13).

For each run directory: per task visit (curriculum index), the medians of the logged penalty (``loss/ewc``),
its gradient norm, its share of the whole loss's gradient norm and the fraction of parameter entries where it
out-pulls the RL loss (``loss/ewc_grad_*``, :mod:`learner.algo.grad_share`), beside the policy-gradient loss
and the total gradient norm. Prints a table per run, writes ``benchmarks/results/ewc_pull.json`` (or
``--out``) and draws the share and the dominant fraction against env steps (PNG beside the JSON).

    python benchmarks/ewc_pull.py RUN_DIR [RUN_DIR ...] [--label NAME ...] [--out NAME]
"""
from __future__ import annotations

import argparse
import os
import sys
from statistics import median
from typing import Any

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import RESULTS, read_metrics, run_main, save_results  # noqa: E402

FIELDS = {"ewc": "loss/ewc", "pull_norm": "loss/ewc_grad_norm", "share": "loss/ewc_grad_share",
          "dominant": "loss/ewc_grad_dominant", "pg": "loss/pg", "grad_norm": "grad/norm"}


def visits(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per curriculum visit seen in ``records``: its index, task, step span and the medians of
    :data:`FIELDS` over the records where the penalty was active (None where it never was)."""
    rows: dict[int, dict[str, Any]] = {}
    for r in records:
        idx = r.get("curriculum/task_index")
        if idx is None:
            continue
        row = rows.setdefault(int(idx), {"index": int(idx), "task": r.get("curriculum/task"), "first_step": r["step"],
                                         "records": 0, "active": {k: [] for k in FIELDS}})
        row["last_step"] = r["step"]
        row["records"] += 1
        if r.get("curriculum/regularizer_active") and r.get(FIELDS["share"]) is not None:
            for k, key in FIELDS.items():
                if r.get(key) is not None:
                    row["active"][k].append(float(r[key]))
    out = []
    for idx in sorted(rows):
        row = rows[idx]
        active = row.pop("active")
        row["active_records"] = len(active["share"])
        row.update({k: (median(v) if v else None) for k, v in active.items()})
        out.append(row)
    return out


def _fmt(v: Any, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dirs", nargs="+")
    p.add_argument("--label", nargs="*", default=None, help="one name per run directory (default: its basename)")
    p.add_argument("--out", default="ewc_pull", help="results name under benchmarks/results/ (JSON and PNG)")
    args = p.parse_args()
    labels = args.label or [os.path.basename(os.path.normpath(d)) for d in args.run_dirs]
    if len(labels) != len(args.run_dirs):
        p.error(f"--label gives {len(labels)} names for {len(args.run_dirs)} run directories")
    runs: dict[str, Any] = {}
    series: dict[str, list[tuple[int, float, float]]] = {}
    for label, run_dir in zip(labels, args.run_dirs):
        recs = read_metrics(run_dir)
        if not recs:
            print(f"error: {run_dir}: no metrics.jsonl records", file=sys.stderr)
            return 2
        if not any(FIELDS["share"] in r for r in recs):
            print(f"error: {run_dir}: no {FIELDS['share']} in its metrics (a run from before the pull was logged)",
                  file=sys.stderr)
            return 2
        rows = visits(recs)
        runs[label] = {"run_dir": os.path.abspath(run_dir), "visits": rows}
        series[label] = [(r["step"], r[FIELDS["share"]], r[FIELDS["dominant"]]) for r in recs
                         if r.get("curriculum/regularizer_active") and r.get(FIELDS["share"]) is not None]
        print(f"\n{label} ({run_dir}): medians over the records with the penalty on")
        print(f"{'visit':>5} {'task':<20} {'records':>7} {'loss/ewc':>9} {'pull':>8} {'grad':>8} {'share':>7} "
              f"{'dominant':>8} {'pg':>9}")
        for r in rows:
            print(f"{r['index']:>5} {str(r['task']):<20} {r['active_records']:>7} {_fmt(r['ewc'], '9.4g')} "
                  f"{_fmt(r['pull_norm'], '8.3g')} {_fmt(r['grad_norm'], '8.3g')} {_fmt(r['share'], '7.3f')} "
                  f"{_fmt(r['dominant'], '8.3f')} {_fmt(r['pg'], '9.4g')}")
    path = save_results(args.out, {"runs": runs})
    print(f"\nwritten to {path}")
    print(f"drawn in {_draw(series, os.path.join(RESULTS, args.out + '.png'))}")
    return 0


def _draw(series: dict[str, list[tuple[int, float, float]]], png: str) -> str:
    """The share and the dominant fraction against env steps, one line per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(13, 4.2), constrained_layout=True)
    for label, pts in series.items():
        if not pts:
            continue
        xs = [s / 1e6 for s, _, _ in pts]
        axes[0].plot(xs, [a for _, a, _ in pts], label=label, lw=1)
        axes[1].plot(xs, [b for _, _, b in pts], label=label, lw=1)
    axes[0].set(title="EWC gradient norm / whole-loss gradient norm", xlabel="env steps (millions)", ylabel="share")
    axes[1].set(title="parameter entries where EWC out-pulls the RL loss", xlabel="env steps (millions)",
                ylabel="fraction", ylim=(0, 1))
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend()
    fig.savefig(png, dpi=100)
    return png


if __name__ == "__main__":
    run_main(main)
