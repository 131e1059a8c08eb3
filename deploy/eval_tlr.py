"""`dpnet eval-tlr CHECKPOINT --terrain NAME`: terrain level reached (Extreme Parkour's metric, paper Sec. 4).

Builds the 3x10 evaluation grid of the terrain (difficulty 1..10 by column), places the agents on it,
rolls the checkpoint's policy out batched (deterministic: the Gaussian mean) and reports the highest
level at which 90% of agents crossed more than 75% of the terrain, per terrain and averaged (Avg.TLR).
Terrains run in ``--workers`` processes (default two); each level stops once its outcome is decided
(``--full`` rolls everything out: same TLR, exact success rates).

The result (TLR, success rate per level, decided steps per terrain, Avg.TLR) is saved as ``RUN_DIR/tlr.json``
when the checkpoint is a run directory or a checkpoint file in ``RUN_DIR/checkpoints/`` (``--no-save``: not
saved; :func:`default_save_path`), where ``dpnet report`` reads it for its Table 1; ``--json FILE`` writes
the same content to ``FILE`` as well.
"""
from __future__ import annotations

import argparse
import json
from typing import Any, Optional, Sequence

import numpy as np

TERRAINS = ("flat", "slope", "stairs", "gap", "climb", "hurdle", "tilted_ramp")


_TERRAIN_KEYS = ("difficulty", "gaps", "tiles", "tile_options", "commands", "terrain_curriculum", "curriculum_levels",
                 "max_init_level", "curriculum_top", "command_curriculum")


def training_config(checkpoint: str, obs_size: int) -> tuple[Any, str]:
    """The robot, reward and observation settings the checkpoint's policy was trained with.

    Read from the run's ``config.yaml`` next to the checkpoint (the first quadruped task's env kwargs, over
    ``env.env_kwargs``; the terrain and command keys are the evaluation's own); without one, the defaults,
    with the privileged block if the policy's observation has it. Returns the config and where it came from.
    """
    import os

    from actors.envs.quadruped import QuadrupedConfig
    from actors.envs.quadruped.env import ENV_IDS
    from actors.envs.quadruped.observations import obs_size as quadruped_obs_size
    from curricula.loader import load_config
    from learner.run.checkpoints import run_dir_of

    path = checkpoint if os.path.isdir(checkpoint) else run_dir_of(checkpoint)
    cfg_file = os.path.join(path, "config.yaml") if path else None
    if cfg_file and os.path.exists(cfg_file):
        run = load_config(cfg_file)
        for t in run.tasks:
            if t.id in ENV_IDS:
                kwargs = {k: v for k, v in {**run.env.env_kwargs, **t.env_kwargs}.items() if k not in _TERRAIN_KEYS}
                cfg, source = QuadrupedConfig.from_kwargs(kwargs), f"{cfg_file} (task {t.label})"
                break
        else:
            raise ValueError(f"{cfg_file}: the run has no quadruped task")
    else:
        cfg, source = QuadrupedConfig(privileged_obs=obs_size == quadruped_obs_size(True)), "defaults"
    if quadruped_obs_size(cfg.privileged_obs) != obs_size:
        raise ValueError(f"{checkpoint}: the policy reads {obs_size} observation values, the quadruped "
                         f"observation has {quadruped_obs_size(cfg.privileged_obs)} ({source})")
    return cfg, source


# most expensive first, so two workers finish together (parkour worlds hold the most geoms)
_COST_ORDER = ("gap", "hurdle", "climb", "stairs", "tilted_ramp", "slope", "flat")
_WORKER: dict[str, Any] = {}


def load_model(checkpoint: str) -> tuple[Any, Any, str]:
    """The quadruped network of ``checkpoint`` (a file or a run directory; a memoryless Gaussian policy, in
    eval mode), the robot config it was trained with and where that config came from."""
    from learner.run.checkpoints import policy_from_checkpoint

    model, state = policy_from_checkpoint(checkpoint)
    if model.head != "gaussian":
        raise ValueError(f"{checkpoint}: eval-tlr needs a continuous-control (quadruped) policy")
    if model.recurrent:  # the TLR rollout calls a policy of the observation alone, with no episode ends
        raise ValueError(f"{checkpoint}: eval-tlr does not support a recurrent policy (model.core) yet")
    config, source = training_config(checkpoint, int(np.prod(state["spaces"]["obs"]["shape"])))
    return model, config, source


