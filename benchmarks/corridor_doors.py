"""Do closed doors decide Corridor-R2? Success of episodes that saw a closed door against those that saw none.

Corridor-R2's two rooms are joined by NetHack's random corridors, and NetHack makes some of their doors
closed, locked or secret (BENCHMARKS.md, "The entropy cost on Corridor-R2"). This plays ``--episodes``
episodes with a uniformly random policy over the task's actions and records for each whether a closed
door was ever on the hero's map (glyph ``S_vcdoor`` / ``S_hcdoor``), whether the hero stood in a
doorway or an open door, and whether the episode reached the goal. A secret door looks like wall until
it is found, so "no closed door seen" still holds some levels that are blocked. Prints the table and
writes ``benchmarks/results/corridor_doors.json``.

    python benchmarks/corridor_doors.py [--task MiniHack-Corridor-R2-v0] [--episodes 300] [--seed 1]
    python benchmarks/corridor_doors.py --run RUN_DIR [--envs 16] [--episodes 320]

``--run`` plays a trained policy instead: the run's latest checkpoint on its (first) task, actions sampled,
through the run's own observation preset, ``--envs`` environments in lockstep. Each environment
contributes its first ``episodes / envs`` episodes, so short episodes are not over-counted.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import Progress, save_results  # noqa: E402

# NetHack 3.6's map symbols (defsym.h order) after NLE's GLYPH_CMAP_OFF: 12 doorway (no door or broken),
# 13/14 open door (vertical/horizontal wall), 15/16 closed door. The test checks them against NLE's own
# screen descriptions.
DOORWAY, OPEN_DOORS, CLOSED_DOORS = (12,), (13, 14), (15, 16)


def door_glyphs() -> dict[str, np.ndarray]:
    """Glyph ids of the doorway, open-door and closed-door map symbols (and ``passage``: doorway or open)."""
    from nle import nethack

    off = nethack.GLYPH_CMAP_OFF
    out = {name: np.array([off + i for i in idx], dtype=np.int16)
           for name, idx in (("doorway", DOORWAY), ("open", OPEN_DOORS), ("closed", CLOSED_DOORS))}
    out["passage"] = np.concatenate((out["doorway"], out["open"]))
    return out


def doors_in_view(glyph_map: np.ndarray, glyphs: dict[str, np.ndarray]) -> tuple[bool, bool]:
    """(a closed door, a doorway or open door) on ``glyph_map``; ``glyphs`` from :func:`door_glyphs`."""
    return bool(np.isin(glyph_map, glyphs["closed"]).any()), bool(np.isin(glyph_map, glyphs["passage"]).any())


def play(task: str, episodes: int, seed: int, progress: bool = True) -> list[dict[str, Any]]:
    """One row per episode: ``success``, ``length``, ``closed_seen`` and ``passage_seen`` (a doorway or an
    open door on the map). dpnet's own env (:func:`actors.envs.minihack.make_minihack`, glyph crop, MiniHack's
    default rewards) seeds NetHack at every reset from ``seed``, and the actions come from ``seed`` too, so
    a run repeats exactly."""
    from actors.envs.minihack import make_minihack

    env = make_minihack(task, "glyph-crop", seed=seed)
    glyphs = door_glyphs()
    rng = np.random.default_rng(seed)
    rows: list[dict[str, Any]] = []
    bar = Progress("episodes", episodes) if progress else None
    try:
        env.reset()
        g = env.glyph_map()  # a live view: NetHack rewrites it at every step and reset
        if g is None:
            raise SystemExit(f"{task}: the glyph map needs MiniHack's direct path (actors.envs.minihack_fast)")
        closed = passage = False
        length = 0
        while len(rows) < episodes:
            seen_closed, seen_passage = doors_in_view(g, glyphs)
            closed, passage = closed or seen_closed, passage or seen_passage
            _, _, terminated, truncated, info = env.step(int(rng.integers(env.num_actions)))
            length += 1
            if terminated or truncated:
                rows.append({"success": bool(info["success"]), "length": length,
                             "closed_seen": closed, "passage_seen": passage})
                if bar is not None:
                    bar.update(len(rows))
                env.reset()
                closed = passage = False
                length = 0
    finally:
        env.close()
    return rows


def play_policy(run_dir: str, episodes: int, seed: int, envs: int = 16) -> list[dict[str, Any]]:
    """The rows of :func:`play` for the checkpoint of ``run_dir`` (its first task; MiniHack's direct path)."""
    import torch

    from actors.envs.tasks import describe_task_set
    from actors.vector import LockstepEnvs
    from curricula.loader import load_config
    from learner.models.core import reset_ended, step_once
    from learner.models.distributions import categorical_sample
    from learner.run.checkpoints import policy_from_checkpoint
    from learner.run.state import task_specs

    torch.set_num_threads(1)
    model, _ = policy_from_checkpoint(run_dir)
    cfg = load_config(os.path.join(run_dir, "config.yaml"))
    specs = list(task_specs(cfg))
    spec = specs[0]
    info = describe_task_set(specs, cfg.env.observation)
    mask = info.masks.get(spec.label)
    tmask = None if mask is None else torch.as_tensor(mask, dtype=torch.bool)
    lock = LockstepEnvs.from_task(spec.env_id, cfg.env.observation, envs, dict(spec.env_kwargs), seed=seed,
                                  max_episode_steps=spec.max_episode_steps)
    glyphs = door_glyphs()
    per_env = -(-episodes // envs)
    done_by_env = np.zeros(envs, dtype=np.int64)
    closed, passage = np.zeros(envs, dtype=bool), np.zeros(envs, dtype=bool)
    gen = torch.Generator().manual_seed(seed)
    rows: list[dict[str, Any]] = []
    bar = Progress("episodes", per_env * envs)
    try:
        maps = [env.glyph_map() for env in lock.envs]
        if any(m is None for m in maps):
            raise SystemExit(f"{spec.env_id}: the glyph map needs MiniHack's direct path (actors.envs.minihack_fast)")
        obs = lock.reset(seeds=[seed + i for i in range(envs)])
        state = None
        with torch.inference_mode():
            while (done_by_env < per_env).any():
                for i, g in enumerate(maps):
                    seen_closed, seen_passage = doors_in_view(g, glyphs)
                    closed[i] |= seen_closed
                    passage[i] |= seen_passage
                out, state = step_once(model, torch.from_numpy(obs), state)
                a = categorical_sample(out.policy, tmask, generator=gen).numpy().astype(np.int64)
                res = lock.step(info.union.to_local(spec.env_id, a) if info.union is not None else a)
                state = reset_ended(state, res.terminated | res.truncated)
                for ep in res.episodes:
                    i = ep.env_index
                    if done_by_env[i] < per_env:
                        rows.append({"success": ep.success, "length": ep.length, "closed_seen": bool(closed[i]),
                                     "passage_seen": bool(passage[i])})
                    done_by_env[i] += 1
                    closed[i] = passage[i] = False
                bar.update(len(rows))
                obs = res.obs
    finally:
        lock.close()
    return rows


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Success rate overall and split by whether a closed door was seen (None where a group is empty)."""
    def rate(group: list[dict[str, Any]]) -> float | None:
        return float(np.mean([r["success"] for r in group])) if group else None

    seen = [r for r in rows if r["closed_seen"]]
    unseen = [r for r in rows if not r["closed_seen"]]
    return {"episodes": len(rows), "success": rate(rows), "closed_seen_share": len(seen) / len(rows) if rows else None,
            "success_closed_seen": rate(seen), "success_no_closed_seen": rate(unseen),
            "episodes_closed_seen": len(seen), "episodes_no_closed_seen": len(unseen),
            "mean_length": float(np.mean([r["length"] for r in rows])) if rows else None}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="MiniHack-Corridor-R2-v0")
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--run", default=None, help="a run directory: play its checkpoint instead of the random policy")
    p.add_argument("--envs", type=int, default=16, help="--run: environments in lockstep")
    p.add_argument("--out", default="corridor_doors", help="results file name")
    args = p.parse_args()
    t0 = time.time()
    rows = play_policy(args.run, args.episodes, args.seed, args.envs) if args.run else play(args.task, args.episodes,
                                                                                            args.seed)
    s = summarise(rows)
    who = f"the checkpoint of {args.run}" if args.run else f"{args.task}, uniformly random policy"
    print(f"\n{who}, {s['episodes']} episodes ({time.time() - t0:.0f} s)")
    print("| episodes | share | success |\n|---|---|---|")
    print(f"| all | 1.00 | {s['success']:.3f} |")
    for key, label in (("closed_seen", "a closed door seen"), ("no_closed_seen", "no closed door seen")):
        n = s[f"episodes_{key}"]
        rate = s[f"success_{key}"]
        print(f"| {label} | {n / max(1, s['episodes']):.2f} | {'-' if rate is None else f'{rate:.3f}'} |")
    print(f"mean episode length {s['mean_length']:.0f}")
    print(f"written to {save_results(args.out, {'settings': vars(args), 'summary': s, 'rows': rows})}")


if __name__ == "__main__":
    main()
