"""What decides Corridor-R2: success by what the first observation shows, by how episodes end, and by doors.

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

Every row also says how the episode ended (``end``: success, death or the time limit), whether the goal
(the down staircase) was ever on the hero's map, how many map cells the hero had seen when it ended,
and how often each of the task's actions was taken; the summary splits the failures by those. It also
splits the success by what the episode's first observation shows: the goal (in the start room), an exit
(a doorway or a door) but not the goal, or neither (the exits are secret).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from actors.envs.exploration import goal_glyph, seen_cells  # noqa: E402
from benchmarks.common import Progress, save_results  # noqa: E402

# NetHack 3.6's map symbols (defsym.h order) after NLE's GLYPH_CMAP_OFF: 12 doorway (no door or broken),
# 13/14 open door (vertical/horizontal wall), 15/16 closed door. The test checks them against NLE's own
# screen descriptions.
DOORWAY, OPEN_DOORS, CLOSED_DOORS = (12,), (13, 14), (15, 16)


def door_glyphs() -> dict[str, np.ndarray]:
    """Glyph ids of the doorway, open-door and closed-door map symbols (``passage``: doorway or open) and of the
    goal (the down staircase)."""
    from nle import nethack

    off = nethack.GLYPH_CMAP_OFF
    out = {name: np.array([off + i for i in idx], dtype=np.int16)
           for name, idx in (("doorway", DOORWAY), ("open", OPEN_DOORS), ("closed", CLOSED_DOORS))}
    out["passage"] = np.concatenate((out["doorway"], out["open"]))
    out["goal"] = np.array([goal_glyph()], dtype=np.int16)  # the bonus's own goal glyph
    return out


def doors_in_view(glyph_map: np.ndarray, glyphs: dict[str, np.ndarray]) -> tuple[bool, bool]:
    """(a closed door, a doorway or open door) on ``glyph_map``; ``glyphs`` from :func:`door_glyphs`."""
    return bool(np.isin(glyph_map, glyphs["closed"]).any()), bool(np.isin(glyph_map, glyphs["passage"]).any())


class EpisodeWatch:
    """What one environment's hero has seen and done in its current episode, read from its live glyph map
    before every step (the map of the step that ends an episode is the next episode's, as the env resets)."""

    def __init__(self, glyph_map: np.ndarray, glyphs: dict[str, np.ndarray], num_actions: int) -> None:
        self.map, self.glyphs, self.num_actions = glyph_map, glyphs, num_actions
        self.start()

    def start(self) -> None:
        """A new episode: nothing seen, no action taken."""
        self.closed = self.passage = self.goal = False
        self.goal_at_start = self.exit_at_start = None  # set by the episode's first look
        self.cells = 0
        self.actions = np.zeros(self.num_actions, dtype=np.int64)

    def look(self) -> None:
        """Read the map as it is now (call before each step)."""
        closed, passage = doors_in_view(self.map, self.glyphs)
        self.closed, self.passage = self.closed or closed, self.passage or passage
        goal = bool(np.isin(self.map, self.glyphs["goal"]).any())
        self.goal = self.goal or goal
        if self.goal_at_start is None:
            self.goal_at_start, self.exit_at_start = goal, closed or passage
        self.cells = seen_cells(self.map)  # NetHack's map remembers what was seen

    def act(self, action: int) -> None:
        """Count the action taken at this step."""
        self.actions[action] += 1

    def row(self, success: bool, truncated: bool, length: int) -> dict[str, Any]:
        """The episode's row (then :meth:`start` the next one)."""
        end = "success" if success else ("time limit" if truncated else "death")
        return {"success": bool(success), "length": int(length), "end": end, "closed_seen": self.closed,
                "passage_seen": self.passage, "goal_seen": self.goal, "cells_seen": self.cells,
                "goal_at_start": bool(self.goal_at_start), "exit_at_start": bool(self.exit_at_start),
                "actions": self.actions.tolist()}


def play(task: str, episodes: int, seed: int, progress: bool = True) -> list[dict[str, Any]]:
    """One row per episode: ``success``, ``length``, ``closed_seen`` and ``passage_seen`` (a doorway or an
    open door on the map). dpnet's own env (:func:`actors.envs.minihack.make_minihack`, glyph crop, MiniHack's
    default rewards) seeds NetHack at every reset from ``seed``, and the actions come from ``seed`` too, so
    a run repeats exactly."""
    from actors.envs.minihack import make_minihack

    env = make_minihack(task, "glyph-crop", seed=seed)
    rng = np.random.default_rng(seed)
    rows: list[dict[str, Any]] = []
    bar = Progress("episodes", episodes) if progress else None
    try:
        env.reset()
        g = env.glyph_map()  # a live view: NetHack rewrites it at every step and reset
        if g is None:
            raise SystemExit(f"{task}: the glyph map needs MiniHack's direct path (actors.envs.minihack_fast)")
        watch = EpisodeWatch(g, door_glyphs(), env.num_actions)
        length = 0
        while len(rows) < episodes:
            watch.look()
            action = int(rng.integers(env.num_actions))
            watch.act(action)
            _, _, terminated, truncated, info = env.step(action)
            length += 1
            if terminated or truncated:
                rows.append(watch.row(bool(info["success"]), bool(truncated) and not terminated, length))
                if bar is not None:
                    bar.update(len(rows))
                env.reset()
                watch.start()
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
    per_env = -(-episodes // envs)
    done_by_env = np.zeros(envs, dtype=np.int64)
    gen = torch.Generator().manual_seed(seed)
    rows: list[dict[str, Any]] = []
    bar = Progress("episodes", per_env * envs)
    try:
        maps = [env.glyph_map() for env in lock.envs]
        if any(m is None for m in maps):
            raise SystemExit(f"{spec.env_id}: the glyph map needs MiniHack's direct path (actors.envs.minihack_fast)")
        glyphs = door_glyphs()
        watches = [EpisodeWatch(g, glyphs, lock.envs[0].num_actions) for g in maps]
        obs = lock.reset(seeds=[seed + i for i in range(envs)])
        state = None
        with torch.inference_mode():
            while (done_by_env < per_env).any():
                out, state = step_once(model, torch.from_numpy(obs), state)
                a = categorical_sample(out.policy, tmask, generator=gen).numpy().astype(np.int64)
                local = info.union.to_local(spec.env_id, a) if info.union is not None else a
                for w, action in zip(watches, local):
                    w.look()
                    w.act(int(action))
                res = lock.step(local)
                state = reset_ended(state, res.terminated | res.truncated)
                for ep in res.episodes:
                    i = ep.env_index
                    if done_by_env[i] < per_env:
                        rows.append(watches[i].row(ep.success, ep.truncated, ep.length))
                    done_by_env[i] += 1
                    watches[i].start()
                bar.update(len(rows))
                obs = res.obs
    finally:
        lock.close()
    return rows


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Success rate overall and split by whether a closed door was seen (None where a group is empty); the
    episodes by how they ended, and for each ending the share that saw the goal and the mean map cells seen;
    each action's share of all actions taken (rows without the newer fields count only in the first part)."""
    def rate(group: list[dict[str, Any]], key: str = "success") -> float | None:
        return float(np.mean([r[key] for r in group])) if group else None

    seen = [r for r in rows if r["closed_seen"]]
    unseen = [r for r in rows if not r["closed_seen"]]
    out = {"episodes": len(rows), "success": rate(rows), "closed_seen_share": len(seen) / len(rows) if rows else None,
           "success_closed_seen": rate(seen), "success_no_closed_seen": rate(unseen),
           "episodes_closed_seen": len(seen), "episodes_no_closed_seen": len(unseen),
           "mean_length": float(np.mean([r["length"] for r in rows])) if rows else None}
    full = [r for r in rows if "end" in r]

    def share(group: list[dict[str, Any]]) -> float | None:
        return len(group) / len(full) if full else None

    out["ends"] = {end: {"episodes": len(g), "share": share(g), "goal_seen": rate(g, "goal_seen"),
                         "cells_seen": rate(g, "cells_seen"), "mean_length": rate(g, "length")}
                   for end in ("success", "death", "time limit") for g in [[r for r in full if r["end"] == end]]}
    views = (("goal in view", lambda r: r["goal_at_start"]),
             ("an exit in view, no goal", lambda r: not r["goal_at_start"] and r["exit_at_start"]),
             ("neither", lambda r: not r["goal_at_start"] and not r["exit_at_start"]))
    out["start"] = {view: {"episodes": len(g), "share": share(g), "success": rate(g)}
                    for view, keep in views for g in [[r for r in full if "goal_at_start" in r and keep(r)]]}
    counts = np.sum([r["actions"] for r in full], axis=0) if full else np.zeros(0)
    out["action_share"] = (counts / counts.sum()).tolist() if counts.sum() else []
    return out


def action_names(env: Any) -> list[str]:
    """The names of a MiniHack env's actions (``N``, ``OPEN``, ``KICK``, ...), in its action order: the
    first of NLE's actions with each key code."""
    from nle import nethack

    names: dict[int, str] = {}
    for a in nethack.ACTIONS:
        names.setdefault(int(a), a.name)
    return [names.get(int(a), str(a)) for a in env.actions]


def task_action_names(run_dir: str | None, task: str) -> list[str]:
    """Action names of ``task``, or of the first task of ``run_dir``'s config when a run is given."""
    from actors.envs.minihack import make_minihack

    if run_dir is not None:
        from curricula.loader import load_config
        from learner.run.state import task_specs

        task = next(iter(task_specs(load_config(os.path.join(run_dir, "config.yaml"))))).env_id
    env = make_minihack(task, "glyph-crop")
    try:
        return action_names(env)
    finally:
        env.close()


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
    names = task_action_names(args.run, args.task)
    who = f"the checkpoint of {args.run}" if args.run else f"{args.task}, uniformly random policy"
    print(f"\n{who}, {s['episodes']} episodes ({time.time() - t0:.0f} s)")
    print("| episodes | share | success |\n|---|---|---|")
    print(f"| all | 1.00 | {s['success']:.3f} |")
    for key, label in (("closed_seen", "a closed door seen"), ("no_closed_seen", "no closed door seen")):
        n = s[f"episodes_{key}"]
        rate = s[f"success_{key}"]
        print(f"| {label} | {n / max(1, s['episodes']):.2f} | {'-' if rate is None else f'{rate:.3f}'} |")
    print(f"mean episode length {s['mean_length']:.0f}")
    print("\n| ended by | share | saw the goal | map cells seen | mean length |\n|---|---|---|---|---|")
    for end, e in s["ends"].items():
        if e["episodes"]:
            print(f"| {end} | {e['share']:.2f} | {e['goal_seen']:.2f} | {e['cells_seen']:.0f} | "
                  f"{e['mean_length']:.0f} |")
    print("\n| at the first observation | share | success |\n|---|---|---|")
    for view, e in s["start"].items():
        if e["episodes"]:
            print(f"| {view} | {e['share']:.2f} | {e['success']:.3f} |")
    print("actions: " + ", ".join(f"{n} {share:.3f}" for n, share in zip(names, s["action_share"])))
    path = save_results(args.out, {"settings": vars(args), "actions": names, "summary": s, "rows": rows})
    print(f"written to {path}")


if __name__ == "__main__":
    main()
