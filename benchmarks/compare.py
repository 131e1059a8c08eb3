"""The ten-task MiniHack comparison as one command: naive fine-tuning, EWC, joint multi-task training and
DPNet with progressive training, on one budget, seeds apart, resumable across invocations.

Every arm trains the ten tasks of ``curricula/minihack-10-quick.yaml`` for the same total number of
environment steps with the same observation preset and recurrent core, and networks whose parameter
counts are within 10% of each other (checked before anything runs):

- ``naive``: the plain network, the tasks one after another in the atomic-to-compositional order, two
  cycles, no regulariser (fine-tuning);
- ``ewc``: the same, with EWC (Table S1's lambda and Fisher samples as ``curricula/minihack-10-paper.yaml``
  ships them, whatever the quick config's regulariser; the penalty on from the second task,
  the reading of Appendix D's "in each epoch, EWC was incorporated" that docs/FIDELITY.md defends);
- ``ewc-cora``: the same EWC with CORA's rule (the penalty only once the current task has trained one
  visit's worth of steps over the run, i.e. off in the first cycle): the other reading, measured;
- ``joint``: the plain network on all ten tasks at once (one stage, actors rotating round-robin over the
  tasks), no regulariser: the multi-task upper reference;
- ``dpnet``: DPNet (branches, gates) with progressive training: atomic-to-compositional order, EWC;
- ``dpnet-noreg``: the same DPNet and order without EWC: what the architecture does apart from the penalty;
- ``dpnet-joint``: the DPNet on all ten tasks at once, as ``joint``: what its gates do against the
  conflicts of multi-task training (the paper's title), with no curriculum in the way.

A run whose results file exists under ``benchmarks/results/compare/`` is skipped, so a table that does
not fit one session is completed by running the same command again. The table (per task: final reward
mean ± std over seeds, forgetting; R_final) is printed beside the random policy and the paper's
Table S3, written to ``benchmarks/results/compare-spt<N>.json`` / ``.md`` and drawn in ``.png`` (N: the
steps per task, part of every file name so that budgets never mix).

    python benchmarks/compare.py [--arms naive ewc joint dpnet] [--seeds 1 2 3] [--steps-per-task N]
"""
from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time
from typing import Any, Optional

import numpy as np
import yaml

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import QUICK_MINIHACK, RESULTS, ROOT, bench_dir, machine, paper_ewc, run_dpnet  # noqa: E402
from protocol.assignment import EXPLORATION_STOPS  # noqa: E402

QUICK = QUICK_MINIHACK
MODELS = os.path.join(ROOT, "curricula", "models")
PLAIN_MODEL = os.path.join(MODELS, "ablations", "minihack-quick-glyph-map-lstm-plain.yaml")
DPNET_MODEL = os.path.join(MODELS, "minihack-quick-glyph-map-lstm.yaml")
OUT_DIR = os.path.join(RESULTS, "compare")
ARMS = ("naive", "ewc", "ewc-cora", "joint", "dpnet", "dpnet-noreg", "dpnet-joint")
JOINT_ARMS = ("joint", "dpnet-joint")


def load_model_block(path: str) -> dict[str, Any]:
    """The ``model:`` mapping of a model block file (top-level ``model:``) or a run config."""
    with open(path, encoding="utf-8") as f:
        data = yaml.safe_load(f)
    return dict(data["model"])


def arm_config(base: dict[str, Any], arm: str, plain: dict[str, Any], dpnet: dict[str, Any],
               steps_per_task: int, core: Optional[dict[str, Any]], observation: str, seed: int,
               eval_every: int, final_episodes: int) -> dict[str, Any]:
    """The run config of one arm and seed (see the module docstring)."""
    cfg = copy.deepcopy(base)
    cfg["name"] = f"compare-{arm}"
    cfg["seed"] = int(seed)
    cfg["env"]["observation"] = observation
    model = copy.deepcopy(dpnet if arm.startswith("dpnet") else plain)
    if core is not None:
        model["core"] = dict(core)
    cfg["model"] = model
    cur = cfg["curriculum"]
    cur["steps_per_task"] = int(steps_per_task)
    cycles = int(cur.get("cycles", 2))
    ev = dict(cur.get("evaluation") or {})
    ev.update({"every_steps": int(eval_every), "final_episodes": int(final_episodes)})
    cur["evaluation"] = ev
    reg = paper_ewc()
    if arm in ("naive", "dpnet-noreg", *JOINT_ARMS):
        cur["regularizer"] = {"kind": "none"}
    elif arm == "ewc-cora":
        cur["regularizer"] = {**reg, "kind": "ewc", "min_task_steps": int(steps_per_task),
                              "min_task_steps_scope": "total"}
    else:  # ewc, dpnet: the penalty from the second task on
        cur["regularizer"] = {**reg, "kind": "ewc", "min_task_steps": 0}
    if arm in JOINT_ARMS:
        total = steps_per_task * len(cfg["tasks"]) * cycles
        labels = [t["id"].removeprefix("MiniHack-").removesuffix("-v0") for t in cfg["tasks"]]
        for key in ("order", "steps_per_task", "cycles", "type_order", "interleave"):
            cur.pop(key, None)
        cur["stages"] = [{"name": "joint", "steps": int(total), "rotate_every_steps": int(steps_per_task) // 5,
                          "tasks": [{"task": x} for x in labels]}]
    return cfg