def load_policy(checkpoint: str) -> tuple[Any, Any, str]:
    """The deterministic policy (obs [n, OBS] -> mean action [n, 12]), the robot config it was trained with
    and where that config came from, for ``checkpoint`` (a file or a run directory)."""
    import torch

    model, config, source = load_model(checkpoint)

    @torch.inference_mode()
    def policy(obs: np.ndarray) -> np.ndarray:
        return model(torch.as_tensor(obs, dtype=torch.float32)).policy.numpy()

    return policy, config, source


def _init_worker(checkpoint: str, threads: int) -> None:
    """A worker process: one torch thread (the pool's processes are the parallelism), the policy loaded once."""
    import torch

    torch.set_num_threads(threads)
    _WORKER["loaded"] = load_policy(checkpoint)


def _one_terrain(terrain: str, agents: int, seed: int, max_steps: Optional[int], early_exit: bool,
                 loaded: Optional[tuple] = None, speed: float = 1.0,
                 parkour_speed: Optional[float] = None) -> tuple[str, dict[str, Any]]:
    """Evaluate one terrain (in a worker: with the worker's policy)."""
    import time

    from actors.envs.quadruped.tlr import evaluate_tlr

    policy, config, _ = loaded or _WORKER["loaded"]
    t0 = time.perf_counter()
    res = evaluate_tlr(policy, terrain, num_agents=agents, seed=seed, config=config, max_steps=max_steps,
                       early_exit=early_exit, walking_command=(float(speed), 0.0, 0.0),
                       parkour_speed=parkour_speed)
    return terrain, {"tlr": res.tlr, "success_rate": {str(k): v for k, v in res.success_rate.items()},
                     "steps": {str(k): v for k, v in res.decided_step.items()}, "robot_steps": res.robot_steps,
                     "wall_s": round(time.perf_counter() - t0, 2)}


def evaluate(checkpoint: str, terrains: Sequence[str], agents: int = 250, seed: int = 0,
             max_steps: Optional[int] = None, workers: int = 1, threads: int = 1,
             early_exit: bool = True, speed: float = 1.0, parkour_speed: Optional[float] = None) -> dict[str, Any]:
    """TLR per terrain and their mean for the policy in ``checkpoint``, on the robot it was trained with.

    ``workers`` > 1 evaluates terrains in that many processes (``threads`` torch threads each); the
    numbers do not depend on it. ``early_exit=False`` rolls every level out to the end (exact success
    rates; the TLR is the same, see ``actors.envs.quadruped.tlr``). ``speed``: the forward command (m/s)
    on the walking terrains; ``parkour_speed``: every robot's forward speed on the parkour terrains, which
    steer to their own waypoints (None: the top of the training range, 0.8 m/s by default)."""
    import os
    import time
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    t0 = time.perf_counter()
    loaded = load_policy(checkpoint)
    pk_speed = float(loaded[1].commands.parkour_speed[1] if parkour_speed is None else parkour_speed)
    out: dict[str, Any] = {"checkpoint": checkpoint, "agents": agents, "seed": seed, "env_config": loaded[2],
                           "early_exit": early_exit, "walking_speed": float(speed), "parkour_speed": pk_speed,
                           "workers": 1, "terrains": {}}
    order = sorted(terrains, key=lambda t: _COST_ORDER.index(t) if t in _COST_ORDER else -1)
    workers = max(1, min(int(workers), len(order)))
    if workers == 1:
        results = dict(_one_terrain(t, agents, seed, max_steps, early_exit, loaded, speed, pk_speed)
                       for t in order)
    else:
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, str(threads))
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=_init_worker,
                                 initargs=(checkpoint, threads)) as pool:
            futures = [pool.submit(_one_terrain, t, agents, seed, max_steps, early_exit, speed=speed,
                                   parkour_speed=pk_speed) for t in order]
            results = dict(f.result() for f in futures)
        out["workers"] = workers
    out["terrains"] = {t: results[t] for t in terrains}
    out["avg_tlr"] = float(np.mean([v["tlr"] for v in out["terrains"].values()]))
    out["wall_s"] = round(time.perf_counter() - t0, 2)
    return out


