"""Diagnostic: why a walking terrain's training level does not move while the TLR evaluation finds crossings.

The terrain curriculum promotes a walking robot when it reaches its tile's edge (furthest progress >= 1.0,
half the tile from the spawn point, without falling: legged_gym's ``distance > env_length / 2``); the TLR
counts a crossing at more than 0.75 of that distance, under a fixed forward command of 1 m/s and the
policy's mean action. Training differs from that evaluation in three ways at once: the commands are drawn
from the run's *current* ranges (widened by the command curriculum per terrain), the actions are sampled
from the Gaussian policy, and promotion asks for the whole distance. This probe rolls a checkpoint out for
one episode per robot on one terrain's training world (the curriculum's ``1 x levels`` tiles, every robot
at ``--level``) under each combination, and reports per condition:

- ``promoted``: the share that would move up (reached the tile edge without falling);
- ``crossed_75``: the share the TLR would count as crossing (furthest progress > 0.75);
- ``fell``, the mean furthest progress and the mean commanded planar speed.

The training ranges are rebuilt from the run's last metrics record: the command curriculum widens x and y
together and the yaw rate on its own, each by ``step`` at both ends from the config's starting ranges, so
the logged maxima (``curriculum/lin_vel_y_max/<task>``, ``curriculum/yaw_rate_max/<task>``) give the
number of widenings (:func:`training_ranges`). Prints one line per condition and writes ``--out`` (JSON),
e.g.

    python benchmarks/promotion_probe.py RUN_DIR --terrain stairs --task Stairs --agents 64
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from typing import Any, Callable, Mapping

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import machine, read_metrics  # noqa: E402


def training_ranges(start: Any, curriculum: Any, last: Mapping[str, Any], task: str) -> Any:
    """The command ranges (``CommandConfig``) a task trained with at the run's end.

    ``start`` is the config's starting ``CommandConfig``, ``curriculum`` its ``CommandCurriculum`` and ``last``
    a metrics record holding ``curriculum/lin_vel_y_max/<task>`` and ``curriculum/yaw_rate_max/<task>``. The
    number of linear widenings is read from y (x may sit at its limit), that of the yaw rate from its own
    maximum; each widening moves both ends by ``curriculum.step`` within ``curriculum.limits``. The logged
    maxima are averages over the metrics window, so the count is rounded to the nearest widening."""
    def widened(lo_hi: tuple[float, float], limit: tuple[float, float], times: int) -> tuple[float, float]:
        step = times * curriculum.step
        return (max(lo_hi[0] - step, limit[0]), min(lo_hi[1] + step, limit[1]))

    def count(key: str, hi: float) -> int:
        value = last.get(f"curriculum/{key}_max/{task}")
        if value is None:
            raise KeyError(f"the metrics have no curriculum/{key}_max/{task} (is {task!r} a walking task with "
                           f"a command curriculum?)")
        return max(int(round((float(value) - hi) / curriculum.step)), 0)

    lin, yaw = count("lin_vel_y", start.lin_vel_y[1]), count("yaw_rate", start.yaw_rate[1])
    lim = curriculum.limits
    return dataclasses.replace(start, lin_vel_x=widened(start.lin_vel_x, lim["lin_vel_x"], lin),
                               lin_vel_y=widened(start.lin_vel_y, lim["lin_vel_y"], lin),
                               yaw_rate=widened(start.yaw_rate, lim["yaw_rate"], yaw))


def run_settings(run_dir: str, task: str) -> tuple[Any, Any]:
    """(starting ``CommandConfig``, ``CommandCurriculum``) of ``task`` in the run's ``config.yaml``."""
    from actors.envs.quadruped import QuadrupedConfig
    from actors.envs.quadruped.curriculum import CommandCurriculum
    from curricula.loader import load_config

    run = load_config(os.path.join(run_dir, "config.yaml"))
    for t in run.tasks:
        if t.label == task:
            kwargs = {**run.env.env_kwargs, **t.env_kwargs}
            cur = CommandCurriculum.from_kwargs(kwargs.get("command_curriculum"))
            if cur is None:
                raise ValueError(f"{run_dir}: task {task!r} has no command curriculum")
            commands = {k: tuple(v) if isinstance(v, list) else v for k, v in (kwargs.get("commands") or {}).items()}
            return QuadrupedConfig.from_kwargs({"commands": commands}).commands, cur
    raise ValueError(f"{run_dir}: no task labelled {task!r} (tasks: {[t.label for t in run.tasks]})")