def override(cfg: dict[str, Any], gate_lr_scale: Optional[float] = None, gate_eps: Optional[float] = None,
             fisher_estimator: Optional[str] = None, ewc_lambda: Optional[float] = None,
             entropy_cost: Optional[float] = None, exploration_bonus: Optional[float] = None,
             exploration_stop: Optional[str] = None) -> None:
    """Apply the command line's settings (None: keep the quick config's) to one arm's ``cfg`` in place. The gate
    settings go to every arm (a no-op for the plain network, which has no gates, so budgets stay equal); the
    Fisher estimator and lambda only to the arms whose regulariser is EWC; the entropy cost and the
    exploration bonus (and when it stops) to every arm."""
    if entropy_cost is not None:
        cfg.setdefault("loss", {})["entropy_cost"] = entropy_cost
    if exploration_bonus is not None:
        cfg.setdefault("env", {})["exploration_bonus"] = exploration_bonus
    if exploration_stop is not None:
        cfg.setdefault("env", {})["exploration_stop"] = exploration_stop
    if gate_lr_scale is not None:
        cfg.setdefault("optimizer", {})["gate_lr_scale"] = gate_lr_scale
    if gate_eps is not None:
        cfg.setdefault("optimizer", {})["gate_eps"] = gate_eps
    reg = cfg["curriculum"]["regularizer"]
    if reg.get("kind") == "ewc":
        if fisher_estimator is not None:
            reg["fisher_estimator"] = fisher_estimator
        if ewc_lambda is not None:
            reg["lambda_"] = ewc_lambda


def build_network(cfg: dict[str, Any]) -> tuple[Any, Any, Any]:
    """(network, parsed run config, task-set info) of ``cfg``: the network built for its task set as the
    learner builds it."""
    from actors.envs.tasks import describe_task_set
    from curricula.loader import parse_config
    from learner.models import build_model
    from learner.run.state import task_specs

    rc = parse_config(yaml.safe_dump(cfg), "<compare>")
    info = describe_task_set(task_specs(rc), rc.env.observation)
    return build_model(rc.model, info.obs_space, info.action_space), rc, info


def parameter_count(cfg: dict[str, Any]) -> int:
    """Parameters of the network ``cfg`` builds for its task set (as the learner builds it)."""
    return int(sum(p.numel() for p in build_network(cfg)[0].parameters()))


def result_path(arm: str, seed: int, steps_per_task: int, tag: str = "") -> str:
    """Where one finished run's summary is kept (in the repository, so later sessions skip it); the budget
    and the variant tag are part of the name, so runs of different budgets or settings never mix."""
    return os.path.join(OUT_DIR, f"{arm}{'-' + tag if tag else ''}-spt{steps_per_task}-seed{seed}.json")


def run_arm(cfg: dict[str, Any], arm: str, seed: int, max_seconds: float, out_path: str) -> Optional[dict[str, Any]]:
    """Train one arm and seed with ``dpnet run``; returns its summary (None if it did not finish)."""
    run_dir = os.path.join(bench_dir(), f"compare-{arm}-seed{seed}-{time.strftime('%Y%m%d-%H%M%S')}")
    res = run_dpnet(cfg, run_dir, max_seconds, progress=True)
    results = _read(os.path.join(run_dir, "results.json"))
    summary = _read(os.path.join(run_dir, "summary.json")) or {}
    if results is None or summary.get("state") != "finished":
        print(f"  [{arm} seed {seed}] did not finish (state {summary.get('state')}, rc {res['returncode']}); "
              f"nothing recorded, run it again", flush=True)
        return None
    sps = [m["perf/avg_sps"] for m in res["metrics"] if isinstance(m.get("perf/avg_sps"), (int, float))]
    out = {"arm": arm, "seed": seed, "run_dir": run_dir, "wall_s": res["wall_s"], "env_steps": summary.get("env_steps"),
           "avg_sps": sps[-1] if sps else None, "results": results, "config": cfg,
           "evaluations": _read(os.path.join(run_dir, "evaluations.json")), "machine": machine()}
    os.makedirs(OUT_DIR, exist_ok=True)
    with open(out_path, "w", encoding="utf-8") as f:
        json.dump(out, f, indent=1)
    return out


