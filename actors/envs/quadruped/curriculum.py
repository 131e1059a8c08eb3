"""Training curricula of a batch: terrain levels (legged_gym / Extreme Parkour) and command ranges (legged_gym).

Terrain curriculum (``terrain_curriculum: true`` in a task's env kwargs): the world is ``rows x levels`` tiles,
column ``c`` at difficulty ``1 + 9 c / (levels - 1)`` (the TLR grid's layout, ``tlr.evaluation_grid``), and
each robot has a level (its column) and a row (its random variant, ``robot mod rows``). Robots start at a
level drawn uniformly from ``0 .. max_init_level`` (legged_gym's ``max_init_terrain_level``) and, when an
episode ends, move

- up one level if they crossed their tile: walking, walked more than half the tile length from the spawn
  point (legged_gym: ``distance > env_length / 2``, here exactly ``info["success"]``); parkour, reached the
  finish line or covered more than 0.8 of what their speed command asks over an episode (Extreme Parkour:
  ``distance > 0.8 * speed * episode_length_s``);
- down one level if they walked too little: walking, less than half of what the command asked over the
  episode (legged_gym: ``distance < |command_xy| * episode_length_s * 0.5``); parkour, less than 0.4 of what
  the speed asks (Extreme Parkour). Both parkour rules scale with the drawn speed (``U(0.3, 0.8)`` m/s): a
  robot commanded 0.3 m/s covers 6 m in 20 s, less than half of a hurdle course, so a rule on the fraction of
  the tile alone would demote a robot that does exactly what it is told;

a robot moving up from the top level goes to a random level (legged_gym's wrap, ``top="random"``) or stays
(``top="saturate"``); no level is below the first. Draws come from their own generator, seeded from the
batch's seed, so a run is deterministic. The level of each finished episode reaches the learner as the
episode extra ``curriculum/terrain_level`` (the difficulty 1..10 of the tile it was played on), logged as
``curriculum/terrain_level/<task>``.

Command curriculum (``command_curriculum: true`` or a mapping of ``CommandCurriculum`` fields; walking tasks):
the ``commands`` ranges are the starting ones; once per episode length, if the ended episodes' linear
tracking reward averaged more than ``threshold`` (0.8) of its maximum, the x and y ranges widen by ``step``
at both ends, up to ``limits``; the yaw-rate range widens the same way on the angular tracking reward
(legged_gym's ``update_command_curriculum`` widens x by 0.5 on the linear term alone).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .commands import CommandConfig

TOPS: tuple[str, ...] = ("random", "saturate")


def next_levels(levels: np.ndarray, move_up: np.ndarray, move_down: np.ndarray, num_levels: int,
                rng: np.random.Generator, top: str = "random") -> np.ndarray:
    """Levels after one episode: +1 on ``move_up``, -1 on ``move_down`` (not both), kept in [0, num_levels)."""
    if top not in TOPS:
        raise ValueError(f"top must be one of {TOPS}, got {top!r}")
    up = np.asarray(move_up, dtype=bool)
    new = np.asarray(levels, dtype=np.int64) + up - (np.asarray(move_down, dtype=bool) & ~up)
    over = new >= num_levels
    if top == "random":
        new[over] = rng.integers(0, num_levels, int(over.sum()))
    else:
        new[over] = num_levels - 1
    return np.maximum(new, 0)


def walking_moves(distance: np.ndarray, tile_length: float | np.ndarray, command_xy: np.ndarray,
                  episode_length_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(move_up, move_down) of walking robots: ``distance`` [n] walked, ``command_xy`` [n, 2] at the end."""
    up = distance > np.asarray(tile_length) / 2
    asked = np.linalg.norm(command_xy, axis=-1) * episode_length_s
    return up, (distance < 0.5 * asked) & ~up


