"""An episodic exploration bonus for MiniHack: reward for map cells the hero sees for the first time.

``env.exploration_bonus: beta`` adds, at every step of a training episode,

    r_explore,t = beta * max(0, C_t - max_{s < t} C_s)

to the task's reward, where ``C_t`` is the number of cells of NetHack's 21x79 glyph map that are not blank
stone after step t. NetHack's map remembers what the hero has seen, so ``C_t`` grows as rooms are lit and
corridors are walked, and the bonus is paid once per cell per episode: an episode can earn at most
``beta * 1659`` and in practice ``beta`` times the cells of the level it uncovers (a few hundred). The cells
visible at the episode's first observation earn nothing. Reading the episode's best count (not the
previous step's) pays nothing for a count that dips and recovers (a monster standing on a seen cell).

This is the count of newly seen cells, the simplest of the episodic novelty signals used on MiniHack's
corridor and maze tasks; it needs no model and no state beyond one integer per environment. The bonus is a
training signal only: episode returns, success and evaluations report the task's own reward
(:class:`actors.vector.LockstepEnvs` adds it to the reward it returns, not to the returns it tallies), and
each episode's per-step mean bonus is reported as the extra ``reward/exploration``.

``env.exploration_stop: goal_seen`` ends the bonus for the rest of an episode once the goal (the down
staircase, the goal of every MiniHack navigation task) is on the map: the step that reveals it is still
paid, later steps are not, and an episode whose first observation shows the goal earns nothing. Without it
(``never``, the default) a large ``beta`` outbids the goal's reward of 1: a hundred unseen cells are worth
``100 * beta``, and a policy that sees the goal may prefer to explore on. With it, uncovering the map pays
only while it is the way to the goal.
"""
from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

__all__ = ["STOPS", "NewCellsBonus", "goal_glyph", "seen_cells", "stone_glyph"]

STOPS = ("never", "goal_seen")  # when an episode's bonus ends (``env.exploration_stop``); actors.envs imports only
# itself, so protocol's EXPLORATION_STOPS and the schema's Literal repeat it, and a test pins the three together
DOWN_STAIRS = 24  # S_dnstair's index in NetHack's map symbols


@functools.cache
def stone_glyph() -> int:
    """NLE's glyph of S_stone, the first map symbol: unseen, or solid rock (NLE imported on first use)."""
    from nle import nethack

    return int(nethack.GLYPH_CMAP_OFF)


@functools.cache
def goal_glyph() -> int:
    """NLE's glyph of S_dnstair, the down staircase: the goal of MiniHack's navigation tasks."""
    from nle import nethack

    return int(nethack.GLYPH_CMAP_OFF) + DOWN_STAIRS


def seen_cells(glyph_map: np.ndarray) -> int:
    """Cells of a glyph map that are not blank stone (seen, or remembered, by the hero)."""
    return int(np.count_nonzero(glyph_map != stone_glyph()))


class NewCellsBonus:
    """The bonus for E environments whose live glyph maps are ``maps`` (views NetHack rewrites in place)."""

    def __init__(self, maps: Sequence[np.ndarray], beta: float, stop: str = "never") -> None:
        """``beta`` > 0 and finite: the reward per newly seen cell; ``stop``: one of :data:`STOPS`."""
        if not np.isfinite(beta) or beta <= 0:
            raise ValueError(f"exploration bonus beta must be a finite positive number, got {beta!r}")
        if stop not in STOPS:
            raise ValueError(f"exploration_stop must be one of {list(STOPS)}, got {stop!r}")
        self.maps = list(maps)
        self.beta = float(beta)
        self.stop = stop
        self.best = np.zeros(len(self.maps), dtype=np.int64)
        self.stopped = np.zeros(len(self.maps), dtype=bool)  # this episode's bonus has ended

    def _goal_in_view(self, i: int) -> bool:
        return self.stop == "goal_seen" and bool(np.any(self.maps[i] == goal_glyph()))

    def restart(self, i: int) -> None:
        """Environment ``i`` has just been reset: what its first observation shows is the new baseline."""
        self.best[i] = seen_cells(self.maps[i])
        self.stopped[i] = self._goal_in_view(i)

    def restart_all(self) -> None:
        """Every environment has just been reset."""
        for i in range(len(self.maps)):
            self.restart(i)

    def reward(self, i: int) -> float:
        """The bonus of environment ``i``'s step that just ran (call before resetting an ended episode)."""
        if self.stopped[i]:
            return 0.0
        cells = seen_cells(self.maps[i])
        new = cells - int(self.best[i])
        # the step that reveals the goal is still paid; the goal may also appear on a cell already seen
        # (a monster that stood on the stairs moves away), which ends the bonus as well
        self.stopped[i] = self._goal_in_view(i)
        if new <= 0:
            return 0.0
        self.best[i] = cells
        return self.beta * new
