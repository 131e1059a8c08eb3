"""The paper's Table 1 and Fig. 1 analogues: four locomotion arms x seeds, TLR per terrain and terrain level.

Arms (curricula/locomotion-<arm>-quick.yaml, same total steps): parallel, pretrain, progressive (ours),
dpnet-parallel. For each arm and seed: ``dpnet run`` (skipped when the results file
``OUT/<arm>-s<seed>.json`` exists; a run an earlier invocation left unfinished in ``OUT/runs/<arm>-s<seed>``,
e.g. when a session ended, is resumed from its last checkpoint), then ``dpnet eval-tlr RUN --terrain all
--json``; the results file keeps the TLRs and the run's ``curriculum/terrain_level/<task>`` curve. Then
``OUT/table1.md`` (seven TLRs and Avg.TLR per arm, mean ± std over seeds, beside the paper's rows) and
``OUT/fig1.png`` (mean terrain level over the tasks vs steps per arm, seeds shaded), over every record in
``OUT``, those of earlier invocations included; both are drawn by ``dpnet report``'s locomotion code
(``deploy/report_locomotion.py``), so they read as that report's Table 1 and terrain_level.png.

Arms with a DPNet policy (progressive, dpnet-parallel) are also analysed per terrain task: ``dpnet analyze
RUN --task T`` (action spectrum, Fig. 5, and EDD, Fig. 4) on each of the seven terrains, written into the
run directory where ``dpnet report`` finds them. Each record keeps the wall time of training, of
``eval-tlr`` and of the analysis, and per curriculum stage its SPS, policy lag, median lr and terrain
levels (``benchmarks/locomotion_stages.py``).

``--stumble W`` adds Extreme Parkour's ``feet_stumble`` term at weight W to every task's reward (walking tasks:
legged_gym's walking weights plus it; the parkour tasks: the arm's listed weights plus it); give such runs an
``--out`` of their own.

``--scale`` multiplies every step budget (stages, rotation, evaluation) for a quick try of the driver, e.g.
``python benchmarks/locomotion_compare.py --scale 0.005 --seeds 1 2 --agents 30 --episode-steps 100
--eval-episodes 1 --eval-max-steps 100 --out /tmp/lc``.
"""
from __future__ import annotations

import argparse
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

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from actors.envs.quadruped.rewards import PARKOUR_REWARD_WEIGHTS, WALK_REWARD_WEIGHTS  # noqa: E402
from benchmarks.common import read_metrics  # noqa: E402
from benchmarks.locomotion_stages import stage_summary  # noqa: E402

ARMS = ("parallel", "pretrain", "progressive", "dpnet-parallel")
TERRAINS = ("flat", "slope", "stairs", "gap", "climb", "hurdle", "tilted_ramp")
# the task label of each terrain in the arms' configs (their stage-2 names), for ``dpnet analyze``
ANALYZE_TASKS = ("Flat", "Slope", "Stairs", "Gap", "Climb", "Hurdle", "TiltedRamp")
DPNET_ARMS = ("progressive", "dpnet-parallel")


def scaled_config(arm: str, seed: int, scale: float, episode_steps: int | None = None,
                  eval_episodes: int | None = None, stumble: float | None = None) -> dict[str, Any]:
    """The arm's config with ``seed``, every step budget times ``scale``, ``feet_stumble`` at ``stumble`` on
    every task (None: the arm's rewards) and, for tiny tries, shorter episodes (``env.max_episode_steps``)
    and evaluation rounds."""
    with open(os.path.join(ROOT, "curricula", f"locomotion-{arm}-quick.yaml"), encoding="utf-8") as f:
        cfg = yaml.safe_load(f)
    cfg["seed"], cfg["name"] = seed, f"lc-{arm}-s{seed}"
    if stumble is not None:
        for task in cfg["tasks"]:
            kwargs = task.setdefault("env_kwargs", {})
            default = PARKOUR_REWARD_WEIGHTS if task.get("type") == "parkour" else WALK_REWARD_WEIGHTS
            kwargs["reward_weights"] = {**(kwargs.get("reward_weights") or default), "feet_stumble": float(stumble)}
    cur = cfg["curriculum"]
    # a rotation shorter than one learner batch (batch_size trajectories x unroll_length) broke a scaled run
    # ("shape '[25, 256]' is invalid for input of size 1536" at 491 steps): keep at least one batch
    batch_steps = int(cfg["learner"]["batch_size"]) * int(cfg["actors"]["unroll_length"])
    for st in cur["stages"]:
        st["steps"] = max(1, int(st["steps"] * scale))
        if st.get("rotate_every_steps"):
            st["rotate_every_steps"] = max(batch_steps, int(st["rotate_every_steps"] * scale))
    if "evaluation" in cur:
        cur["evaluation"]["every_steps"] = max(1, int(cur["evaluation"]["every_steps"] * scale))
        if eval_episodes:
            cur["evaluation"]["episodes"] = eval_episodes
    if episode_steps:
        cfg["env"]["max_episode_steps"] = episode_steps
    return cfg


