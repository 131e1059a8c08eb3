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
"""
from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

__all__ = ["NewCellsBonus", "seen_cells", "stone_glyph"]


@functools.cache
def stone_glyph() -> int:
    """NLE's glyph of S_stone, the first map symbol: unseen, or solid rock (NLE imported on first use)."""
    from nle import nethack

    return int(nethack.GLYPH_CMAP_OFF)


def seen_cells(glyph_map: np.ndarray) -> int:
    """Cells of a glyph map that are not blank stone (seen, or remembered, by the hero)."""
    return int(np.count_nonzero(glyph_map != stone_glyph()))


class NewCellsBonus:
    """The bonus for E environments whose live glyph maps are ``maps`` (views NetHack rewrites in place)."""

    def __init__(self, maps: Sequence[np.ndarray], beta: float) -> None:
        """``beta`` > 0 and finite: the reward per newly seen cell."""
        if not np.isfinite(beta) or beta <= 0:
            raise ValueError(f"exploration bonus beta must be a finite positive number, got {beta!r}")
        self.maps = list(maps)
        self.beta = float(beta)
        self.best = np.zeros(len(self.maps), dtype=np.int64)

    def restart(self, i: int) -> None:
        """Environment ``i`` has just been reset: what its first observation shows is the new baseline."""
        self.best[i] = seen_cells(self.maps[i])

    def restart_all(self) -> None:
        """Every environment has just been reset."""
        for i in range(len(self.maps)):
            self.restart(i)

    def reward(self, i: int) -> float:
        """The bonus of environment ``i``'s step that just ran (call before resetting an ended episode)."""
        cells = seen_cells(self.maps[i])
        new = cells - int(self.best[i])
        if new <= 0:
            return 0.0
        self.best[i] = cells
        return self.beta * new
