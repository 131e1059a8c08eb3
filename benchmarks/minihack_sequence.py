"""The MiniHack ten-task sequence three ways on one budget (issue 4 benchmark).

Runs `curricula/minihack-10-quick.yaml` (atomic-to-compositional order, 2 cycles) as
(a) naive fine-tuning: the plain 213k glyph CNN, no regulariser;
(b) EWC only: the same CNN with Table S1's EWC (``curricula/minihack-10-paper.yaml``'s regulariser);
(c) DPNet with progressive training: the compact DPNet-CNN with the same EWC (MiniHack uses no smoothness
    reward, alpha_a = 0, as the paper says);
and reports the final reward per task, forgetting and R_final beside the paper's Table S3 / Table 4
and a uniformly random legal policy measured here with the same rewards.

    python benchmarks/minihack_sequence.py [--steps-per-task 20000] [--seeds 1] [--variants naive ewc dpnet]
"""
from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import tempfile

import numpy as np
import yaml

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import QUICK_MINIHACK, bench_dir, paper_ewc, run_dpnet, save_results  # noqa: E402

QUICK = QUICK_MINIHACK


def random_policy_returns(cfg: dict, episodes: int, seed: int = 0) -> dict[str, float]:
    """Mean return of uniformly random legal actions per task, with the curriculum's env settings."""
    from actors.envs import make_env

    rng = np.random.default_rng(seed)
    out = {}
    for t in cfg["tasks"]:
        kwargs = {**cfg["env"].get("env_kwargs", {}), **t.get("env_kwargs", {})}
        env = make_env(t["id"], cfg["env"]["observation"], kwargs, seed=seed)
        rets = []
        try:
            for _ in range(episodes):
                env.reset()
                total, done = 0.0, False
                while not done:
                    _o, r, term, trunc, _i = env.step(int(rng.integers(env.num_actions)))
                    total += r
                    done = term or trunc
                rets.append(total)
        finally:
            env.close()
        label = t["id"].removeprefix("MiniHack-").removesuffix("-v0")
        out[label] = float(np.mean(rets))
    return out


def variant(cfg: dict, name: str) -> dict:
    """The curriculum changed for one of the three ways: naive (plain CNN, no regulariser), ewc (plain CNN) and
    dpnet (the quick config's DPNet), both with Table S1's EWC (``paper_ewc``; the quick config has none)."""
    c = copy.deepcopy(cfg)
    if name in ("naive", "ewc"):
        c["model"] = {"arch": "cnn"}
    c["curriculum"]["regularizer"] = {"kind": "none"} if name == "naive" else paper_ewc()
    c["name"] = f"sequence-{name}"
    return c


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps-per-task", type=int, default=20_000)
    p.add_argument("--cycles", type=int, default=2)
    p.add_argument("--eval-episodes", type=int, default=5)
    p.add_argument("--seeds", type=int, nargs="+", default=[1])
    p.add_argument("--variants", nargs="+", default=["naive", "ewc", "dpnet"], choices=["naive", "ewc", "dpnet"])
    p.add_argument("--random-episodes", type=int, default=30)
    p.add_argument("--max-seconds", type=float, default=3600)
    p.add_argument("--out", default="minihack_sequence", help="results file name under benchmarks/results")
    args = p.parse_args()
    with open(QUICK, encoding="utf-8") as f:
        base = yaml.safe_load(f)
    cur = base["curriculum"]
    cur["steps_per_task"] = args.steps_per_task
    cur["cycles"] = args.cycles
    cur["evaluation"] = {**cur.get("evaluation", {}), "every_steps": args.steps_per_task,
                         "episodes": args.eval_episodes, "actors": 1}
    print(f"random policy, {args.random_episodes} episodes per task", flush=True)
    rand = random_policy_returns(base, args.random_episodes)
    out = {"settings": {**vars(args), "curriculum": cur}, "random_policy": rand, "runs": []}
    for name in args.variants:
        for seed in args.seeds:
            cfg = variant(base, name)
            cfg["seed"] = seed
            run_dir = tempfile.mkdtemp(dir=bench_dir(), prefix=f"dpnet-seq-{name}-{seed}-")
            print(f"[{name} seed {seed}] {len(cfg['tasks'])} tasks x {args.cycles} cycles x "
                  f"{args.steps_per_task:,} steps in {run_dir}", flush=True)
            res = run_dpnet(cfg, run_dir, args.max_seconds, progress=False)
            results_path = os.path.join(run_dir, "results.json")
            results = json.load(open(results_path)) if os.path.exists(results_path) else {}
            out["runs"].append({"variant": name, "seed": seed, "run_dir": run_dir, "wall_s": res["wall_s"],
                                "R_final": results.get("R_final"), "tasks": results.get("tasks", []),
                                "mean_forgetting": results.get("mean_forgetting")})
            print(f"  R_final {results.get('R_final')}, mean forgetting {results.get('mean_forgetting')}, "
                  f"{res['wall_s']:.0f} s", flush=True)
            save_results(args.out, out)
    from curricula.results import TABLE_S3, TABLE_S3_R_FINAL

    names = [r["task"] for r in out["runs"][0]["tasks"]] if out["runs"] else list(rand)
    head = "| task | random | " + " | ".join(f"{v} final (forgetting)" for v in args.variants) + \
           " | paper EWC | paper Ours |"
    print("\n" + head + "\n|" + "---|" * (head.count("|") - 1))
    for task in names:
        cells = []
        for v in args.variants:
            rows = [t for r in out["runs"] if r["variant"] == v for t in r["tasks"] if t["task"] == task]
            fin = [t["final"] for t in rows if t["final"] is not None]
            fg = [t["forgetting"] for t in rows if t["forgetting"] is not None]
            cells.append(f"{np.mean(fin):+.3f} ({np.mean(fg):.3f})" if fin else "n/a")
        pe = TABLE_S3.get("EWC", {}).get(task, (None,))[0]
        po = TABLE_S3.get("Ours", {}).get(task, (None,))[0]
        print(f"| {task} | {rand.get(task, float('nan')):+.3f} | " + " | ".join(cells) +
              f" | {pe if pe is not None else '-'} | {po if po is not None else '-'} |")
    rf = [np.mean([r["R_final"] for r in out["runs"] if r["variant"] == v and r["R_final"] is not None] or [np.nan])
          for v in args.variants]
    print(f"| R_final | {np.mean(list(rand.values())):+.3f} | " + " | ".join(f"{x:+.3f}" for x in rf) +
          f" | {TABLE_S3_R_FINAL.get('EWC', ('-',))[0]} | {TABLE_S3_R_FINAL.get('Ours', ('-',))[0]} |")
    print(f"written to {save_results(args.out, out)}")


if __name__ == "__main__":
    main()
