"""Screen Extreme Parkour's ``feet_stumble`` term on the walking stage (issue 14): does a penalty on riser
strikes make the walker climb stairs?

For each seed, the pretrain arm's walking stage alone (``curricula/locomotion-pretrain-quick.yaml``: Flat,
Slope and Stairs rotating, rigid feet, its network and learner), ``--steps`` long, two ways:

- ``walk``: legged_gym's walking weights, the arms' setting (``feet_stumble`` off, as legged_gym has it);
- ``walk-stumble``: the same with ``feet_stumble`` at ``--weight`` (-1, Extreme Parkour's; a step where some
  foot's horizontal contact force exceeds 4x its vertical one, ``actors/envs/quadruped/rewards.py``).

Each finished run is measured with ``dpnet eval-tlr`` on flat, slope and stairs (250 robots), the exact
stairs crossing rate per level (``eval-tlr --terrain stairs --full``: the TLR needs 90% at a level),
``benchmarks/stairs_probe.py`` at level 1 (32 robots: crossed, fell, stood still going up and down, the
front feet's swing apex on flat ground) and the training metrics at the end (terrain level per terrain, the
stumble term per step on each terrain). Files under ``--out``: ``<name>.yaml`` (the run config),
``tlr-<name>.json``, ``tlr-stairs-full-<name>.json``, ``stairs_probe-<name>.{json,png}``, the record
``<name>.json`` and ``table.md``; ``<name>`` is ``<arm>-s<seed>``. A file that exists is not made again and a
run left unfinished is resumed, so the table fills in over several invocations.

    python benchmarks/stairs_stumble.py --seeds 1 2 --out benchmarks/results/stumble
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from typing import Any

import yaml

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from actors.envs.quadruped.rewards import WALK_REWARD_WEIGHTS  # noqa: E402
from benchmarks.common import bench_dir, read_metrics  # noqa: E402
from benchmarks.locomotion_compare import ROOT, train  # noqa: E402

PRETRAIN = os.path.join(ROOT, "curricula", "locomotion-pretrain-quick.yaml")
ARMS = ("walk", "walk-stumble")
WALKING = ("Flat", "Slope", "Stairs")


def walk_config(arm: str, seed: int, steps: int, weight: float) -> dict[str, Any]:
    """The pretrain arm's walking stage alone, ``steps`` long, with ``feet_stumble`` at ``weight`` on every
    walking task for ``walk-stumble`` (the walking defaults for ``walk``)."""
    with open(PRETRAIN, encoding="utf-8") as f:
        cfg = yaml.safe_load(f)
    cfg["name"], cfg["seed"] = f"{arm}-s{seed}", int(seed)
    cfg["tasks"] = [dict(t) for t in cfg["tasks"] if t["name"] in WALKING]
    if arm == "walk-stumble":
        for task in cfg["tasks"]:
            task["env_kwargs"] = {"reward_weights": {**WALK_REWARD_WEIGHTS, "feet_stumble": float(weight)}}
    stage = dict(cfg["curriculum"]["stages"][0])
    if stage.get("name") != "walk":
        raise ValueError(f"{PRETRAIN}: its first stage is {stage.get('name')!r}, not the walking stage")
    stage["steps"] = int(steps)
    cfg["curriculum"]["stages"] = [stage]
    return cfg


def _run(argv: list[str], out_file: str) -> None:
    """Run a measuring command unless its output file exists."""
    if not os.path.exists(out_file):
        subprocess.run([sys.executable, *argv], check=True, cwd=ROOT)


def measure(name: str, run_dir: str, out: str, agents: int) -> dict[str, Any]:
    """TLRs, exact stairs crossing, the stairs probe and the end-of-run training figures of ``run_dir``."""
    path = os.path.join(out, f"{name}.json")
    if os.path.exists(path):
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    tlr, full = os.path.join(out, f"tlr-{name}.json"), os.path.join(out, f"tlr-stairs-full-{name}.json")
    probe = os.path.join(out, f"stairs_probe-{name}")
    cli = ["-m", "deploy.cli", "eval-tlr", run_dir, "--agents", str(agents), "--no-save"]
    _run([*cli, "--terrain", "flat,slope,stairs", "--json", tlr], tlr)
    _run([*cli, "--terrain", "stairs", "--full", "--json", full], full)
    _run([os.path.join("benchmarks", "stairs_probe.py"), run_dir, "--agents", "32", "--out", probe], probe + ".json")
    with open(tlr, encoding="utf-8") as f:
        tlrs = json.load(f)["terrains"]
    with open(full, encoding="utf-8") as f:
        crossing = json.load(f)["terrains"]["stairs"]["success_rate"]
    with open(probe + ".json", encoding="utf-8") as f:
        rolled = {(r["terrain"], r["direction"]): r for r in json.load(f)["results"]}
    last = read_metrics(run_dir)[-1]
    rec = {
        "name": name, "step": last.get("step"), "tlr": {t: v["tlr"] for t, v in tlrs.items()},
        "stairs_crossed": {"1": crossing.get("1.0"), "2": crossing.get("2.0")},
        "probe": {f"{t}-{d}" if d else t: {k: r[k] for k in ("crossed", "fell", "still_share_median",
                                                              "steps_climbed_max")}
                  for (t, d), r in rolled.items()},
        "flat_front_apex_cm": rolled[("flat", None)]["front_swing_apex_cm"].get("median"),
        "terrain_level": {t: last.get(f"curriculum/terrain_level/{t}") for t in WALKING},
        "stumble_per_step": {t: last.get(f"train/{t}/reward/feet_stumble") for t in WALKING},
    }
    with open(path, "w", encoding="utf-8") as f:
        json.dump(rec, f, indent=1)
    return rec


def table(records: list[dict[str, Any]]) -> str:
    """The screen's markdown table, one row per run."""
    def pct(x: Any) -> str:
        return "-" if x is None else f"{100 * x:.0f}%"

    lines = ["| run | TLR flat / slope / stairs | stairs crossed, level 1 / 2 (250 robots, exact) | probe up: crossed, "
             "fell, still | probe down: crossed, fell | flat front apex median | training level Flat / Slope / "
             "Stairs |", "|---|---|---|---|---|---|---|"]
    for r in records:
        up, down = r["probe"]["stairs-up"], r["probe"]["stairs-down"]
        lv = " / ".join("-" if r["terrain_level"][t] is None else f"{r['terrain_level'][t]:.2f}" for t in WALKING)
        tlr = " / ".join(f"{r['tlr'][t]:g}" for t in ("flat", "slope", "stairs"))
        lines.append(
            f"| {r['name']} | {tlr} | "
            f"{pct(r['stairs_crossed']['1'])} / {pct(r['stairs_crossed']['2'])} | {pct(up['crossed'])}, "
            f"{pct(up['fell'])}, {pct(up['still_share_median'])} | {pct(down['crossed'])}, {pct(down['fell'])} | "
            f"{r['flat_front_apex_cm']:.1f} cm | {lv} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[1])
    p.add_argument("--arms", nargs="+", choices=ARMS, default=list(ARMS))
    p.add_argument("--steps", type=int, default=2_250_000, help="walking-stage steps (the arms' stage 1)")
    p.add_argument("--weight", type=float, default=-1.0, help="feet_stumble weight of the walk-stumble arm")
    p.add_argument("--agents", type=int, default=250, help="robots per TLR evaluation")
    p.add_argument("--runs", default=None, help="run directories (default: $DPNET_BENCH_DIR/stairs_stumble)")
    p.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "results", "stumble"))
    args = p.parse_args()
    runs = args.runs or os.path.join(bench_dir(), "stairs_stumble")
    os.makedirs(args.out, exist_ok=True)
    records = []
    for seed in args.seeds:
        for arm in args.arms:
            name = f"{arm}-s{seed}"
            cfg_path = os.path.join(args.out, f"{name}.yaml")
            if not os.path.exists(cfg_path):
                with open(cfg_path, "w", encoding="utf-8") as f:
                    f.write(f"# benchmarks/stairs_stumble.py: {arm}, seed {seed} (see its docstring)\n")
                    yaml.safe_dump(walk_config(arm, seed, args.steps, args.weight), f, sort_keys=False, width=110)
            run_dir = os.path.join(runs, name)
            print(f"{name}: {train(cfg_path, run_dir)}", flush=True)
            records.append(measure(name, run_dir, args.out, args.agents))
    text = table(records)
    with open(os.path.join(args.out, "table.md"), "w", encoding="utf-8") as f:
        f.write(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