def episode(policy: Callable[[np.ndarray], np.ndarray], config: Any, terrain: str, level_index: int,
            agents: int, seed: int, fixed: tuple[float, float, float] | None, levels: int) -> dict[str, float]:
    """One episode per robot on the terrain's ``1 x levels`` training world, every robot at ``level_index``;
    ``policy`` maps observations [n, OBS] to actions [n, 12]."""
    from actors.envs.quadruped.batch import QuadrupedBatch

    batch = QuadrupedBatch(terrain, agents, seed=seed, config=config, autoreset=False, terrain_curriculum=True,
                           tiles=(1, levels), curriculum_levels=levels, max_init_level=0)
    batch.set_tiles(np.full(agents, level_index))
    if fixed is not None:
        batch.set_fixed_command(fixed)
    obs = batch.reset()
    speed = np.linalg.norm(batch.commands[:, :2], axis=-1)
    done, promoted, fell = (np.zeros(agents, dtype=bool) for _ in range(3))
    furthest = np.zeros(agents)
    for _ in range(batch.max_episode_steps):
        obs, _, term, trunc, info = batch.step(policy(obs))
        live = ~done
        furthest[live] = info["max_progress"][live]
        ended = (term | trunc) & live
        promoted |= ended & info["success"]
        fell |= ended & info["fell"]
        done |= ended
        if done.all():
            break
    batch.close()
    return {"promoted": float(promoted.mean()), "crossed_75": float(np.mean(furthest > 0.75)),
            "fell": float(fell.mean()), "progress_mean": float(furthest.mean()),
            "command_speed_mean": float(speed.mean())}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir", help="a quadruped run directory (config.yaml, metrics.jsonl, checkpoints/)")
    p.add_argument("--terrain", default="stairs", help="flat, slope or stairs")
    p.add_argument("--task", default=None, help="the run's task label for the terrain (default: Terrain)")
    p.add_argument("--level", type=int, default=0, help="curriculum level index (0 = difficulty 1)")
    p.add_argument("--levels", type=int, default=10)
    p.add_argument("--agents", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", default=None, help="JSON file (default: RUN_DIR/promotion_probe-<terrain>.json)")
    args = p.parse_args()
    import torch

    from deploy.eval_tlr import load_model

    torch.set_num_threads(args.threads)
    task = args.task or args.terrain.capitalize()
    metrics = [r for r in read_metrics(args.run_dir) if f"curriculum/yaw_rate_max/{task}" in r]
    if not metrics:
        raise SystemExit(f"{args.run_dir}: no metrics record with curriculum/yaw_rate_max/{task}")
    start, cur = run_settings(args.run_dir, task)
    ranges = training_ranges(start, cur, metrics[-1], task)
    model, config, _ = load_model(args.run_dir)  # one checkpoint load for the network and its robot config
    trained = dataclasses.replace(config, commands=ranges)
    no_yaw = dataclasses.replace(config, commands=dataclasses.replace(ranges, yaw_rate=(0.0, 0.0)))
    conditions = [  # name, config, sampled actions, fixed command
        ("TLR: forward 1 m/s, mean action", config, False, (1.0, 0.0, 0.0)),
        ("forward 1 m/s, sampled", config, True, (1.0, 0.0, 0.0)),
        ("forward 0.5 m/s, mean action", config, False, (0.5, 0.0, 0.0)),
        ("training ranges, mean action", trained, False, None),
        ("training ranges, sampled (= training)", trained, True, None),
        ("training ranges without yaw, sampled", no_yaw, True, None),
    ]
    print(f"{args.run_dir} task {task}: training ranges x {ranges.lin_vel_x} y {ranges.lin_vel_y} "
          f"yaw {ranges.yaw_rate}")
    @torch.inference_mode()
    def act(obs: np.ndarray, sample: bool) -> np.ndarray:
        out = model(torch.as_tensor(obs, dtype=torch.float32))
        mean = out.policy
        return (mean + out.log_std.exp() * torch.randn_like(mean) if sample else mean).numpy()

    rows = []
    for name, cfg, sample, fixed in conditions:
        t0 = time.perf_counter()
        torch.manual_seed(args.seed)
        r = episode(lambda obs: act(obs, sample), cfg, args.terrain, args.level, args.agents, args.seed, fixed,
                    args.levels)
        rows.append({"condition": name, **r})
        print(f"{name:<40} promoted {r['promoted']:5.1%}  crossed>75% {r['crossed_75']:5.1%}  fell "
              f"{r['fell']:5.1%}  progress {r['progress_mean']:.2f}  command speed {r['command_speed_mean']:.2f} "
              f"m/s  ({time.perf_counter() - t0:.0f} s)", flush=True)
    out = args.out or os.path.join(args.run_dir, f"promotion_probe-{args.terrain}.json")
    record = {"run_dir": args.run_dir, "terrain": args.terrain, "task": task, "level_index": args.level,
              "agents": args.agents, "seed": args.seed, "training_ranges": dataclasses.asdict(ranges),
              "machine": machine(), "date": time.strftime("%Y-%m-%d"), "conditions": rows}
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with open(out, "w", encoding="utf-8") as f:
        json.dump(record, f, indent=1)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
