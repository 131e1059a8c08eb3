"""Terrain level reached (TLR), the paper's locomotion metric (Section 4, after Extreme Parkour).

TLR on one terrain: build a 3 x 10 grid of tiles (each column one difficulty, 1.0 .. 10.0; each row other
random details), place about 250 robots on it, roll them out, and report the highest level at which at least
90% of the robots crossed more than 75% of the tile (``progress`` as defined in ``config``; for each robot
the furthest progress reached during its episode counts).

Conventions chosen here:
- no level passed -> 0.0 (below the lowest level; the paper's levels start at 1.0, so 0 means "not even
  the easiest"); every level passed -> the highest level (10.0);
- "highest level" is literal: a pass at level 7 counts even if level 6 failed (``consecutive=True`` instead
  requires every lower level to pass as well);
- a level with no robots cannot pass;
- walking terrains are evaluated with a fixed forward command (1 m/s, no turning; robots spawn with random
  headings), since random commands would make the distance walked depend on the drawn command;
- parkour terrains likewise with one fixed forward speed for every robot (``parkour_speed``; default the top
  of the training range, 0.8 m/s), steering to the waypoints as in training. With the training draw
  ``U(0.3, 0.8)`` m/s a robot told 0.3 m/s covers 6 m in the 20 s episode, and 75% of a course needs
  0.28-0.59 m/s: on average 33% (gap) and 41% (hurdle) of the robots could not cross even if they did
  exactly as told, so no gap or hurdle level could reach the 90% bar (12% climb, 8% tilted ramp).

The rollout (``evaluate_tlr``) steps all agents as one batch on the grid's world, but each level's robots'
physics against a scene of their column alone (``terrain_map.column_world``: the other tiles flat), which
makes a physics step 3-4x cheaper on the box terrains than against all 30 tiles; with ``early_exit`` it
skips work whose outcome is known: a robot past the distance fraction or whose episode ended is no longer
simulated, nor are the robots of a decided level (enough robots crossed, or so many failed that the success
fraction is out of reach), and the rollout stops once every level is decided. Rows of a MuJoCo rollout are
independent and the policy is called on every agent's row in both modes, so the TLR is exactly that of the
full rollout (``early_exit=False``); only ``success_rate`` then reads as the fraction crossed when the level
was decided (a lower bound). A robot that stands still is decided only by its time limit.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .batch import QuadrupedBatch
from .config import QuadrupedConfig
from .scene import build_scene
from .terrain_map import TerrainMap, build_terrain_map, column_world, is_parkour

Policy = Callable[[np.ndarray], np.ndarray]
LEVELS: tuple[float, ...] = tuple(float(k) for k in range(1, 11))


def terrain_level_reached(
    difficulties: Sequence[float] | np.ndarray, progress_fraction: Sequence[float] | np.ndarray,
    levels: Sequence[float] = LEVELS, success_fraction: float = 0.9, distance_fraction: float = 0.75,
    consecutive: bool = False,
) -> float:
    """Highest level where >= ``success_fraction`` of its agents crossed > ``distance_fraction`` of the tile.

    ``difficulties`` [n] is each agent's level (matched to ``levels`` within 1e-6), ``progress_fraction`` [n]
    the fraction of the tile it crossed. Returns 0.0 when no level passes (see the module docstring).
    """
    diff = np.asarray(difficulties, dtype=np.float64).ravel()
    prog = np.asarray(progress_fraction, dtype=np.float64).ravel()
    if diff.shape != prog.shape:
        raise ValueError(f"difficulties {diff.shape} and progress_fraction {prog.shape} differ in shape")
    best = 0.0
    for level in sorted(float(v) for v in levels):
        mine = np.abs(diff - level) < 1e-6
        passed = bool(mine.any()) and np.mean(prog[mine] > distance_fraction) >= success_fraction
        if passed:
            best = level
        elif consecutive:
            break
    return best


def evaluation_grid(
    terrain: str, rows: int = 3, cols: int = 10, seed: int = 0, gaps: bool = False,
    tile_options: dict | None = None,
) -> TerrainMap:
    """The TLR grid: ``rows`` x ``cols`` tiles, column ``c`` at level ``1 + 9 c / (cols - 1)``."""
    levels = np.linspace(1.0, 10.0, cols) if cols > 1 else np.array([1.0])
    grid = np.tile(levels, (rows, 1))
    return build_terrain_map(terrain, grid, seed=seed, gaps=gaps, tile_options=tile_options)


@dataclass(frozen=True)
class TLRResult:
    """Outcome of an evaluation rollout."""

    tlr: float
    difficulties: np.ndarray  # [n] level of each agent's tile
    progress: np.ndarray  # [n] furthest progress fraction of each agent (until its outcome was known)
    success_rate: dict[float, float]  # level -> fraction of agents past the distance fraction
    decided_step: dict[float, int] = field(default_factory=dict)  # level -> policy steps it was stepped
    robot_steps: int = 0  # robot-steps simulated over all levels


def required_successes(n: int, success_fraction: float) -> int:
    """Fewest of ``n`` agents whose crossing passes a level (``k / n >= success_fraction``); n + 1 if none."""
    return next((k for k in range(n + 1) if n and k / n >= success_fraction), n + 1)


def level_decided(crossed: int, failed: int, n: int, success_fraction: float) -> bool:
    """Whether a level's pass/fail is known from ``crossed`` and ``failed`` (ended uncrossed) of its ``n``."""
    need = required_successes(n, success_fraction)
    return crossed >= need or failed > n - need