def default_save_path(checkpoint: str, no_save: bool = False) -> Optional[str]:
    """Where the result is saved by default: ``RUN_DIR/tlr.json`` for a run directory or a checkpoint file in
    ``RUN_DIR/checkpoints/`` (a run directory holds ``config.yaml``); None with ``no_save`` or outside a run."""
    import os

    from learner.run.checkpoints import run_dir_of

    if no_save:
        return None
    run_dir = checkpoint if os.path.isdir(checkpoint) else run_dir_of(checkpoint)
    return os.path.join(run_dir, "tlr.json") if run_dir else None


def main(args: argparse.Namespace) -> int:
    """CLI entry."""
    import os

    import torch

    torch.set_num_threads(args.threads)
    terrains = TERRAINS if args.terrain == "all" else [t.strip() for t in args.terrain.split(",")]
    unknown = [t for t in terrains if t not in TERRAINS]
    if unknown:
        raise ValueError(f"--terrain: unknown {unknown}; terrains are {', '.join(TERRAINS)} or all")
    if not 0.0 < args.speed <= 5.0:
        raise ValueError(f"--speed: a forward command in (0, 5] m/s, got {args.speed}")
    if args.parkour_speed is not None and not 0.0 < args.parkour_speed <= 5.0:
        raise ValueError(f"--parkour-speed: a forward speed in (0, 5] m/s, got {args.parkour_speed}")
    workers = args.workers if args.workers is not None else min(2, os.cpu_count() or 1)
    res = evaluate(args.checkpoint, terrains, args.agents, args.seed, args.max_steps, workers, args.threads,
                   early_exit=not args.full, speed=args.speed, parkour_speed=args.parkour_speed)
    print(f"robot and observation settings: {res['env_config']}; "
          f"walking terrains at {res['walking_speed']:g} m/s forward, parkour at {res['parkour_speed']:g} m/s")
    for t, v in res["terrains"].items():
        print(f"{t:<12} TLR {v['tlr']:4.1f}   ({v['wall_s']:.1f} s, {v['robot_steps']} robot-steps)")
    print(f"{'Avg.TLR':<12}     {res['avg_tlr']:4.2f}  ({len(terrains)} terrains, {args.agents} agents, "
          f"{res['wall_s']:.1f} s on {res['workers']} process(es))")
    saved = default_save_path(args.checkpoint, args.no_save)
    for path in dict.fromkeys(p for p in (saved, args.json) if p):
        with open(path, "w", encoding="utf-8") as f:
            json.dump(res, f, indent=1)
        print(f"wrote {path}")
    return 0


def add_parser(sub: Any) -> None:
    """Register ``eval-tlr``."""
    from deploy.subcommand import int_in

    p = sub.add_parser("eval-tlr", help="terrain level reached of a quadruped checkpoint")
    p.add_argument("checkpoint", help="checkpoint file (RUN/checkpoints/latest.pt) or run directory")
    p.add_argument("--terrain", default="all", help=f"one of {', '.join(TERRAINS)}, a comma list, or all")
    p.add_argument("--agents", type=int_in(1, 100_000), default=250)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-steps", type=int_in(1), default=None, help="policy steps per episode (default: the time limit)")
    p.add_argument("--speed", type=float, default=1.0,
                   help="forward command on the walking terrains, m/s (default 1.0, the paper's TLR setting; a "
                        "policy is only comparable at the speed it was evaluated at, which tlr.json records)")
    p.add_argument("--parkour-speed", type=float, default=None,
                   help="forward speed of every robot on the parkour terrains, m/s (default: the top of the "
                        "training range, 0.8; training draws U(0.3, 0.8), too slow at its low end to cross a "
                        "course in 20 s)")
    p.add_argument("--threads", type=int_in(1, 256), default=1, help="torch threads per process")
    p.add_argument("--workers", type=int_in(1, 256), default=None,
                   help="processes, one terrain at a time each (default: min(2, CPUs); results do not depend on it)")
    p.add_argument("--full", action="store_true",
                   help="roll every level out to the end instead of stopping once it is decided (same TLR, "
                        "exact success rates, slower)")
    p.add_argument("--json", default=None, help="also write the result (JSON) here")
    p.add_argument("--no-save", action="store_true",
                   help="do not save the result as RUN_DIR/tlr.json (saved by default when CHECKPOINT is a run "
                        "directory or lies in RUN_DIR/checkpoints/; dpnet report reads it for Table 1)")
    p.set_defaults(fn=main)