def _read(path: str) -> Optional[Any]:
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def table(runs: list[dict[str, Any]], arms: list[str], random_policy: dict[str, float]) -> dict[str, Any]:
    """Per task and arm: final reward mean, std (ddof 0) and seed count; forgetting; R_final per arm."""
    from curricula.results import TABLE_S3, TABLE_S3_R_FINAL, forgetting_after_training

    after = {id(r): forgetting_after_training(r["results"].get("history") or [], r["results"].get("schedule") or {})
             for r in runs}  # recomputed, so runs recorded before results.json had it count too

    tasks: list[str] = []
    for r in runs:
        for t in r["results"].get("tasks", []):
            if t["task"] not in tasks:
                tasks.append(t["task"])
    rows = []
    for task in tasks:
        row: dict[str, Any] = {"task": task, "random": random_policy.get(task),
                               "paper_ewc": TABLE_S3.get("EWC", {}).get(task, (None,))[0],
                               "paper_ours": TABLE_S3.get("Ours", {}).get(task, (None,))[0]}
        for arm in arms:
            vals = [t for r in runs if r["arm"] == arm for t in r["results"]["tasks"] if t["task"] == task]
            fin = [t["final"] for t in vals if t.get("final") is not None]
            fg = [t["forgetting"] for t in vals if t.get("forgetting") is not None]
            fa = [v for r in runs if r["arm"] == arm and (v := after[id(r)].get(task)) is not None]
            row[arm] = {"mean": float(np.mean(fin)) if fin else None, "std": float(np.std(fin)) if fin else None,
                        "n": len(fin), "forgetting": float(np.mean(fg)) if fg else None,
                        "forgetting_after": float(np.mean(fa)) if fa else None}
        rows.append(row)
    r_final = {}
    for arm in arms:
        vals = [r["results"]["R_final"] for r in runs if r["arm"] == arm and r["results"].get("R_final") is not None]
        fg = [r["results"]["mean_forgetting"] for r in runs
              if r["arm"] == arm and r["results"].get("mean_forgetting") is not None]
        fa = [float(np.mean(list(v))) for r in runs
              if r["arm"] == arm and (v := [x for x in after[id(r)].values() if x is not None])]
        r_final[arm] = {"mean": float(np.mean(vals)) if vals else None, "std": float(np.std(vals)) if vals else None,
                        "n": len(vals), "seeds": sorted(r["seed"] for r in runs if r["arm"] == arm),
                        "forgetting": float(np.mean(fg)) if fg else None,
                        "forgetting_after": float(np.mean(fa)) if fa else None}
    rand = [v for v in random_policy.values() if v is not None]
    return {"rows": rows, "R_final": r_final, "random_R_final": float(np.mean(rand)) if rand else None,
            "paper_R_final": {k: v[0] for k, v in TABLE_S3_R_FINAL.items()}, "paired": paired(runs, arms)}


def paired(runs: list[dict[str, Any]], arms: list[str]) -> list[dict[str, Any]]:
    """R_final differences between two arms on the seeds both have run (arm a minus arm b, for a listed
    before b): per seed, their mean, its standard error (std ddof 1 over sqrt(n); None below 2 seeds) and
    how many seeds a is ahead. The arms of one seed share the task order and the env seeds, so the
    per-seed difference removes what a seed does to both."""
    by = {(r["arm"], r["seed"]): r["results"].get("R_final") for r in runs}
    out = []
    for i, a in enumerate(arms):
        for b in arms[i + 1:]:
            seeds = sorted(s for (arm, s), v in by.items() if arm == a and v is not None
                           and by.get((b, s)) is not None)
            if not seeds:
                continue
            d = np.array([by[(a, s)] - by[(b, s)] for s in seeds], dtype=np.float64)
            se = float(np.std(d, ddof=1) / np.sqrt(len(d))) if len(d) > 1 else None
            out.append({"a": a, "b": b, "seeds": seeds, "diff": [float(x) for x in d], "mean": float(d.mean()),
                        "se": se, "a_ahead": int(np.sum(d > 0))})
    return out