def terrain_curve(run_dir: str) -> dict[str, list]:
    """``{"steps": [...], "level": [...]}``: the mean over tasks of ``curriculum/terrain_level/<task>``."""
    steps, levels = [], []
    path = os.path.join(run_dir, "metrics.jsonl")
    if not os.path.exists(path):
        return {"steps": [], "level": []}
    with open(path, encoding="utf-8") as f:
        for line in f:
            rec = json.loads(line)
            vals = [v for k, v in rec.items() if k.startswith("curriculum/terrain_level/")]
            if vals:
                steps.append(int(rec["step"]))
                levels.append(float(np.mean(vals)))
    return {"steps": steps, "level": levels}


def run_arm(arm: str, seed: int, args: argparse.Namespace) -> dict[str, Any]:
    """Train (unless done) and evaluate one arm and seed; returns its results record."""
    out = os.path.join(args.out, f"{arm}-s{seed}.json")
    if os.path.exists(out):
        with open(out, encoding="utf-8") as f:
            return json.load(f)
    run_dir = os.path.join(args.out, "runs", f"{arm}-s{seed}")
    cfg_path = os.path.join(args.out, "configs", f"{arm}-s{seed}.yaml")
    os.makedirs(os.path.dirname(cfg_path), exist_ok=True)
    with open(cfg_path, "w", encoding="utf-8") as f:
        yaml.safe_dump(scaled_config(arm, seed, args.scale, args.episode_steps, args.eval_episodes, args.stumble),
                       f, sort_keys=False)
    dpnet = [sys.executable, "-m", "deploy.cli"]
    t0 = time.monotonic()
    how = train(cfg_path, run_dir)
    t1 = time.monotonic()
    tlr_json = os.path.join(args.out, "tlr", f"{arm}-s{seed}.json")
    os.makedirs(os.path.dirname(tlr_json), exist_ok=True)
    extra = ["--max-steps", str(args.eval_max_steps)] if args.eval_max_steps else []
    subprocess.run([*dpnet, "eval-tlr", run_dir, "--terrain", "all", "--agents", str(args.agents),
                    "--json", tlr_json, *extra], check=True, cwd=ROOT)
    t2 = time.monotonic()
    if arm in DPNET_ARMS and not args.no_analyze:
        analyze(run_dir, args)
    t3 = time.monotonic()
    with open(tlr_json, encoding="utf-8") as f:
        tlr = json.load(f)
    rec = {"arm": arm, "seed": seed, "scale": args.scale, "stumble": args.stumble, "run_dir": run_dir,
           "tlr": {t: tlr["terrains"][t]["tlr"] for t in TERRAINS}, "avg_tlr": tlr["avg_tlr"],
           "curve": terrain_curve(run_dir),
           "stages": stage_summary(read_metrics(run_dir)),  # per stage: SPS, policy lag, lr median, levels
           "training": how,  # fresh, resumed (the wall time is this invocation's part) or found finished
           "wall_s": {"train": round(t1 - t0, 1), "eval_tlr": round(t2 - t1, 1), "analyze": round(t3 - t2, 1)}}
    with open(out, "w", encoding="utf-8") as f:
        json.dump(rec, f, indent=1)
    return rec


def run_state(run_dir: str) -> str:
    """``finished`` (summary.json says so), ``checkpointed`` (a run stopped or killed after a checkpoint),
    ``stale`` (a directory without a checkpoint) or ``absent``."""
    try:
        with open(os.path.join(run_dir, "summary.json"), encoding="utf-8") as f:
            if json.load(f).get("state") == "finished":
                return "finished"
    except (OSError, ValueError, AttributeError):
        pass
    if os.path.isfile(os.path.join(run_dir, "checkpoints", "latest.pt")):
        return "checkpointed"
    return "stale" if os.path.exists(run_dir) else "absent"


def train(cfg_path: str, run_dir: str) -> str:
    """Bring the run in ``run_dir`` to its end: resume one an earlier invocation left unfinished (a session
    that ended mid-run), start it afresh otherwise; returns how (``fresh``, ``resumed``, ``finished``)."""
    dpnet = [sys.executable, "-m", "deploy.cli", "run"]
    state = run_state(run_dir)
    if state == "finished":
        return "finished"
    if state == "checkpointed":
        print(f"resuming the unfinished run in {run_dir}", flush=True)
        subprocess.run([*dpnet, "--resume", run_dir], check=True, cwd=ROOT)
        how = "resumed"
    else:
        if state == "stale":  # killed before its first checkpoint: nothing to continue from
            shutil.rmtree(run_dir)
        subprocess.run([*dpnet, cfg_path, "--run-dir", run_dir], check=True, cwd=ROOT)
        how = "fresh"
    if run_state(run_dir) != "finished":
        raise RuntimeError(f"{run_dir}: the run did not finish (see its summary.json and logs/); run the driver "
                           f"again to resume it")
    return how


