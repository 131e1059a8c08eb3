"""Running per-task episode statistics of a run, kept apart per mode (training, each evaluation mode): what
the learner's metrics records report as ``<mode>/<task>/{return,success,length,episodes}``."""
from __future__ import annotations

from collections import defaultdict, deque
from typing import Sequence

import numpy as np

from protocol.episodes import EpisodeStat


class EpisodeStats:
    """Running per-task episode statistics over the last ``window`` episodes, kept apart per mode."""

    def __init__(self, window: int) -> None:
        self.window = window
        self.returns: dict[tuple[str, str], deque] = defaultdict(lambda: deque(maxlen=window))
        self.success: dict[tuple[str, str], deque] = defaultdict(lambda: deque(maxlen=window))
        self.lengths: dict[tuple[str, str], deque] = defaultdict(lambda: deque(maxlen=window))
        self.count: dict[tuple[str, str], int] = defaultdict(int)
        self.extras: dict[tuple[str, str, str], deque] = defaultdict(lambda: deque(maxlen=window))

    def add(self, ep: EpisodeStat) -> None:
        """Record one finished episode (checked on the way in: :meth:`EpisodeStat.from_wire`)."""
        key = (ep.mode, ep.task)
        self.returns[key].append(float(ep.episode_return))
        self.lengths[key].append(int(ep.length))
        self.success[key].append(bool(ep.success))
        self.count[key] += 1
        for name, value in ep.extras.items():  # reward components and progress the environment reported
            self.extras[(key[0], key[1], name)].append(float(value))

    def metrics(self, modes: Sequence[str] = ("train",)) -> dict[str, float]:
        """``<mode>/<task>/{return,success,length,episodes}`` for every task seen in ``modes``."""
        out: dict[str, float] = {}
        for (mode, task), rets in self.returns.items():
            if not rets or mode not in modes:
                continue
            out[f"{mode}/{task}/return"] = float(np.mean(rets))
            out[f"{mode}/{task}/success"] = float(np.mean(self.success[(mode, task)]))
            out[f"{mode}/{task}/length"] = float(np.mean(self.lengths[(mode, task)]))
            out[f"{mode}/{task}/episodes"] = self.count[(mode, task)]
        for (mode, task, name), vals in self.extras.items():
            if vals and mode in modes:
                # a training curriculum's state (e.g. terrain level) is logged as curriculum/<name>/<task>
                if name.startswith("curriculum/"):
                    if mode == "train":
                        out[f"{name}/{task}"] = float(np.mean(vals))
                    continue
                out[f"{mode}/{task}/{name}"] = float(np.mean(vals))
        return out
