"""End-to-end SPS of `dpnet run` under learner and actor settings that change no math: the learner's torch
threads, OpenMP's wait policy, and actors that run one unroll ahead (``actors.lead_unrolls``).

- **OpenMP wait.** A learner with ``learner.threads: 2`` (the locomotion arms, so that the PPO epochs use both
  cores while on-policy actors wait) runs torch's OpenMP team. libgomp's worker threads, by default, spin at
  the barrier after every parallel region before they sleep (``GOMP_SPINCOUNT``, 300,000 iterations, when
  ``OMP_WAIT_POLICY`` is unset): between updates the learner's idle worker burns CPU the actors could use,
  and within one it answers each parallel region at once. Which wins is what this measures.
- **Lead.** With ``actors.lead_unrolls: 1`` the actors collect the next batch while the learner runs its
  epochs on the one before (policy lag 1 instead of 0: this one does change what is learned; the final
  training return of each run is reported beside its speed, and ``--keep DIR`` keeps the run directories
  for ``dpnet eval-tlr`` and ``benchmarks/locomotion_curve.py``).

The variants run interleaved (A, B, C, A, B, C, ...) so that all see the same machine. Per variant:

- ``sps_launch``: env steps trained when the run ended, over the wall time from launch (start-up counted);
- ``sps_steady``: env steps over time between the first metrics record past ``--warmup`` of the budget and
  the last record;
- ``learner_cpu_per_1k`` / ``actors_cpu_per_1k``: process CPU seconds per 1,000 trained env steps over that
  same window, from the records' ``cpu/learner/process_s`` and ``cpu/actors/process_s``;
- ``final_return``: the last record's mean training return of the config's first task.

Variants (``--variants``): ``t1`` (``learner.threads: 1``: no OpenMP team), ``t2-spin`` (2 threads,
``GOMP_SPINCOUNT=300000``: libgomp's own default, which dpnet keeps), ``t2-passive`` (2 threads,
``OMP_WAIT_POLICY=PASSIVE``), ``t2-spin10k`` (2 threads, ``GOMP_SPINCOUNT=10000``), ``t1-lead1`` and
``t2-lead1`` (1 or 2 threads, passive, ``lead_unrolls: 1``).
``--tree LABEL=DIR`` (repeatable; default ``current=`` this tree) runs the ``dpnet`` of each source tree,
e.g. an earlier commit checked out beside this one, so that a change of the learner is measured before and
after on the same machine; every tree runs every variant. Results: ``benchmarks/results/pipeline_speed.json``
(``--out``).

    python benchmarks/pipeline_speed.py [--config curricula/locomotion-quick.yaml] [--steps 1000000]
        [--repeats 2] [--variants t1 t2-spin t2-passive] [--tree before=/tmp/old --tree current=.] [--keep DIR]
"""
from __future__ import annotations

import argparse
import contextlib
import datetime
import os
import statistics
import sys
import tempfile
import time
from typing import Any, Iterator, Mapping, Optional

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import yaml  # noqa: E402

from benchmarks.common import ROOT, Progress, run_dpnet, run_main, save_results, scaled_config  # noqa: E402
from curricula.loader import parse_config  # noqa: E402

PASSIVE = {"OMP_WAIT_POLICY": "PASSIVE"}
#: variant -> (config overrides, environment variables set for `dpnet run` and its children)
VARIANTS: dict[str, tuple[dict[str, Any], dict[str, str]]] = {
    "t1": ({"learner.threads": 1}, {}),
    "t2-spin": ({"learner.threads": 2}, {"GOMP_SPINCOUNT": "300000"}),
    "t2-passive": ({"learner.threads": 2}, PASSIVE),
    "t2-spin10k": ({"learner.threads": 2}, {"GOMP_SPINCOUNT": "10000"}),
    "t1-lead1": ({"learner.threads": 1, "actors.lead_unrolls": 1}, PASSIVE),
    "t2-lead1": ({"learner.threads": 2, "actors.lead_unrolls": 1}, PASSIVE),
}
OMP_VARS = ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")


@contextlib.contextmanager
def environment(values: Mapping[str, str]) -> Iterator[None]:
    """``os.environ`` with the OpenMP wait variables cleared and ``values`` set, restored afterwards."""
    saved = {k: os.environ.get(k) for k in (*OMP_VARS, *values)}
    try:
        for k in OMP_VARS:
            os.environ.pop(k, None)
        os.environ.update(values)
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def window_figures(metrics: list[dict[str, Any]], total_steps: int, warmup: float) -> Optional[dict[str, float]]:
    """Steady SPS and CPU per 1,000 steps between the first record past ``warmup x total_steps`` and the
    last record; None when fewer than two records lie in that window."""
    recs = [m for m in metrics if "cpu/learner/process_s" in m and "cpu/actors/process_s" in m]
    start = next((i for i, m in enumerate(recs) if m["step"] >= warmup * total_steps), None)
    if start is None or len(recs) - start < 2:
        return None
    a, b = recs[start], recs[-1]
    steps = b["step"] - a["step"]
    if steps <= 0 or b["time"] <= a["time"]:
        return None
    per_k = 1000.0 / steps
    return {"sps_steady": steps / (b["time"] - a["time"]),
            "learner_cpu_per_1k": (b["cpu/learner/process_s"] - a["cpu/learner/process_s"]) * per_k,
            "actors_cpu_per_1k": (b["cpu/actors/process_s"] - a["cpu/actors/process_s"]) * per_k,
            "window_steps": float(steps)}


