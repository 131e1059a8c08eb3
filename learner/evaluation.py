"""Evaluation rounds: every task of the curriculum, M episodes each, run by a few actors apart from training.

When the controller says an evaluation is due, the learner opens a round. Evaluator actors (the
first ``num_actors`` live actors by id) are handed the round's tasks one at a time with
``mode: eval``; they run M episodes with the current policy, send no unrolls, and report the
episodes over the control channel. When every task has its episodes the round is closed into the
history (``evaluations.json``, metrics ``eval/<task>/return``, ``eval/avg_return``).
"""
from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import numpy as np

log = logging.getLogger(__name__)


@dataclass
class EvalRound:
    """One evaluation of all tasks at a training step."""

    round_id: int
    step: int
    pending: list[str]
    episodes: int
    running: dict[str, str] = field(default_factory=dict)  # actor name -> task
    results: dict[str, list[dict[str, Any]]] = field(default_factory=dict)

    @property
    def done(self) -> bool:
        return not self.pending and not self.running


class Evaluator:
    """Schedules evaluation rounds over evaluator actors and keeps the evaluation history."""

    def __init__(self, tasks: Sequence[str], episodes: int, num_actors: int = 1, greedy: bool = False) -> None:
        self.tasks, self.episodes, self.num_actors, self.greedy = list(tasks), episodes, num_actors, greedy
        self.queue: list[EvalRound] = []
        self.history: list[dict[str, Any]] = []
        self._next_id = 0

    @property
    def active(self) -> Optional[EvalRound]:
        """The round being run now, if any."""
        return self.queue[0] if self.queue else None

    def start(self, step: int) -> EvalRound:
        """Open a round for ``step`` (queued behind a round still running)."""
        rnd = EvalRound(self._next_id, int(step), list(self.tasks), self.episodes)
        self._next_id += 1
        self.queue.append(rnd)
        log.info("evaluation round %d at step %s: %d tasks x %d episodes", rnd.round_id, f"{step:,}",
                 len(self.tasks), self.episodes)
        return rnd

    def evaluators(self, alive: Sequence[str]) -> list[str]:
        """The actors that evaluate (the first ``num_actors`` live ones); never all of several actors."""
        n = min(self.num_actors, max(1, len(alive) - 1)) if len(alive) > 1 else len(alive)
        return list(alive[:n])

    def task_for(self, actor: str, alive: Sequence[str]) -> Optional[str]:
        """The evaluation task ``actor`` should run now (assigning the next pending one), or None."""
        rnd = self.active
        if rnd is None or actor not in self.evaluators(alive):
            return None
        if actor in rnd.running:
            return rnd.running[actor]
        if rnd.pending:
            task = rnd.pending.pop(0)
            rnd.running[actor] = task
            return task
        return None

    def release(self, alive: Sequence[str]) -> None:
        """Give back the tasks of evaluators that left (they go back to pending)."""
        rnd = self.active
        if rnd is None:
            return
        for actor in [a for a in rnd.running if a not in alive]:
            rnd.pending.insert(0, rnd.running.pop(actor))

    def report(self, actor: str, round_id: int, task: str, episodes: list[dict[str, Any]]) -> Optional[dict[str, Any]]:
        """Record an evaluator's episodes; returns the closed round's record when the round is complete."""
        rnd = self.active
        if rnd is None or rnd.round_id != round_id or rnd.running.get(actor) != task:
            return None
        rnd.running.pop(actor)
        rnd.results[task] = list(episodes)
        if not rnd.done:
            return None
        self.queue.pop(0)
        rec = {"step": rnd.step, "round": rnd.round_id, "tasks": {}}
        for t in self.tasks:
            eps = rnd.results.get(t, [])
            rets = [float(e["return"]) for e in eps]
            rec["tasks"][t] = {"return": float(np.mean(rets)) if rets else None,
                               "success": float(np.mean([bool(e.get("success")) for e in eps])) if eps else None,
                               "episodes": len(eps)}
        vals = [v["return"] for v in rec["tasks"].values() if v["return"] is not None]
        rec["avg_return"] = float(np.mean(vals)) if vals else None
        self.history.append(rec)
        log.info("evaluation at step %s: average return %.3f", f"{rnd.step:,}", rec["avg_return"] or float("nan"))
        return rec

    @staticmethod
    def metrics(rec: dict[str, Any]) -> dict[str, float]:
        """``eval/<task>/{return,success,episodes}`` and ``eval/avg_return`` of a closed round."""
        out: dict[str, float] = {}
        for t, v in rec["tasks"].items():
            for k in ("return", "success", "episodes"):
                if v[k] is not None:
                    out[f"eval/{t}/{k}"] = v[k]
        if rec["avg_return"] is not None:
            out["eval/avg_return"] = rec["avg_return"]
        return out

    def write(self, run_dir: Optional[str]) -> None:
        """``evaluations.json``: the history so far."""
        if run_dir:
            tmp = os.path.join(run_dir, "evaluations.json.tmp")
            with open(tmp, "w", encoding="utf-8") as f:
                json.dump(self.history, f, indent=1)
            os.replace(tmp, os.path.join(run_dir, "evaluations.json"))

    def state_dict(self) -> dict[str, Any]:
        """History and counters for checkpoints (a round in progress is restarted on resume)."""
        return {"history": self.history, "next_id": self._next_id,
                "open_steps": [r.step for r in self.queue]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from :meth:`state_dict`; reopens the rounds that were in progress."""
        self.history = list(state.get("history", []))
        self._next_id = int(state.get("next_id", 0))
        for step in state.get("open_steps", []):
            self.start(step)