def markdown(tab: dict[str, Any], arms: list[str]) -> str:
    """The table as Markdown (mean ± std over seeds, n seeds; forgetting in brackets)."""
    def cell(c: Optional[dict[str, Any]]) -> str:
        if not c or c.get("mean") is None:
            return "not run"
        fg, after = "", c.get("forgetting_after")
        if c.get("forgetting") is not None:
            fg = f" ({c['forgetting']:.2f}" + ("" if after is None else f" / {round(after, 2) + 0.0:+.2f}") + ")"
            # + 0.0: a rounded -0.0 prints as +0.00
        return f"{c['mean']:+.3f} ± {c['std']:.3f} (n={c['n']}){fg}"

    head = "| task | random | " + " | ".join(arms) + " | paper EWC | paper Ours |"
    lines = [head, "|" + "---|" * (len(arms) + 4)]
    for row in tab["rows"]:
        rnd = "-" if row["random"] is None else f"{row['random']:+.3f}"
        lines.append(f"| {row['task']} | {rnd} | " + " | ".join(cell(row[a]) for a in arms) +
                     f" | {row['paper_ewc'] if row['paper_ewc'] is not None else '-'} | "
                     f"{row['paper_ours'] if row['paper_ours'] is not None else '-'} |")
    rr = tab["random_R_final"]
    lines.append(f"| **R_final** | {'-' if rr is None else f'{rr:+.3f}'} | " +
                 " | ".join(cell(tab["R_final"][a]) for a in arms) +
                 f" | {tab['paper_R_final'].get('EWC', '-')} | {tab['paper_R_final'].get('Ours', '-')} |")
    text = "\n".join(lines) + ("\n\nCells: final reward mean ± std (ddof 0) over n seeds; (mean forgetting: the maximum's, / after "
                                   "training, Continual World's, which noisy evaluations do not bias upwards).\n")
    for c in tab.get("paired", []):
        se = "" if c["se"] is None else f" ± {c['se']:.3f} (SE)"
        text += (f"\nR_final, {c['a']} - {c['b']} on the same seeds {c['seeds']}: "
                 + ", ".join(f"{d:+.3f}" for d in c["diff"])
                 + f"; mean {c['mean']:+.3f}{se}; {c['a']} ahead on {c['a_ahead']} of {len(c['seeds'])}\n")
    return text


