"""Diagnostic: why a walking policy stops at the stairs. Foot clearance, edge contacts and where robots stall.

Rolls a quadruped checkpoint's deterministic policy out on one stairs tile per direction (``up``: a pit, the
robot climbs from the centre platform; ``down``: a hill, it descends) and on flat ground for reference, with
the TLR evaluation's fixed forward command (1 m/s, random headings, the run's own robot config). Per robot and
step it records, from the physics state:

- each foot's clearance: the bottom of the foot sphere above the terrain under its centre;
- the swing apex of every air phase of a front foot (the highest clearance between lift-off and touchdown);
- *edge contacts*: steps where a foot is in contact while its bottom is more than ``--edge-tol`` (1 cm) above
  the terrain under its centre, i.e. the foot rests on or against a step edge or riser beside it, not on the
  ground below it (on flat ground this never happens);
- each foot's air share: the fraction of steps its contact sensor finds no contact (what the feet_air_time
  reward reads);
- where the robot ends: the tile fraction crossed (the TLR's progress), the number of steps it climbed or
  descended (height of the ground under its base against the platform, over the step height), whether it
  fell and why (trunk or head contact, roll/pitch past the limit, base too low), and the share of steps it stood still (planar speed < 0.2 m/s) while told to walk at 1 m/s.

Prints one line per terrain and direction, writes ``OUT.json`` and draws ``OUT.png`` (front-left foot bottom
and terrain profile along the path for a few robots per direction), e.g.

    python benchmarks/stairs_probe.py RUN_DIR --level 1 --agents 32 --out benchmarks/results/stairs_probe
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import machine  # noqa: E402

FRONT = (0, 1)  # FL, FR in robot.LEGS order
STILL_SPEED = 0.2  # m/s: below this a robot told 1 m/s counts as standing still


def swing_apexes(clearance: np.ndarray, contact: np.ndarray) -> list[float]:
    """Apex clearance of every completed air phase in one foot's trace (``clearance``, ``contact`` [T]).

    An air phase is a run of steps without contact that starts after a contact step and ends at a touchdown;
    a phase cut off by the end of the trace, or one before the first contact, is not counted."""
    apexes: list[float] = []
    seen_contact, peak = False, None
    for c, h in zip(contact, clearance):
        if c:
            if peak is not None and seen_contact:
                apexes.append(float(peak))
            seen_contact, peak = True, None
        elif seen_contact:
            peak = h if peak is None else max(peak, h)
    return apexes


def rollout(policy: Any, config: Any, terrain: str, direction: str | None, level: float, agents: int,
            seed: int, steps: int, edge_tol: float) -> dict[str, Any]:
    """Roll ``agents`` robots out on one tile; returns the per-direction summary and a few traces."""
    import mujoco

    from actors.envs.quadruped.batch import QuadrupedBatch
    from actors.envs.quadruped.frames import roll_pitch_yaw
    from actors.envs.quadruped.robot import LEGS
    from actors.envs.quadruped.terrain_map import build_terrain_map
    from actors.envs.quadruped.terrain_walking import step_height

    options = {"direction": direction} if direction else None
    tmap = build_terrain_map(terrain, level, seed, rows=1, cols=1, tile_options=options)
    batch = QuadrupedBatch(terrain, agents, seed=seed, terrain_map=tmap, config=config, autoreset=False)
    batch.set_fixed_command((1.0, 0.0, 0.0))
    obs = batch.reset()
    model, idx = batch.scene.model, batch.scene.index
    scratch = mujoco.MjData(model)
    feet = idx.foot_geoms
    radius = model.geom_size[feet, 0]
    foot_sensor = np.array([idx.contact_sensor[f"foot_{leg}"] for leg in LEGS])
    spawn = batch.physics.qpos[:, :2].copy()
    leg_sensor = np.array([idx.contact_sensor[f"{leg}_{part}"] for leg in LEGS for part in ("thigh", "calf")])
    platform = float(tmap.grid.sample(spawn, "nearest").mean())
    rise = step_height(level) if terrain == "stairs" else 0.0
    clear = np.zeros((steps, agents, 4))
    contact = np.zeros((steps, agents, 4), dtype=bool)
    base_xy = np.zeros((steps, agents, 2))
    foot_xy = np.zeros((steps, agents, 2))  # front-left foot, for the figure
    alive = np.ones(agents, dtype=bool)
    lifetime = np.full(agents, steps)
    fell = np.zeros(agents, dtype=bool)
    progress = np.zeros(agents)
    collisions = np.zeros(agents)
    causes = {"trunk_contact": 0, "tilt": 0, "low_base": 0}
    tilt_limit = batch.cfg.tilt_limit(False)
    for t in range(steps):
        obs, _, terminated, truncated, info = batch.step(np.asarray(policy(obs)))
        qpos = batch.physics.qpos
        pos = np.empty((agents, 4, 3))
        for i in range(agents):
            scratch.qpos[:] = qpos[i]
            mujoco.mj_kinematics(model, scratch)
            pos[i] = scratch.geom_xpos[feet]
        clear[t] = pos[..., 2] - radius - tmap.grid.sample(pos[..., :2], "nearest")
        foot_xy[t] = pos[:, 0, :2]
        contact[t] = batch.physics.sensordata[:, foot_sensor] > 0
        base_xy[t] = qpos[:, :2]
        collisions += alive & np.any(batch.physics.sensordata[:, leg_sensor] > 0, axis=-1)
        progress = np.where(alive, info["max_progress"], progress)
        ended = alive & (terminated | truncated)
        fell |= ended & info["fell"]
        for i in np.flatnonzero(ended & info["fell"]):  # why it counts as fallen (more than one may hold)
            roll, pitch, _ = roll_pitch_yaw(qpos[i:i + 1, 3:7])
            causes["trunk_contact"] += int(batch.physics.sensordata[i, idx.contact_sensor["trunk"]] > 0)
            causes["tilt"] += int(max(abs(roll[0]), abs(pitch[0])) > tilt_limit)
            ground = float(tmap.grid.sample(qpos[i:i + 1, :2], "nearest")[0])
            causes["low_base"] += int(qpos[i, 2] - ground < batch.cfg.min_base_height)
        lifetime[ended] = t + 1
        alive &= ~ended
        if not alive.any():
            break
    batch.close()
    apex, edge, still, climbed = [], 0, [], []
    steps_alive, air = 0, np.zeros(4)
    for i in range(agents):
        n = int(lifetime[i])
        steps_alive += n
        air += np.sum(~contact[:n, i], axis=0)
        for leg in FRONT:
            apex += swing_apexes(clear[:n, i, leg], contact[:n, i, leg])
        edge += int(np.sum(contact[:n, i] & (clear[:n, i] > edge_tol)))
        speed = np.linalg.norm(np.diff(base_xy[:n, i], axis=0), axis=-1) / batch.dt if n > 1 else np.zeros(1)
        still.append(float(np.mean(speed < STILL_SPEED)))
        under = float(tmap.grid.sample(base_xy[n - 1, i][None], "nearest")[0])
        climbed.append(abs(under - platform) / rise if rise else 0.0)
    apex_arr = np.asarray(apex)
    pct = {"p10": 10, "median": 50, "p90": 90}
    return {
        "terrain": terrain, "direction": direction, "level": level, "step_height": rise, "agents": agents,
        "crossed": float(np.mean(progress > 0.75)), "fell": float(np.mean(fell)), "fall_causes": causes,
        "progress_median": float(np.median(progress)), "steps_climbed_median": float(np.median(climbed)),
        "steps_climbed_max": float(np.max(climbed)), "still_share_median": float(np.median(still)),
        # None where no front foot completed a swing
        "front_swing_apex_cm": {k: float(np.percentile(apex_arr, q) * 100) if apex else None
                                for k, q in pct.items()},
        "front_swings": len(apex),
        "air_share": [round(float(v), 4) for v in air / max(steps_alive, 1)],  # per foot, FL FR RL RR
        "swings_below_step": float(np.mean(apex_arr < rise)) if rise and apex else None,
        "edge_contacts_per_100_steps": 100.0 * edge / max(steps_alive, 1),
        "collision_share": float(np.sum(collisions) / max(steps_alive, 1)),
        "trace": _traces(tmap, spawn, base_xy, foot_xy, clear, lifetime, radius[0], k=3),
    }


def _traces(tmap: Any, spawn: np.ndarray, base_xy: np.ndarray, foot_xy: np.ndarray, clear: np.ndarray,
            lifetime: np.ndarray, radius: float, k: int) -> list[dict[str, list[float]]]:
    """For ``k`` robots: distance of the front-left foot from the spawn point, its bottom height and the
    terrain height under it (the figure's curves)."""
    out = []
    for i in range(min(k, base_xy.shape[1])):
        n = int(lifetime[i])
        d = np.linalg.norm(foot_xy[:n, i] - spawn[i], axis=-1)
        ground = tmap.grid.sample(foot_xy[:n, i], "nearest").astype(float)
        out.append({"distance": np.round(d, 4).tolist(), "foot_bottom": np.round(ground + clear[:n, i, 0], 4).tolist(),
                    "ground": np.round(ground, 4).tolist()})
    return out


def draw(results: list[dict[str, Any]], path: str) -> None:
    """One panel per tile: front-left foot bottom (line) over the terrain under it (dots) vs distance."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(5 * len(results), 3.6), squeeze=False)
    for ax, r in zip(axes[0], results):
        for j, tr in enumerate(r["trace"]):
            color = f"C{j}"
            ax.plot(tr["distance"], tr["foot_bottom"], color=color, lw=0.8, label=f"robot {j}: FL foot bottom")
            ax.plot(tr["distance"], tr["ground"], ".", color=color, ms=1.5)
        name = r["terrain"] + (f" {r['direction']}" if r["direction"] else "")
        apex = r["front_swing_apex_cm"]["median"]
        ax.set_title(f"{name}, level {r['level']:g}: crossed {r['crossed']:.0%}, front swing apex "
                     + ("n/a" if apex is None else f"{apex:.1f} cm"), fontsize=9)
        ax.set_xlabel("distance of the foot from the spawn point [m]")
        ax.set_ylabel("height [m]")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", help="a checkpoint file or a run directory (its latest checkpoint)")
    p.add_argument("--level", type=float, default=1.0)
    p.add_argument("--agents", type=int, default=32)
    p.add_argument("--steps", type=int, default=500, help="policy steps per robot (10 s at 50 Hz)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--edge-tol", type=float, default=0.01, help="m: a contact this far above the ground under "
                   "the foot is an edge contact")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", default=os.path.join("benchmarks", "results", "stairs_probe"),
                   help="writes OUT.json and OUT.png")
    args = p.parse_args()
    import torch

    from deploy.eval_tlr import load_policy

    torch.set_num_threads(args.threads)
    policy, config, source = load_policy(args.checkpoint)
    results = []
    for terrain, direction in (("flat", None), ("stairs", "up"), ("stairs", "down")):
        t0 = time.perf_counter()
        r = rollout(policy, config, terrain, direction, args.level, args.agents, args.seed, args.steps,
                    args.edge_tol)
        a = {k: "n/a" if v is None else f"{v:.1f}" for k, v in r["front_swing_apex_cm"].items()}
        print(f"{terrain:<6} {direction or '':<4} crossed {r['crossed']:4.0%}  fell {r['fell']:4.0%} "
              f"({', '.join(f'{k} {v}' for k, v in r['fall_causes'].items() if v) or '-'})  "
              f"progress {r['progress_median']:.2f}  steps climbed {r['steps_climbed_median']:.1f} "
              f"(max {r['steps_climbed_max']:.0f})  still {r['still_share_median']:4.0%}  front apex "
              f"{a['p10']}/{a['median']}/{a['p90']} cm (p10/50/90)  edge contacts "
              f"{r['edge_contacts_per_100_steps']:.1f}/100 steps  air {'/'.join(f'{v:.2f}' for v in r['air_share'])}  ({time.perf_counter() - t0:.0f} s)", flush=True)
        results.append(r)
    record = {"checkpoint": args.checkpoint, "config": source, "level": args.level, "agents": args.agents,
              "steps": args.steps, "seed": args.seed, "edge_tol": args.edge_tol, "machine": machine(),
              "date": time.strftime("%Y-%m-%d"), "results": results}
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out + ".json", "w", encoding="utf-8") as f:
        json.dump(record, f, indent=1)
    draw(results, args.out + ".png")
    print(f"wrote {args.out}.json and {args.out}.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