def one_run(config: str, steps: int, variant: str, seed: int, max_seconds: float, warmup: float,
            tree: str = ROOT, label: str = "current", keep: Optional[str] = None) -> dict[str, Any]:
    """One `dpnet run` of ``config`` scaled to ``steps`` under ``variant``, with the ``dpnet`` of ``tree``;
    its figures. ``keep``: a folder to leave the run directory in (default: a temporary one, removed)."""
    overrides, env = VARIANTS[variant]
    cfg = scaled_config(config, steps, {**overrides, "learner.log_every_s": 2.0})
    cfg["seed"] = seed
    first = parse_config(yaml.safe_dump(cfg), config).tasks[0].label  # the name its metrics carry
    with contextlib.ExitStack() as stack:
        stack.enter_context(environment(env))
        parent = keep or stack.enter_context(tempfile.TemporaryDirectory(prefix=f"speed-{variant}-"))
        run_dir = os.path.join(parent, f"{label}-{variant}-s{seed}-{int(time.time())}")
        res = run_dpnet(cfg, run_dir, max_seconds, progress=False, tree=tree)
    metrics = res["metrics"]
    trained = max((m.get("step", 0) for m in metrics), default=0)
    returns = [m[f"train/{first}/return"] for m in metrics if f"train/{first}/return" in m]
    out: dict[str, Any] = {"variant": f"{label}/{variant}", "tree": tree, "overrides": overrides, "env": env,
                           "run_dir": run_dir if keep else None, "final_return": returns[-1] if returns else None,
                           "returncode": res["returncode"],
                           "wall_s": res["wall_s"], "trained_steps": trained,
                           "sps_launch": trained / res["wall_s"] if res["wall_s"] > 0 else 0.0,
                           "stopped_early": res["stopped_early"]}
    out.update(window_figures(metrics, steps, warmup) or {})
    return out


def summarise(runs: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per variant, the median of each figure over its runs."""
    keys = ("sps_launch", "sps_steady", "learner_cpu_per_1k", "actors_cpu_per_1k", "wall_s", "final_return")
    table: dict[str, dict[str, float]] = {}
    for v in dict.fromkeys(r["variant"] for r in runs):
        mine = [r for r in runs if r["variant"] == v]
        table[v] = {k: statistics.median(r[k] for r in mine if r.get(k) is not None) for k in keys
                    if any(r.get(k) is not None for r in mine)}
        table[v]["runs"] = float(len(mine))
    return table


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="curricula/locomotion-quick.yaml")
    ap.add_argument("--steps", type=int, default=1_000_000, help="budget of each run (scaled_config)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--variants", nargs="+", default=["t1", "t2-spin", "t2-passive"], choices=sorted(VARIANTS))
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--warmup", type=float, default=0.2, help="fraction of the budget before the steady window")
    ap.add_argument("--max-seconds", type=float, default=900.0, help="wall-time cap of one run")
    ap.add_argument("--tree", action="append", help="LABEL=DIR: run the dpnet of that source tree (repeatable)")
    ap.add_argument("--keep", help="leave the run directories in this folder (for eval-tlr, locomotion_curve)")
    ap.add_argument("--out", default="pipeline_speed", help="results name under benchmarks/results/")
    args = ap.parse_args()
    trees = dict(t.split("=", 1) for t in (args.tree or [f"current={ROOT}"]))
    plan = [(label, tree, v) for _ in range(args.repeats) for label, tree in trees.items() for v in args.variants]
    progress = Progress("pipeline_speed", len(plan), every_s=0.0, unit=" runs")
    runs: list[dict[str, Any]] = []
    config = os.path.abspath(args.config)
    for i, (label, tree, v) in enumerate(plan):
        r = one_run(config, args.steps, v, args.seed, args.max_seconds, args.warmup, os.path.abspath(tree), label,
                    os.path.abspath(args.keep) if args.keep else None)
        runs.append(r)
        print(f"{r['variant']:20s} rc {r['returncode']} | {r['trained_steps']:,} steps in {r['wall_s']:.1f} s | "
              f"launch "
              f"{r['sps_launch']:,.0f} SPS | steady {r.get('sps_steady', float('nan')):,.0f} SPS | CPU/1k learner "
              f"{r.get('learner_cpu_per_1k', float('nan')):.3f} actors "
              f"{r.get('actors_cpu_per_1k', float('nan')):.3f} | "
              f"return {r['final_return'] if r['final_return'] is not None else float('nan'):.2f}", flush=True)
        progress.update(i + 1, force=True)
    table = summarise(runs)
    print(f"\n{'variant':20s} {'launch SPS':>11s} {'steady SPS':>11s} {'learner CPU/1k':>15s} {'actors CPU/1k':>14s}"
          f" {'return':>7s}")
    for v, row in table.items():
        print(f"{v:20s} {row.get('sps_launch', 0):11,.0f} {row.get('sps_steady', 0):11,.0f} "
              f"{row.get('learner_cpu_per_1k', 0):15.3f} {row.get('actors_cpu_per_1k', 0):14.3f}"
              f" {row.get('final_return', float('nan')):7.2f}")
    path = save_results(args.out, {"date": datetime.date.today().isoformat(), "config": args.config, "trees": trees,
                                   "steps": args.steps, "runs": runs, "median": table,
                                   "load_after": os.getloadavg()})
    print(f"results: {path}")
    return 0 if all(r["returncode"] == 0 for r in runs) else 1


if __name__ == "__main__":
    run_main(main)