def draw(tab: dict[str, Any], arms: list[str], path: str) -> None:
    """Grouped bars: final reward per task and arm with the seed std as error bars; random policy dots."""
    from matplotlib.figure import Figure

    rows = tab["rows"] + [{"task": "R_final", "random": tab["random_R_final"], **tab["R_final"]}]
    fig = Figure(figsize=(12, 4.5), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    width = 0.8 / max(1, len(arms))
    x = np.arange(len(rows))
    for i, arm in enumerate(arms):
        means = [np.nan if not r.get(arm) or r[arm]["mean"] is None else r[arm]["mean"] for r in rows]
        stds = [0.0 if not r.get(arm) or r[arm]["std"] is None else r[arm]["std"] for r in rows]
        ax.bar(x + (i - (len(arms) - 1) / 2) * width, means, width, yerr=stds, capsize=2, label=arm)
    ax.plot(x, [np.nan if r["random"] is None else r["random"] for r in rows], "k_", markersize=14, mew=2,
            label="random policy")
    ax.axhline(0, color="grey", lw=0.5)
    ax.set_xticks(x)
    ax.set_xticklabels([r["task"] for r in rows], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("final evaluation return")
    ax.set_title("MiniHack ten tasks: final reward per task (mean ± std over seeds)")
    ax.legend(fontsize=8, ncol=len(arms) + 1)
    fig.tight_layout()
    fig.savefig(path)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--arms", nargs="+", default=["dpnet", "naive", "ewc", "joint"], choices=ARMS)
    p.add_argument("--seeds", type=int, nargs="+", default=[1])
    p.add_argument("--steps-per-task", type=int, default=40_000)
    p.add_argument("--observation", default="glyph-map")
    p.add_argument("--plain-model", default=PLAIN_MODEL)
    p.add_argument("--dpnet-model", default=DPNET_MODEL)
    p.add_argument("--core", default="model", help="lstm:H, none, or model (keep the model files' core)")
    p.add_argument("--eval-every", type=int, default=None, help="default: every task visit (steps per task)")
    p.add_argument("--final-episodes", type=int, default=20)
    p.add_argument("--random-episodes", type=int, default=50)
    p.add_argument("--max-seconds", type=float, default=3600, help="wall-time limit of one run")
    p.add_argument("--report-only", action="store_true", help="only rebuild the table from recorded runs")
    p.add_argument("--gate-lr-scale", type=float, default=None, help="optimizer.gate_lr_scale (DPNet's gates)")
    p.add_argument("--gate-eps", type=float, default=None, help="optimizer.gate_eps (DPNet's gates)")
    p.add_argument("--fisher-estimator", choices=("expected", "sampled"), default=None,
                   help="curriculum.regularizer.fisher_estimator of the EWC arms (default: the paper config's)")
    p.add_argument("--ewc-lambda", type=float, default=None,
                   help="curriculum.regularizer.lambda_ of the EWC arms (default: the paper config's, Table S1's 100)")
    p.add_argument("--entropy-cost", type=float, default=None,
                   help="loss.entropy_cost of every arm (default: the quick config's, Table S1's 0.01)")
    p.add_argument("--exploration-bonus", type=float, default=None,
                   help="env.exploration_bonus of every arm: training reward per newly seen map cell (default: none)")
    p.add_argument("--exploration-stop", choices=EXPLORATION_STOPS, default=None,
                   help="env.exploration_stop of every arm (goal_seen: no bonus once the goal is on the map)")
    p.add_argument("--tag", default="", help="a variant's name in its result files (e.g. gates10)")
    args = p.parse_args()

    with open(QUICK, encoding="utf-8") as f:
        base = yaml.safe_load(f)
    plain, dpnet = load_model_block(args.plain_model), load_model_block(args.dpnet_model)
    core = (None if args.core == "model" else {"kind": "none"} if args.core == "none"
            else {"kind": args.core.split(":")[0], "hidden": int(args.core.split(":")[1])})
    every = args.eval_every or args.steps_per_task
    cfgs = {(a, s): arm_config(base, a, plain, dpnet, args.steps_per_task, core, args.observation, s, every,
                               args.final_episodes) for a in args.arms for s in args.seeds}
    for cfg in cfgs.values():
        override(cfg, gate_lr_scale=args.gate_lr_scale, gate_eps=args.gate_eps,
                 fisher_estimator=args.fisher_estimator, ewc_lambda=args.ewc_lambda, entropy_cost=args.entropy_cost,
                 exploration_bonus=args.exploration_bonus, exploration_stop=args.exploration_stop)
    counts = {a: parameter_count(cfgs[(a, args.seeds[0])]) for a in args.arms}
    print("parameters: " + ", ".join(f"{a} {n:,}" for a, n in counts.items()), flush=True)
    lo, hi = min(counts.values()), max(counts.values())
    if hi > 1.1 * lo:
        raise SystemExit(f"parameter counts differ by more than 10% ({lo:,} .. {hi:,}): not a fair comparison")

    rand_path = os.path.join(OUT_DIR, "random-policy.json")
    rand = _read(rand_path)
    if rand is None:
        from benchmarks.minihack_sequence import random_policy_returns

        print(f"random policy, {args.random_episodes} episodes per task", flush=True)
        rand = random_policy_returns(base, args.random_episodes)
        os.makedirs(OUT_DIR, exist_ok=True)
        with open(rand_path, "w", encoding="utf-8") as f:
            json.dump(rand, f, indent=1)

    spt = args.steps_per_task
    todo = [(a, s) for s in args.seeds for a in args.arms if not os.path.exists(result_path(a, s, spt, args.tag))]
    if not args.report_only:
        total = args.steps_per_task * len(base["tasks"]) * int(base["curriculum"].get("cycles", 2))
        print(f"{len(todo)} run(s) to do ({len(cfgs) - len(todo)} recorded), {total:,} steps each", flush=True)
        t0 = time.time()
        for k, (arm, seed) in enumerate(todo):
            print(f"[{k + 1}/{len(todo)}] {arm} seed {seed} ({(time.time() - t0) / 60:.0f} min so far)", flush=True)
            run_arm(cfgs[(arm, seed)], arm, seed, args.max_seconds, result_path(arm, seed, spt, args.tag))
    runs = [r for (a, s) in cfgs if (r := _read(result_path(a, s, spt, args.tag))) is not None]
    tab = table(runs, list(args.arms), rand)
    md = markdown(tab, list(args.arms))
    print("\n" + md)
    out = {"settings": {**vars(args), "parameters": counts}, "machine": machine(), "table": tab,
           "runs": [{k: r[k] for k in ("arm", "seed", "wall_s", "env_steps", "avg_sps")} for r in runs]}
    stem = os.path.join(RESULTS, f"compare{'-' + args.tag if args.tag else ''}-spt{spt}")
    with open(stem + ".json", "w", encoding="utf-8") as f:
        json.dump(out, f, indent=1)
    with open(stem + ".md", "w", encoding="utf-8") as f:
        f.write(md)
    if runs:
        draw(tab, list(args.arms), stem + ".png")
    print(f"written to {stem}.json, .md, .png")


if __name__ == "__main__":
    main()