def parkour_moves(walked: np.ndarray, speed: np.ndarray, episode_length_s: float,
                  success: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(move_up, move_down) of parkour robots: ``walked`` [n] metres along the course from the spawn point,
    ``speed`` [n] their forward speed commands, ``success`` [n] reached the finish line (module docstring)."""
    asked = np.asarray(speed, dtype=np.float64) * episode_length_s
    walked = np.asarray(walked, dtype=np.float64)
    up = np.asarray(success, dtype=bool) | (walked > 0.8 * asked)
    return up, (walked < 0.4 * asked) & ~up


class TerrainCurriculum:
    """Per-robot levels on a ``rows x num_levels`` world (see the module docstring)."""

    def __init__(self, num_envs: int, rows: int, num_levels: int, max_init_level: int, seed: int,
                 top: str = "random") -> None:
        if num_levels < 1 or rows < 1 or not 0 <= max_init_level < num_levels:
            raise ValueError(f"terrain curriculum: need levels >= 1, rows >= 1, 0 <= max_init_level < levels "
                             f"(got {num_levels}, {rows}, {max_init_level})")
        if top not in TOPS:
            raise ValueError(f"terrain curriculum: top must be one of {TOPS}, got {top!r}")
        self.rows, self.num_levels, self.top = rows, num_levels, top
        self.rng = np.random.default_rng([seed, 104729])
        self.row = np.arange(num_envs) % rows
        self.level = self.rng.integers(0, max_init_level + 1, num_envs)

    @staticmethod
    def difficulties(num_levels: int) -> np.ndarray:
        """Difficulty of each level (column)."""
        return np.linspace(1.0, 10.0, num_levels) if num_levels > 1 else np.array([1.0])

    def tiles(self) -> np.ndarray:
        """Flat tile index (``row * num_levels + level``) of every robot."""
        return self.row * self.num_levels + self.level

    def update(self, ids: np.ndarray, move_up: np.ndarray, move_down: np.ndarray) -> None:
        """Move robots ``ids`` after their episodes."""
        self.level[ids] = next_levels(self.level[ids], move_up, move_down, self.num_levels, self.rng, self.top)


@dataclass(frozen=True)
class CommandCurriculum:
    """Limits and step of the widening command ranges (see the module docstring)."""

    limits: Mapping[str, tuple[float, float]] = dataclasses.field(default_factory=lambda: {
        "lin_vel_x": (-1.0, 1.0), "lin_vel_y": (-1.0, 1.0), "yaw_rate": (-1.0, 1.0)})
    step: float = 0.1
    threshold: float = 0.8

    @staticmethod
    def from_kwargs(value: Any) -> "CommandCurriculum | None":
        """``True``/mapping -> a curriculum; ``False``/None -> none."""
        if value is None or value is False:
            return None
        if value is True:
            return CommandCurriculum()
        if not isinstance(value, Mapping):
            raise ValueError(f"command_curriculum must be true, false or a mapping, got {value!r}")
        data = dict(value)
        unknown = set(data) - {"limits", "step", "threshold"}
        if unknown:
            raise ValueError(f"command_curriculum: unknown keys {sorted(unknown)}")
        if "limits" in data:
            limits = {**CommandCurriculum().limits, **{k: tuple(v) for k, v in dict(data["limits"]).items()}}
            if set(limits) != {"lin_vel_x", "lin_vel_y", "yaw_rate"}:
                raise ValueError(f"command_curriculum.limits: keys are lin_vel_x, lin_vel_y, yaw_rate")
            data["limits"] = limits
        return CommandCurriculum(**data)


def _wider(lo_hi: tuple[float, float], limit: tuple[float, float], step: float) -> tuple[float, float]:
    return (max(lo_hi[0] - step, limit[0]), min(lo_hi[1] + step, limit[1]))


def widen_commands(ranges: CommandConfig, cur: CommandCurriculum, lin_score: float, ang_score: float,
                   ) -> CommandConfig:
    """The ranges after one check; ``*_score`` is the tracking reward as a fraction of its maximum."""
    out = ranges
    if lin_score > cur.threshold:
        out = dataclasses.replace(out, lin_vel_x=_wider(out.lin_vel_x, cur.limits["lin_vel_x"], cur.step),
                                  lin_vel_y=_wider(out.lin_vel_y, cur.limits["lin_vel_y"], cur.step))
    if ang_score > cur.threshold:
        out = dataclasses.replace(out, yaw_rate=_wider(out.yaw_rate, cur.limits["yaw_rate"], cur.step))
    return out
