"""`dpnet eval-tlr CHECKPOINT --terrain NAME`: terrain level reached (Extreme Parkour's metric, paper Sec. 4).

Builds the 3x10 evaluation grid of the terrain (difficulty 1..10 by column), places the agents on it,
rolls the checkpoint's policy out batched (deterministic: the Gaussian mean) and reports the highest
level at which 90% of agents crossed more than 75% of the terrain, per terrain and averaged (Avg.TLR).
"""
from __future__ import annotations

import argparse
import json
from typing import Any, Optional, Sequence

import numpy as np

TERRAINS = ("flat", "slope", "stairs", "gap", "climb", "hurdle", "tilted_ramp")


def evaluate(checkpoint: str, terrains: Sequence[str], agents: int = 250, seed: int = 0,
             max_steps: Optional[int] = None) -> dict[str, Any]:
    """TLR per terrain and their mean for the policy in ``checkpoint``."""
    import torch

    from actors.envs.quadruped.tlr import evaluate_tlr
    from learner.checkpoints import policy_from_checkpoint

    model, _state = policy_from_checkpoint(checkpoint)
    if model.head != "gaussian":
        raise ValueError(f"{checkpoint}: eval-tlr needs a continuous-control (quadruped) policy")

    @torch.inference_mode()
    def policy(obs: np.ndarray) -> np.ndarray:
        return model(torch.as_tensor(obs, dtype=torch.float32)).policy.numpy()

    out: dict[str, Any] = {"checkpoint": checkpoint, "agents": agents, "seed": seed, "terrains": {}}
    for terrain in terrains:
        res = evaluate_tlr(policy, terrain, num_agents=agents, seed=seed, max_steps=max_steps)
        out["terrains"][terrain] = {"tlr": res.tlr, "success_rate": {str(k): v for k, v in res.success_rate.items()}}
    out["avg_tlr"] = float(np.mean([v["tlr"] for v in out["terrains"].values()]))
    return out


def main(args: argparse.Namespace) -> int:
    """CLI entry."""
    import torch

    torch.set_num_threads(args.threads)
    terrains = TERRAINS if args.terrain == "all" else [t.strip() for t in args.terrain.split(",")]
    unknown = [t for t in terrains if t not in TERRAINS]
    if unknown:
        raise ValueError(f"--terrain: unknown {unknown}; terrains are {', '.join(TERRAINS)} or all")
    res = evaluate(args.checkpoint, terrains, args.agents, args.seed, args.max_steps)
    for t, v in res["terrains"].items():
        print(f"{t:<12} TLR {v['tlr']:4.1f}")
    print(f"{'Avg.TLR':<12}     {res['avg_tlr']:4.2f}  ({len(terrains)} terrains, {args.agents} agents)")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(res, f, indent=1)
    return 0


def add_parser(sub: Any) -> None:
    """Register ``eval-tlr``."""
    p = sub.add_parser("eval-tlr", help="terrain level reached of a quadruped checkpoint")
    p.add_argument("checkpoint", help="checkpoint file (RUN/checkpoints/latest.pt) or run directory")
    p.add_argument("--terrain", default="all", help=f"one of {', '.join(TERRAINS)}, a comma list, or all")
    p.add_argument("--agents", type=int, default=250)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-steps", type=int, default=None, help="policy steps per episode (default: the time limit)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", default=None, help="also write the result here")
    p.set_defaults(fn=main)
