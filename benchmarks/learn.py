"""Learning speed of dpnet (issue 2 and 3 benchmark): env steps and wall time to a target mean return.

For each task and seed, `dpnet run` trains from scratch and stops when the mean training return over
the last 100 episodes first reaches the target (or at the time limit). Defaults: the peers' 213k glyph
model, MiniHack's default rewards, Room-Random-5x5 to 0.95 and Corridor-R2 to 0.9, 3 seeds each.

    python benchmarks/learn.py [--model curricula/models/minihack-quick-glyph.yaml] [--seeds 1 2 3]
        [--tasks room corridor] [--max-seconds 900] [--tag dpnet] [--observation glyph-map]
        [--entropy-cost 0.001] [--max-steps 600000] [--exploration-bonus 0.01 [--exploration-stop goal_seen]]
        [--eval-every 200000 --eval-episodes 32]

Besides the first crossing, every run reports its late plateau: the mean of the running return and
success rate over the records of the run's last third (`late_window`), which separates "fewer wasted
actions" (the return, under MiniHack's step penalty) from "reaches the goal more often" (the success).
The running figures are over the last 100 episodes to finish, so they lean to short episodes: on
Corridor-R2, where a success takes ~10 steps and a failure 1,000, they overstate the success. With
``--eval-every N`` the run holds an evaluation round every N steps (``--eval-episodes`` per round, a fixed
number per env, sampled actions) and reports those rounds (`evaluations`) and their last third
(`late_eval`), which do not lean.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile

import numpy as np
import yaml

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import PEER_MODEL, bench_dir, run_dpnet, save_results  # noqa: E402
from protocol.assignment import EXPLORATION_STOPS  # noqa: E402

TARGETS = {
    "room": ("MiniHack-Room-Random-5x5-v0", "Room-Random-5x5", 0.95, 0.72),
    "corridor": ("MiniHack-Corridor-R2-v0", "Corridor-R2", 0.9, None),
}


def first_crossing(metrics: list[dict], label: str, target: float, min_episodes: int = 100,
                   t0: float | None = None):
    """(env steps, wall seconds since ``t0`` -- the launch of `dpnet run`, start-up included -- or since
    the first record) when the running mean return over the last 100 episodes first reached target."""
    key, n_key = f"train/{label}/return", f"train/{label}/episodes"
    if t0 is None:
        t0 = metrics[0]["time"] if metrics else 0.0
    for r in metrics:
        if r.get(key) is not None and r.get(n_key, 0) >= min_episodes and r[key] >= target:
            return r["step"], r["time"] - t0
    return None


def late_window(metrics: list[dict], label: str, fraction: float = 1 / 3) -> dict[str, float | int | None]:
    """Mean running return and success of ``label`` over the records in the last ``fraction`` of the run's steps.

    Each record carries the running mean over the last 100 episodes; averaging the records of the window
    smooths the single-record noise of a first crossing. Returns ``{"return", "success", "records"}``
    (None where the window holds no record of the task).
    """
    key, s_key = f"train/{label}/return", f"train/{label}/success"
    rows = [r for r in metrics if r.get(key) is not None]
    if not rows:
        return {"return": None, "success": None, "records": 0}
    start = rows[-1]["step"] - fraction * rows[-1]["step"]
    window = [r for r in rows if r["step"] >= start]
    successes = [r[s_key] for r in window if r.get(s_key) is not None]
    return {"return": float(np.mean([r[key] for r in window])),
            "success": float(np.mean(successes)) if successes else None, "records": len(window)}


def curve(metrics: list[dict], label: str, points: int | None = 200) -> list[list[float]]:
    """``[step, running return, running success]`` of ``label``'s records, thinned to about ``points`` rows (kept in
    the results file, so the curve outlives the run directory; None: every record)."""
    key, s_key = f"train/{label}/return", f"train/{label}/success"
    rows = [r for r in metrics if r.get(key) is not None]
    stride = max(1, len(rows) // points) if points else 1
    return [[r["step"], r[key], r.get(s_key)] for r in rows[::stride]]


def evaluation_rounds(run_dir: str, label: str) -> list[list[float]]:
    """``[step, return, success, episodes]`` of ``label`` in every evaluation round of ``run_dir``
    (``evaluations.json``; empty without rounds). Each round runs a fixed number of episodes per env, so
    unlike the training curve its rate does not lean to the short episodes."""
    path = os.path.join(run_dir, "evaluations.json")
    if not os.path.exists(path):
        return []
    with open(path, encoding="utf-8") as f:
        rounds = json.load(f)
    return [[r["step"], t["return"], t["success"], t["episodes"]] for r in rounds
            for t in [r.get("tasks", {}).get(label)] if t and t.get("episodes")]


def late_evaluation(rounds: list[list[float]], fraction: float = 1 / 3) -> dict[str, float | int | None]:
    """Episode-weighted return and success of the evaluation rounds in the last ``fraction`` of the steps."""
    if not rounds:
        return {"return": None, "success": None, "episodes": 0}
    start = rounds[-1][0] - fraction * rounds[-1][0]
    window = [r for r in rounds if r[0] >= start]
    n = sum(r[3] for r in window)
    return {"return": sum(r[1] * r[3] for r in window) / n, "success": sum(r[2] * r[3] for r in window) / n,
            "episodes": n}


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:+.3f}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", default=None, help="YAML with a top-level model: block (default: the peers' cnn)")
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--tasks", nargs="+", default=list(TARGETS), choices=list(TARGETS))
    p.add_argument("--max-seconds", type=float, default=900.0)
    p.add_argument("--max-steps", type=int, default=3_000_000)
    p.add_argument("--tag", default="cnn")
    p.add_argument("--observation", default="glyph-crop",
                   help="env.observation preset (glyph-map: map + crop + blstats)")
    p.add_argument("--entropy-cost", type=float, default=0.01, help="loss.entropy_cost (default: the loss default)")
    p.add_argument("--exploration-bonus", type=float, default=0.0,
                   help="env.exploration_bonus: training reward per newly seen map cell (returns stay the task's)")
    p.add_argument("--exploration-stop", default="never", choices=EXPLORATION_STOPS,
                   help="env.exploration_stop: goal_seen ends an episode's bonus once the goal is on the map")
    p.add_argument("--eval-every", type=int, default=0,
                   help="an evaluation round every N steps (curriculum.evaluation; 0: none): unbiased success")
    p.add_argument("--eval-episodes", type=int, default=32, help="episodes per evaluation round")
    args = p.parse_args()
    model = PEER_MODEL
    if args.model:
        with open(args.model, encoding="utf-8") as f:
            model = yaml.safe_load(f)["model"]
    out = {"settings": {**vars(args), "model": model}, "runs": []}
    for task in args.tasks:
        env_id, label, target, _random = TARGETS[task]
        for seed in args.seeds:
            print(f"[{label} seed {seed}] training to a mean return of {target}", flush=True)
            config = {"name": f"learn-{task}-{seed}", "seed": seed, "tasks": [{"id": env_id, "type": task}],
                      "env": {"observation": args.observation, "exploration_bonus": args.exploration_bonus,
                              "exploration_stop": args.exploration_stop},
                      "actors": {"count": 2, "envs_per_actor": 16, "unroll_length": 20},
                      "learner": {"batch_size": 32, "log_every_s": 2, "max_policy_lag": 20},
                      "optimizer": {"name": "rmsprop", "lr": 6e-4, "eps": 0.01}, "model": model,
                      "loss": {"entropy_cost": args.entropy_cost},
                      "curriculum": {"steps_per_task": args.max_steps}}
            if args.eval_every:
                config["curriculum"]["evaluation"] = {
                    "episodes": args.eval_episodes, "final_episodes": args.eval_episodes,
                    "every_steps": args.eval_every, "at_start": False, "both_modes": False}
            run_dir = tempfile.mkdtemp(dir=bench_dir(), prefix=f"dpnet-learn-{task}-{seed}-")
            res = run_dpnet(config, run_dir, args.max_seconds, progress=False,
                            stop_when=lambda m, l=label, t=target: first_crossing(m, l, t) is not None)
            hit = first_crossing(res["metrics"], label, target, t0=res["launched"])
            last = res["metrics"][-1] if res["metrics"] else {}
            edd = {k: v for k, v in last.items() if k.startswith("dpnet/")}
            row = {"task": label, "seed": seed, "target": target, "reached": hit is not None,
                   "env_steps": hit[0] if hit else None, "wall_s": hit[1] if hit else None,
                   "final_return": last.get(f"train/{label}/return"), "steps_run": last.get("step"),
                   "late": late_window(res["metrics"], label), "curve": curve(res["metrics"], label),
                   "edd_metrics": edd, "run_dir": run_dir}
            row["evaluations"] = evaluation_rounds(run_dir, label)
            row["late_eval"] = late_evaluation(row["evaluations"])
            out["runs"].append(row)
            late, ev = row["late"], row["late_eval"]
            print(f"  -> {'reached' if hit else 'NOT reached'}: {row['env_steps']} steps, {row['wall_s']} s; "
                  f"last third of {row['steps_run']} steps: return {late['return']}, success {late['success']}; "
                  f"evaluation rounds there ({ev['episodes']} episodes): return {ev['return']}, "
                  f"success {ev['success']}", flush=True)
            save_results(f"learn-{args.tag}", out)
    print("\n| task | target | seed | env steps to target | wall s | steps run | late return | late success "
          "| late eval return | late eval success |\n|---|---|---|---|---|---|---|---|---|---|")
    for r in out["runs"]:
        late, ev = r["late"], r["late_eval"]
        reached = (f"{r['env_steps']} | {r['wall_s']:.0f}" if r["reached"] else "not reached | -")
        print(f"| {r['task']} | {r['target']} | {r['seed']} | {reached} | {r['steps_run']} | {_fmt(late['return'])} | "
              f"{_fmt(late['success'])} | {_fmt(ev['return'])} | {_fmt(ev['success'])} |")
    for task in args.tasks:
        label = TARGETS[task][1]
        steps = [r["env_steps"] for r in out["runs"] if r["task"] == label and r["reached"]]
        if steps:
            print(f"{label}: median {np.median(steps):,.0f} steps ({len(steps)}/{len(args.seeds)} seeds reached)")
    print(f"written to {save_results(f'learn-{args.tag}', out)}")


if __name__ == "__main__":
    main()
