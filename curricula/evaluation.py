"""Evaluation rounds: the one piece of curriculum state.

A round opens when an evaluation is due (:meth:`EvaluationRounds.begin`), collects ``episodes``
returns per task from the evaluating actors (:meth:`EvaluationRounds.record`) and closes into
``history`` when every task has them, or when the next round opens first, or when the learner gives up on
it (:meth:`EvaluationRounds.abandon`: no actor could run it); an incomplete round's entry says
``"complete": false`` and why (``"reason"``). The state is plain data (:meth:`EvaluationRounds.state_dict`) so a resumed
run continues the round it was in.
"""
from __future__ import annotations

from typing import Any, Mapping, Optional, Sequence

from curricula.schema import EvaluationConfig


class EvaluationRounds:
    """The open evaluation round (if any), the history of closed ones, and the last round's step."""

    def __init__(self, evaluation: Optional[EvaluationConfig], labels: Sequence[str]) -> None:
        self.evaluation = evaluation if evaluation is not None and evaluation.enabled else None
        self.labels = list(labels)
        self.history: list[dict[str, Any]] = []
        self._round: Optional[dict[str, Any]] = None
        self.last_step: Optional[int] = None

    def begin(self, at_step: int) -> None:
        """Open the evaluation round of ``at_step`` (closing any open one)."""
        if self._round is not None:
            self._close("the next evaluation was due before this one completed")
        labels = self.labels
        self._round = {"step": int(at_step), "returns": {x: [] for x in labels}, "success": {x: [] for x in labels}}
        self.last_step = int(at_step)

    @property
    def round_step(self) -> Optional[int]:
        """The step of the open round (it identifies the round's episodes), or None."""
        return None if self._round is None else int(self._round["step"])

    def pending(self) -> bool:
        """Whether a round is open."""
        return self._round is not None

    def pending_tasks(self) -> list[str]:
        """Tasks of the open round that still need episodes, in task-list order."""
        if self._round is None or self.evaluation is None:
            return []
        m = self.evaluation.episodes
        return [x for x, r in self._round["returns"].items() if len(r) < m]

    def record(self, task: str, episode_return: float, success: Optional[bool] = None) -> bool:
        """Count one finished evaluation episode; True when the set of pending tasks changed.

        Episodes beyond ``episodes`` per task, of unknown tasks, or with no round open are ignored. The
        round closes (into ``history``) when every task has its episodes.
        """
        if self._round is None or self.evaluation is None or task not in self._round["returns"]:
            return False
        returns = self._round["returns"][task]
        if len(returns) >= self.evaluation.episodes:
            return False
        returns.append(float(episode_return))
        if success is not None:
            self._round["success"][task].append(bool(success))
        if len(returns) < self.evaluation.episodes:
            return False
        if not self.pending_tasks():
            self._close()
        return True

    def abandon(self, reason: str) -> None:
        """Close the open round now with the episodes it has (``"complete": false`` and ``reason``)."""
        if self._round is not None:
            self._close(reason)

    def _close(self, reason: str = "") -> None:
        rnd, m = self._round, self.evaluation.episodes if self.evaluation else 0
        assert rnd is not None
        rets = rnd["returns"]
        entry = {
            "step": rnd["step"],
            "tasks": {x: sum(r) / len(r) for x, r in rets.items() if r},
            "success": {x: sum(s) / len(s) for x, s in rnd["success"].items() if s},
            "episodes": {x: len(r) for x, r in rets.items()},
            "complete": all(len(r) >= m for r in rets.values()),
        }
        if not entry["complete"]:
            entry["reason"] = reason or "closed before every task had its episodes"
        self.history.append(entry)
        self._round = None

    def final_done(self, total_steps: int) -> bool:
        """No round is open and the final evaluation (if one is configured) has run."""
        if self._round is not None:
            return False
        ev = self.evaluation
        if ev is None or not ev.at_end:
            return True
        return self.last_step is not None and self.last_step >= total_steps

    def state_dict(self) -> dict[str, Any]:
        """The open round, the history and the last round's step as plain data."""
        rnd = self._round
        return {
            "round": None if rnd is None else {"step": rnd["step"],
                                               "returns": {k: list(v) for k, v in rnd["returns"].items()},
                                               "success": {k: list(v) for k, v in rnd["success"].items()}},
            "history": [dict(h, tasks=dict(h["tasks"]), success=dict(h["success"]), episodes=dict(h["episodes"]))
                        for h in self.history],
            "last_eval_step": self.last_step,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`state_dict` output."""
        rnd = state["round"]
        self._round = None if rnd is None else {
            "step": int(rnd["step"]), "returns": {k: [float(x) for x in v] for k, v in rnd["returns"].items()},
            "success": {k: [bool(x) for x in v] for k, v in rnd["success"].items()}}
        self.history = [dict(h, tasks=dict(h["tasks"]), success=dict(h["success"]), episodes=dict(h["episodes"]))
                        for h in state["history"]]
        self.last_step = state["last_eval_step"]
