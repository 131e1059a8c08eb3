"""Screen what stage 2 of the locomotion arms learns from: parkour reward weights, and the learner's minibatches.

One walking run (the pretrain arm's network and settings, ``curricula/locomotion-pretrain-quick.yaml``, with the
learner's ``minibatches`` pinned to ``--minibatches``, 4 when the screen ran) trains Flat, Slope and Stairs for
``--walk-steps``; its checkpoint at the stage boundary is copied. Each parkour variant then continues from that
same checkpoint for ``--parkour-steps`` on the four parkour terrains alone (Gap, Climb, Hurdle, TiltedRamp,
rotating), with the variant's reward weights on the parkour tasks:

- ``ep``: Extreme Parkour's weights (collision -10, action rate -0.1; the parkour tasks' defaults);
- ``walk-penalties``: the same terms with the walking weights of collision (-1) and action rate (-0.01).

The first variant is the walking run itself going on past the boundary; the others are ``dpnet run
--resume`` on copies of the boundary run directory whose config gives the parkour tasks their weights
(``env_kwargs.reward_weights``; the schedule is unchanged, so the checkpoint belongs to it). The walking
screen (``--walk-minibatches M ...``) runs the walking stage alone with ``learner.minibatches: M``, to set
beside the boundary checkpoint (the same stage with ``--minibatches``). Then ``dpnet eval-tlr --terrain all``
on the boundary checkpoint and on every run, and a summary of the training metrics (per task, over the
last ``--summary-steps`` of the checkpoint: crossed fraction, success, return, episode length, terrain level,
every reward term per step). Results: ``OUT/<name>.json`` (``boundary``, the variants, ``walk-mb<M>``),
``OUT/table.md``; a record that exists is not made again, a run left unfinished by an earlier invocation is
resumed.

    python benchmarks/parkour_reward.py --walk-minibatches 1 --out benchmarks/results/parkour_reward
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import re
import shutil
import subprocess
import sys
import time
from typing import Any

import numpy as np
import yaml

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from actors.envs.quadruped.rewards import PARKOUR_REWARD_WEIGHTS  # noqa: E402
from benchmarks.locomotion_compare import ROOT, TERRAINS, run_state, train  # noqa: E402

PARKOUR_TASKS = ("Gap", "Climb", "Hurdle", "TiltedRamp")
#: Extreme Parkour's weights as the screen ran them (actors/envs/quadruped/rewards.py), before its feet_stumble
#: term was implemented: the term is left out so that a rerun repeats the recorded screen.
SCREENED_WEIGHTS: dict[str, float] = {k: v for k, v in PARKOUR_REWARD_WEIGHTS.items() if k != "feet_stumble"}
VARIANTS: dict[str, dict[str, float]] = {
    "ep": dict(SCREENED_WEIGHTS),
    "walk-penalties": {**SCREENED_WEIGHTS, "collision": -1.0, "action_rate": -0.01},
}


def screen_config(walk_steps: int, parkour_steps: int, weights: dict[str, float], minibatches: int = 4,
                  tiny: bool = False, walk_only: bool = False) -> dict[str, Any]:
    """The pretrain arm's config with a walking stage and a parkour-only stage (``walk_only``: the walking
    stage and tasks alone), ``minibatches`` per PPO epoch, ``weights`` on the parkour tasks. ``tiny``: one
    actor of 16 robots, batches of 16 trajectories and episodes of two unrolls (a quick try, and the test): a
    task's turn is four unrolls per robot, so every robot ends episodes in every turn by time limit, whether or
    not it falls (with 100-step episodes, longer than a turn, a task's count grew only on falls)."""
    with open(os.path.join(ROOT, "curricula", "locomotion-pretrain-quick.yaml"), encoding="utf-8") as f:
        cfg = yaml.safe_load(f)
    cfg["name"] = "walk-screen" if walk_only else "parkour-reward-screen"
    cfg["learner"]["minibatches"] = minibatches
    cur = cfg["curriculum"]
    # rounds at step 0 and at the end only
    cur["evaluation"] = {"every_steps": max(10_000_000, 2 * (walk_steps + parkour_steps)), "episodes": 4,
                         "actors": 1, "greedy": True}
    rotate = cur["stages"][0]["rotate_every_steps"]
    cur["stages"] = [
        {"name": "walk", "steps": walk_steps, "role": "atomic", "rotate_every_steps": rotate,
         "tasks": [{"task": t} for t in ("Flat", "Slope", "Stairs")]},
        {"name": "parkour", "steps": parkour_steps, "role": "atomic", "rotate_every_steps": rotate,
         "tasks": [{"task": t} for t in PARKOUR_TASKS]},
    ]
    if walk_only:
        cur["stages"] = cur["stages"][:1]
        cfg["tasks"] = [t for t in cfg["tasks"] if t["name"] not in PARKOUR_TASKS]
    set_parkour_weights(cfg, weights)
    if tiny:
        cfg["actors"].update(count=1, envs_per_actor=16)
        cfg["learner"].update(batch_size=16, log_every_s=0.25)  # records often enough for the summaries
        cfg["env"]["max_episode_steps"] = 2 * int(cfg["actors"]["unroll_length"])
        cur["evaluation"]["episodes"] = 1
        for st in cur["stages"]:  # four batches per task
            st["rotate_every_steps"] = 4 * cfg["learner"]["batch_size"] * int(cfg["actors"]["unroll_length"])
    return cfg


def set_parkour_weights(cfg: dict[str, Any], weights: dict[str, float]) -> None:
    """Give every parkour task of ``cfg`` these reward weights (in place)."""
    for task in cfg["tasks"]:
        if task.get("name") in PARKOUR_TASKS:
            task["env_kwargs"] = {**(task.get("env_kwargs") or {}), "reward_weights": dict(weights)}


def checkpoint_steps(path: str) -> int:
    """The env steps a checkpoint file was saved at."""
    from learner.run.checkpoints import load_checkpoint

    return int(load_checkpoint(path)["env_steps"])


def copy_at_boundary(run_dir: str, dest: str, proc: subprocess.Popen, poll_s: float = 0.5) -> int:
    """While the first run trains, copy its directory to ``dest`` as soon as the learner logs the checkpoint
    it took when the parkour stage began; returns that checkpoint's step. A periodic checkpoint may have
    replaced ``latest.pt`` by the time of the copy: then ``previous.pt`` is the boundary one, and the two are
    swapped in the copy."""
    pattern = re.compile(rf"checkpoint at step ([\d,]+) \(task boundary, {re.escape(PARKOUR_TASKS[0])}\)")
    while True:
        running = proc.poll() is None  # read before the log, so a run that just ended is still searched
        for log in glob.glob(os.path.join(run_dir, "logs", "learner*.log")):
            with open(log, encoding="utf-8", errors="replace") as f:
                m = pattern.search(f.read())
            if m:
                step = int(m.group(1).replace(",", ""))
                shutil.copytree(run_dir, dest, ignore=shutil.ignore_patterns("*.lock"))
                ck = os.path.join(dest, "checkpoints")
                if checkpoint_steps(os.path.join(ck, "latest.pt")) != step:
                    os.replace(os.path.join(ck, "previous.pt"), os.path.join(ck, "boundary.pt"))
                    os.replace(os.path.join(ck, "latest.pt"), os.path.join(ck, "previous.pt"))
                    os.replace(os.path.join(ck, "boundary.pt"), os.path.join(ck, "latest.pt"))
                if checkpoint_steps(os.path.join(ck, "latest.pt")) != step:
                    shutil.rmtree(dest)
                    raise RuntimeError(f"{run_dir}: its checkpoint of step {step} was replaced before it could be "
                                       f"copied; make --parkour-steps longer")
                return step
        if not running:
            raise RuntimeError(f"{run_dir}: the run ended without a checkpoint at the start of its parkour stage")
        time.sleep(poll_s)


def first_run(args: argparse.Namespace, runs: str) -> None:
    """Train the walking run (the first variant) and copy its boundary checkpoint to ``runs/boundary``."""
    name = args.variants[0]
    run_dir, boundary = os.path.join(runs, name), os.path.join(runs, "boundary")
    if os.path.isdir(boundary) and run_state(run_dir) == "finished":
        return
    if os.path.isdir(boundary):  # the boundary copy exists: just bring the first run to its end
        train(os.path.join(runs, f"{name}.yaml"), run_dir)
        return
    if run_state(run_dir) != "absent":
        raise RuntimeError(f"{run_dir} exists but {boundary} does not: remove {run_dir} to start over")
    cfg_path = os.path.join(runs, f"{name}.yaml")
    with open(cfg_path, "w", encoding="utf-8") as f:
        yaml.safe_dump(screen_config(args.walk_steps, args.parkour_steps, VARIANTS[name], args.minibatches,
                                     args.tiny), f, sort_keys=False)
    proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", "run", cfg_path, "--run-dir", run_dir], cwd=ROOT)
    try:
        step = copy_at_boundary(run_dir, boundary, proc)
        print(f"copied the boundary checkpoint (step {step:,}) to {boundary}", flush=True)
        if proc.wait() != 0:
            raise RuntimeError(f"{run_dir}: dpnet run failed")
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait()


def variant_run(name: str, runs: str) -> None:
    """Continue a copy of the boundary run directory with the variant's parkour weights to the end."""
    run_dir = os.path.join(runs, name)
    if run_state(run_dir) == "absent":
        shutil.copytree(os.path.join(runs, "boundary"), run_dir)
        cfg_file = os.path.join(run_dir, "config.yaml")
        with open(cfg_file, encoding="utf-8") as f:
            cfg = yaml.safe_load(f)
        set_parkour_weights(cfg, VARIANTS[name])
        with open(cfg_file, "w", encoding="utf-8") as f:
            yaml.safe_dump(cfg, f, sort_keys=False)
    if run_state(run_dir) != "finished":
        subprocess.run([sys.executable, "-m", "deploy.cli", "run", "--resume", run_dir], check=True, cwd=ROOT)
    if run_state(run_dir) != "finished":
        raise RuntimeError(f"{run_dir}: the run did not finish; run the driver again to resume it")


def walk_run(minibatches: int, runs: str, args: argparse.Namespace) -> str:
    """The walking stage alone with ``minibatches`` per epoch, trained to its end; returns its run directory."""
    name = f"walk-mb{minibatches}"
    cfg_path = os.path.join(runs, f"{name}.yaml")
    if not os.path.exists(cfg_path):
        with open(cfg_path, "w", encoding="utf-8") as f:
            yaml.safe_dump(screen_config(args.walk_steps, args.parkour_steps, VARIANTS["ep"], minibatches, args.tiny,
                                         walk_only=True), f, sort_keys=False)
    train(cfg_path, os.path.join(runs, name))
    return os.path.join(runs, name)


def parkour_summary(run_dir: str, last_steps: float, until: int) -> dict[str, Any]:
    """Per task that played episodes in the window, the mean over the metrics records of the ``last_steps``
    env steps up to step ``until`` (the checkpoint evaluated: the boundary copy also holds records written after
    its checkpoint). A task's figures are over its last 100 episodes at each record."""
    with open(os.path.join(run_dir, "metrics.jsonl"), encoding="utf-8") as f:
        recs = [r for r in map(json.loads, f) if int(r.get("step", 0)) <= until]
    end = max(int(r.get("step", 0)) for r in recs)
    out: dict[str, Any] = {}
    for task in (*PARKOUR_TASKS, "Flat", "Slope", "Stairs"):
        sel = [r for r in recs if r.get("step", 0) >= end - last_steps and f"train/{task}/return" in r]
        episodes = [r[f"train/{task}/episodes"] for r in sel if f"train/{task}/episodes" in r]
        # the task's episode count when the window opened (its last record before it; 0 if none): a task
        # whose count did not grow since played no episode in the window (figures of an earlier stage).
        # Against the window's own first record instead, a window holding one record (a short run's
        # records are seconds apart) would drop every task
        before = [r[f"train/{task}/episodes"] for r in recs
                  if r.get("step", 0) < end - last_steps and f"train/{task}/episodes" in r]
        if not episodes or max(episodes) <= (before[-1] if before else 0):
            continue

        def mean(key: str) -> float | None:
            vals = [r[key] for r in sel if isinstance(r.get(key), (int, float))]
            return round(float(np.mean(vals)), 5) if vals else None

        levels = [r[f"curriculum/terrain_level/{task}"] for r in recs if f"curriculum/terrain_level/{task}" in r]
        terms = sorted({k.rsplit("/", 1)[1] for r in sel for k in r if k.startswith(f"train/{task}/reward/")})
        out[task] = {"records": len(sel), **{k: mean(f"train/{task}/{k}") for k in
                                              ("progress", "success", "return", "length")},
                     "terrain_level_end": levels[-1] if levels else None,
                     "reward_per_step": {t: mean(f"train/{task}/reward/{t}") for t in terms}}
    return out


def evaluate(name: str, run_dir: str, args: argparse.Namespace) -> dict[str, Any]:
    """TLR of ``run_dir``'s latest checkpoint on all seven terrains, and the training summary; saved as
    ``OUT/<name>.json``."""
    out = os.path.join(args.out, f"{name}.json")
    if os.path.exists(out):
        with open(out, encoding="utf-8") as f:
            return json.load(f)
    tlr_json = os.path.join(args.out, "tlr", f"{name}.json")
    os.makedirs(os.path.dirname(tlr_json), exist_ok=True)
    extra = ["--max-steps", str(args.eval_max_steps)] if args.eval_max_steps else []
    if not os.path.exists(tlr_json):  # an earlier invocation may have evaluated it before stopping
        subprocess.run([sys.executable, "-m", "deploy.cli", "eval-tlr", os.path.join(run_dir, "checkpoints",
                        "latest.pt"), "--terrain", "all", "--agents", str(args.agents), "--json", tlr_json,
                        "--no-save", *extra], check=True, cwd=ROOT)
    with open(tlr_json, encoding="utf-8") as f:
        tlr = json.load(f)
    step = checkpoint_steps(os.path.join(run_dir, "checkpoints", "latest.pt"))
    rec = {"variant": name, "parkour_weights": VARIANTS.get(name), "checkpoint_step": step,
           "tlr": {t: tlr["terrains"][t]["tlr"] for t in TERRAINS}, "avg_tlr": tlr["avg_tlr"],
           "parkour_speed": tlr.get("parkour_speed"), "tlr_success_rate": {
               t: tlr["terrains"][t]["success_rate"] for t in TERRAINS},
           "training": parkour_summary(run_dir, args.summary_steps, step)}
    with open(out, "w", encoding="utf-8") as f:
        json.dump(rec, f, indent=1)
    return rec


def table(records: list[dict[str, Any]]) -> str:
    """TLRs and the parkour stage's training figures per variant (Markdown)."""
    head = "| checkpoint | " + " | ".join(TERRAINS) + " | Avg.TLR | parkour return / crossed / level (mean of 4) |"
    lines = [head, "|" + "---|" * (len(TERRAINS) + 3)]
    for rec in records:
        tr = [rec["training"].get(t) for t in PARKOUR_TASKS]
        if not all(tr):
            extra = "—"
        else:
            keys = ("return", "progress", "terrain_level_end")
            extra = " / ".join(f"{np.mean([x[k] for x in tr]):.2f}" for k in keys)
        lines.append(f"| {rec['variant']} (step {rec['checkpoint_step']:,}) | "
                     + " | ".join(f"{rec['tlr'][t]:.1f}" for t in TERRAINS) + f" | {rec['avg_tlr']:.2f} | {extra} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    p.add_argument("--walk-steps", type=int, default=1_500_000)
    p.add_argument("--minibatches", type=int, default=4, help="learner.minibatches of the walking run and variants")
    p.add_argument("--walk-minibatches", nargs="*", type=int, default=[],
                   help="walking-stage-only runs with these learner.minibatches (the walking screen)")
    p.add_argument("--parkour-steps", type=int, default=1_500_000)
    p.add_argument("--summary-steps", type=float, default=400_000, help="training summary over the last N steps")
    p.add_argument("--agents", type=int, default=250, help="eval-tlr agents per terrain")
    p.add_argument("--eval-max-steps", type=int, default=None, help="eval-tlr --max-steps (quick tries)")
    p.add_argument("--tiny", action="store_true", help="1 actor x 16 robots, 2-unroll episodes (quick tries)")
    p.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "results", "parkour_reward"))
    args = p.parse_args()
    runs = os.path.join(args.out, "runs")
    os.makedirs(runs, exist_ok=True)
    first_run(args, runs)
    for name in args.variants[1:]:
        variant_run(name, runs)
    records = [evaluate("boundary", os.path.join(runs, "boundary"), args)]
    records += [evaluate(name, os.path.join(runs, name), args) for name in args.variants]
    for m in args.walk_minibatches:
        if not os.path.exists(os.path.join(args.out, f"walk-mb{m}.json")):
            walk_run(m, runs, args)
        records.append(evaluate(f"walk-mb{m}", os.path.join(runs, f"walk-mb{m}"), args))
    md = table(records)
    with open(os.path.join(args.out, "table.md"), "w", encoding="utf-8") as f:
        f.write(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
