"""What one evaluation round of the quick MiniHack curriculum costs an evaluator: its tasks one after another
(``evaluation.tasks_per_actor: 1``, and how every round ran before) against all of them in one job (the default,
:mod:`actors.eval_group`), built afresh and on the environments the evaluator kept from its last job.

For each network (the shipped quick DPNet-CNN and its parameter-matched plain twin, fresh weights) it
builds the evaluation jobs an actor of ``curricula/minihack-10-quick.yaml`` is sent for a periodic round
(``episodes`` per task and mode, both modes) and plays them to the end on one thread, as the actor does:
environment construction and the episodes, wall seconds, and the environment steps played. Fresh weights
make every corridor episode run to its time limit, as in the early rounds of a run, so the figures are the
expensive end of a round. It prints a table and writes ``benchmarks/results/eval_round.json``.

    python benchmarks/eval_round.py [--repeats 2] [--final]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import ROOT, save_results  # noqa: E402

CONFIG = os.path.join(ROOT, "curricula", "minihack-10-quick.yaml")
NETWORKS = {"dpnet": None, "plain twin": "curricula/models/ablations/minihack-quick-glyph-plain-twin.yaml"}


def make_run(model_file: str | None, final: bool) -> Any:
    """The learner's run state of the quick config (``model_file``: its model block instead), with the
    round of step 50,000 open (``final``: the round at the end of the budget, ``final_episodes``)."""
    import torch
    import yaml

    from benchmarks.compare import load_model_block
    from curricula.loader import parse_config
    from learner.run.state import Run

    with open(CONFIG, encoding="utf-8") as f:
        cfg = yaml.safe_load(f)
    if model_file is not None:
        cfg["model"] = load_model_block(os.path.join(ROOT, model_file))
        for key in ("gate_lr_scale", "gate_eps"):
            cfg["optimizer"].pop(key, None)
    run = Run("bench", parse_config(yaml.safe_dump(cfg)), None, torch.device("cpu"))
    while run.controller.eval_pending():
        run.controller.abandon_eval("the benchmark opens its own round")
    run.controller.begin_eval(run.controller.total_steps if final else 50_000)
    return run


def play_job(run: Any, labels: tuple[str, ...], spares: dict | None = None) -> dict[str, float]:
    """Build and play one evaluation job of ``labels`` to its end: build and play wall seconds, env steps
    (``spares``: play on these environments where they fit, as an evaluator's next job does, and leave the
    job's own there afterwards)."""
    from actors.eval_group import make_task
    from curricula.allocation import ActorJob
    from protocol.assignment import TaskAssignment
    from protocol.cputime import ACTOR_COMPONENTS, CpuLedger

    asg = TaskAssignment.from_wire(run.payload(ActorJob(labels[0], "eval", 0.0, False, labels[1:])).to_wire())
    t0 = time.perf_counter()
    job = make_task(asg, 0, 0, None, spares)
    t1 = time.perf_counter()
    steps, ledger = 0, CpuLedger(ACTOR_COMPONENTS)
    try:
        job.policy.load({k: v.numpy() for k, v in run.model.state_dict().items()}, 1)
        while not job.eval_done:
            steps += job.play(job.T, ledger)[0]
    finally:
        if spares is not None:
            spares.update(job.spares())
        else:
            job.close()
    return {"build_s": t1 - t0, "play_s": time.perf_counter() - t1, "env_steps": steps, "reused": job.reused}


def round_cost(run: Any, batched: bool, labels: tuple[str, ...] = (), spares: dict | None = None) -> dict[str, Any]:
    """One round of ``labels`` (default: every task): each task alone, one after another, or all of them in
    one job (``spares``: on the environments of the last round's job, :func:`play_job`)."""
    labels = labels or tuple(t.label for t in run.cfg.tasks)
    jobs = [labels] if batched else [(x,) for x in labels]
    parts = [play_job(run, j, spares) for j in jobs]
    out: dict[str, Any] = {k: sum(p[k] for p in parts) for k in ("build_s", "play_s", "env_steps", "reused")}
    out["wall_s"] = out["build_s"] + out["play_s"]
    if not batched:
        out["per_task_s"] = {x: round(p["build_s"] + p["play_s"], 3) for x, p in zip(labels, parts)}
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=2, help="rounds per setting (the table gives the fastest)")
    p.add_argument("--final", action="store_true", help="the final round (final_episodes per task and mode)")
    p.add_argument("--out", default="eval_round")
    args = p.parse_args()
    import torch

    torch.set_num_threads(1)
    res: dict[str, Any] = {}
    lines = ["| network | tasks one after another (before): wall s (build + play) | one job: wall s (build + play) "
             "| one job on the last round's environments | speed-up | env steps (one job) |",
             "|---|---|---|---|---|---|"]
    for name, model_file in NETWORKS.items():
        run = make_run(model_file, args.final)
        res[name] = {}
        spares: dict = {}
        for mode in ("sequential", "batched", "reused"):
            tries = []
            for i in range(args.repeats):
                if mode == "reused" and not spares:
                    round_cost(run, True, spares=spares)  # the round before: its job leaves its environments
                tries.append(round_cost(run, mode != "sequential", spares=spares if mode == "reused" else None))
                print(f"{name}, {mode}, round {i + 1}/{args.repeats}: {tries[-1]['wall_s']:.2f} s", flush=True)
            res[name][mode] = min(tries, key=lambda r: r["wall_s"])
            res[name][mode]["tries_wall_s"] = [round(t["wall_s"], 3) for t in tries]
        for t in spares.values():
            t.close()
        s, b, r = res[name]["sequential"], res[name]["batched"], res[name]["reused"]
        lines.append(f"| {name} | {s['wall_s']:.2f} ({s['build_s']:.2f} + {s['play_s']:.2f}) | {b['wall_s']:.2f} "
                     f"({b['build_s']:.2f} + {b['play_s']:.2f}) | {r['wall_s']:.2f} ({r['build_s']:.2f} + "
                     f"{r['play_s']:.2f}) | {s['wall_s'] / r['wall_s']:.2f}x | {b['env_steps']:,} |")
    print("\n".join(lines))
    print("written to", save_results(args.out, {"settings": vars(args), "rounds": res, "table": lines}))


if __name__ == "__main__":
    main()