def evaluate_tlr(
    policy: Policy, terrain: str, num_agents: int = 250, rows: int = 3, cols: int = 10, seed: int = 0,
    gaps: bool = False, config: QuadrupedConfig | None = None, max_steps: int | None = None,
    walking_command: tuple[float, float, float] = (1.0, 0.0, 0.0), success_fraction: float = 0.9,
    distance_fraction: float = 0.75, early_exit: bool = True, parkour_speed: float | None = None,
) -> TLRResult:
    """Roll ``policy`` (obs [n, OBS] -> actions [n, 12]) out on the evaluation grid and compute the TLR.

    Agents are spread evenly over the tiles (agent ``i`` on tile ``i mod rows*cols``) and run one episode
    each (at most ``max_steps`` policy steps, default the episode length); an agent's episode ends on a
    fall, on crossing the tile, or at the time limit. ``early_exit``: see the module docstring.
    ``parkour_speed``: the forward speed of every robot on a parkour terrain (None: the top of the config's
    ``commands.parkour_speed`` range).
    """
    tmap = evaluation_grid(terrain, rows, cols, seed, gaps)
    batch = QuadrupedBatch(terrain, num_agents, seed=seed, terrain_map=tmap, config=config, autoreset=False)
    if is_parkour(terrain):
        batch.set_fixed_speed(batch.cfg.commands.parkour_speed[1] if parkour_speed is None else parkour_speed)
    else:
        batch.set_fixed_command(walking_command)
    batch.set_tiles(np.arange(num_agents) % batch.num_tiles)
    column = batch.env_tile % cols
    batch.physics.split([build_scene(column_world(tmap, c), batch.cfg.robot).model for c in range(cols)], column)
    obs = batch.reset()
    difficulties = batch.tile_levels[batch.env_tile]
    levels = sorted(set(np.round(difficulties, 6).tolist()))
    members = [np.flatnonzero(np.abs(difficulties - lv) < 1e-6) for lv in levels]
    decided = np.zeros(len(levels), dtype=bool)
    stepped = np.zeros(len(levels), dtype=np.int64)
    steps = batch.max_episode_steps if max_steps is None else max_steps
    active = np.ones(num_agents, dtype=bool)
    progress = np.zeros(num_agents)
    robot_steps = 0
    for _ in range(steps):
        if early_exit:
            live = active & (progress <= distance_fraction)
            for k in np.flatnonzero(decided):
                live[members[k]] = False
            sim = np.flatnonzero(live)
            robot_steps += len(sim)
        else:
            sim, live = None, active
            robot_steps += num_agents
        obs, _, terminated, truncated, info = batch.step(np.asarray(policy(obs)), sim)
        progress[live] = info["max_progress"][live]  # robots not simulated this step keep what they had
        active[live] &= ~(terminated | truncated)[live]
        stepped[~decided] += 1
        for k in np.flatnonzero(~decided):
            m = members[k]
            if early_exit:
                crossed = int(np.sum(progress[m] > distance_fraction))
                failed = int(np.sum(~active[m] & (progress[m] <= distance_fraction)))
                decided[k] = level_decided(crossed, failed, len(m), success_fraction)
            else:
                decided[k] = not active[m].any()
        if decided.all():
            break
    rates = {lv: float(np.mean(progress[m] > distance_fraction)) for lv, m in zip(levels, members)}
    tlr = terrain_level_reached(difficulties, progress, levels, success_fraction, distance_fraction)
    batch.close()
    return TLRResult(tlr=tlr, difficulties=difficulties, progress=progress, success_rate=rates,
                     decided_step={lv: int(n) for lv, n in zip(levels, stepped)}, robot_steps=robot_steps)