def load_records(out: str) -> list[dict[str, Any]]:
    """Every finished arm-seed record in ``out`` (``<arm>-s<seed>.json``), so the table and the figure cover
    all the arms run so far, over however many invocations, not only this one's."""
    pattern = re.compile(rf"({'|'.join(map(re.escape, ARMS))})-s\d+\.json")
    records = []
    for name in sorted(os.listdir(out)):
        if pattern.fullmatch(name):
            with open(os.path.join(out, name), encoding="utf-8") as f:
                records.append(json.load(f))
    return records


def analyze(run_dir: str, args: argparse.Namespace) -> None:
    """``dpnet analyze`` on each terrain task: spectrum (Fig. 5) and EDD (Fig. 4) into ``run_dir/analysis``."""
    for task in ANALYZE_TASKS:
        subprocess.run([sys.executable, "-m", "deploy.cli", "analyze", run_dir, "--task", task,
                        "--envs", str(args.analyze_envs), "--steps", str(args.analyze_steps), "--act", "greedy"],
                       check=True, cwd=ROOT)


def table(records: list[dict[str, Any]], out: str | None = None) -> str:
    """Table 1 analogue in ``dpnet report``'s layout (the paper's rows below ours): per arm, the seven TLRs
    and Avg.TLR, mean ± std over its seeds, from each record's ``tlr/<arm>-s<seed>.json`` in ``out`` (the
    record's own TLRs where that file is missing)."""
    from deploy.report_locomotion import table1_from_rows, table1_markdown, table1_row

    def tlr_json(rec: dict[str, Any]) -> dict[str, Any]:
        path = os.path.join(out or "", "tlr", f"{rec['arm']}-s{rec['seed']}.json")
        if out and os.path.isfile(path):
            with open(path, encoding="utf-8") as f:
                return json.load(f)
        return {"terrains": {t: {"tlr": v} for t, v in rec["tlr"].items()}, "avg_tlr": rec["avg_tlr"]}

    rows = []
    for arm in ARMS:
        mine = [r for r in records if r["arm"] == arm]
        if mine:
            rows.append(table1_row(arm, [f"{arm}-s{r['seed']}" for r in mine], [tlr_json(r) for r in mine]))
    return table1_markdown(table1_from_rows(rows)) + "\n"


def figure(records: list[dict[str, Any]], path: str) -> None:
    """Fig. 1 analogue (``dpnet report``'s terrain_level.png): mean terrain level vs steps per arm, seeds'
    min-max shaded."""
    from deploy.report_locomotion import mean_level_figure

    curves = {arm: [(np.asarray(r["curve"]["steps"], float), np.asarray(r["curve"]["level"], float))
                    for r in records if r["arm"] == arm and r["curve"]["steps"]] for arm in ARMS}
    mean_level_figure({arm: c for arm, c in curves.items() if c}, path)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--arms", nargs="+", default=list(ARMS), choices=ARMS)
    p.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    p.add_argument("--scale", type=float, default=1.0, help="multiply every step budget (tiny tries)")
    p.add_argument("--agents", type=int, default=250, help="eval-tlr agents per terrain")
    p.add_argument("--episode-steps", type=int, default=None, help="env.max_episode_steps (tiny tries)")
    p.add_argument("--eval-episodes", type=int, default=None, help="episodes per evaluation round (tiny tries)")
    p.add_argument("--eval-max-steps", type=int, default=None, help="eval-tlr --max-steps (tiny tries)")
    p.add_argument("--analyze-envs", type=int, default=64, help="dpnet analyze --envs (DPNet arms)")
    p.add_argument("--analyze-steps", type=int, default=200, help="dpnet analyze --steps (DPNet arms)")
    p.add_argument("--no-analyze", action="store_true", help="skip dpnet analyze on the DPNet arms")
    p.add_argument("--stumble", type=float, default=None,
                   help="feet_stumble weight added to every task's reward (Extreme Parkour's -1; default: off)")
    p.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "results", "locomotion_compare"))
    args = p.parse_args()
    os.makedirs(args.out, exist_ok=True)
    for arm in args.arms:
        for seed in args.seeds:
            run_arm(arm, seed, args)
    records = load_records(args.out)
    md = table(records, args.out)
    with open(os.path.join(args.out, "table1.md"), "w", encoding="utf-8") as f:
        f.write(md)
    figure(records, os.path.join(args.out, "fig1.png"))
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
