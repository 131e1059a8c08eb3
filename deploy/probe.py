"""`dpnet probe CURRICULUM.yaml`: measure each task's direct-training reward (Section 3.3).

Every task that has no ``direct_reward`` in the file is trained alone (the curriculum's model,
optimiser and env settings, ``--steps`` environment steps, through `dpnet run` as a user would) and
its reward is the mean training return over the last 100 episodes. The rewards are written into a
copy of the curriculum, ``<name>.probed.yaml`` next to it (or ``--out``), where the
atomic-to-compositional ordering reads them; rewards already in the file are used as they are.
"""
from __future__ import annotations

import argparse
import copy
import json
import os
import subprocess
import sys
from typing import Any, Optional

import yaml


def _final_return(run_dir: str, label: str) -> Optional[float]:
    path = os.path.join(run_dir, "metrics.jsonl")
    if not os.path.exists(path):
        return None
    value = None
    with open(path, encoding="utf-8") as f:
        for line in f:
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            value = rec.get(f"train/{label}/return", value)
    return value


def probe(path: str, steps: int, out: Optional[str], runs_root: str, actors: Optional[int]) -> str:
    """Train the tasks without a direct reward one by one; write the completed curriculum; return its path."""
    from curricula.loader import check_tasks, load_config, parse_config
    from curricula.source import load_yaml, read_config_text

    text = read_config_text(path)
    doc = load_yaml(text, path)
    if not isinstance(doc, dict):
        parse_config(text, path)  # the schema's own error for a file that is not a mapping
        raise ValueError(f"{path}: <top level>: expected a curriculum mapping")
    # a reward-based order needs every direct reward, which is what we are here to measure: validate
    # the rest of the file with the order set aside
    check = copy.deepcopy(doc)
    if isinstance(check.get("curriculum"), dict):
        check["curriculum"].pop("order", None)
    cfg = parse_config(yaml.safe_dump(check), path)
    check_tasks(cfg, path)
    probed = copy.deepcopy(doc)
    for i, task in enumerate(cfg.tasks):
        if task.direct_reward is not None:
            print(f"{task.label}: direct reward {task.direct_reward:+.3f} (given)", flush=True)
            continue
        single = copy.deepcopy(doc)
        single["name"] = f"probe-{task.label}"
        single["tasks"] = [doc["tasks"][i]]
        single["curriculum"] = {"order": "explicit", "steps_per_task": int(steps), "cycles": 1}
        run_dir = os.path.join(runs_root, f"probe-{task.label}")
        os.makedirs(run_dir, exist_ok=True)
        cfg_path = os.path.join(run_dir, "probe-config.yaml")
        with open(cfg_path, "w", encoding="utf-8") as f:
            yaml.safe_dump(single, f, sort_keys=False)
        argv = [sys.executable, "-m", "deploy.cli", "run", cfg_path, "--run-dir", run_dir]
        if actors is not None:
            argv += ["--actors", str(actors)]
        print(f"{task.label}: training alone for {steps:,} steps ({run_dir})", flush=True)
        proc = subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
        if proc.returncode != 0:
            raise RuntimeError(f"probe of {task.label} failed (exit {proc.returncode}); see {run_dir}/logs")
        value = _final_return(run_dir, task.label)
        if value is None:
            raise RuntimeError(f"probe of {task.label} finished no episode in {steps:,} steps; raise --steps")
        probed["tasks"][i]["direct_reward"] = round(float(value), 4)
        print(f"{task.label}: direct reward {value:+.3f}", flush=True)
    out = out or os.path.splitext(path)[0] + ".probed.yaml"
    with open(out, "w", encoding="utf-8") as f:
        f.write(f"# {os.path.basename(path)} with direct rewards measured by `dpnet probe` ({steps:,} steps per task)\n")
        yaml.safe_dump(probed, f, sort_keys=False)
    from curricula.ordering import order_tasks

    new = load_config(out)
    if all(t.direct_reward is not None for t in new.tasks):
        order = order_tasks("atomic-to-compositional", [(t.label, t.type, t.direct_reward) for t in new.tasks])
        print("atomic-to-compositional order: " + ", ".join(order))
    print(f"written {out}")
    return out


def main(args: argparse.Namespace) -> int:
    """CLI entry."""
    probe(args.config, args.steps, args.out, args.runs_root, args.actors)
    return 0


def add_parser(sub: Any) -> None:
    """Register ``probe``."""
    from curricula.limits import MAX_COUNT
    from deploy.subcommand import int_in

    p = sub.add_parser("probe", help="measure the direct-training reward of each task of a curriculum")
    p.add_argument("config", help="curriculum YAML")
    p.add_argument("--steps", type=int_in(1), default=200_000, help="environment steps per task (default: %(default)s)")
    p.add_argument("--out", default=None, help="where to write the completed curriculum (default: NAME.probed.yaml)")
    p.add_argument("--runs-root", default="runs", help="where the probe runs go")
    p.add_argument("--actors", type=int_in(0, MAX_COUNT), default=None)
    p.set_defaults(fn=main)
