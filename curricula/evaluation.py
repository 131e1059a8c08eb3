"""Evaluation rounds: the one piece of curriculum state.

A round opens when an evaluation is due (:meth:`EvaluationRounds.begin`) and asks for ``m`` episodes per
task: ``final_episodes`` in the final round (the one at the end of the budget, whose returns are the final
rewards), ``episodes`` in every other. Episodes come in two modes, *sampled* (actions drawn from the
policy) and *greedy* (argmax / the mean): the primary mode is greedy when ``greedy`` is set, else sampled,
and it is what the history's ``tasks`` (and so R_final) reads; with ``both_modes`` the round also collects
``m`` episodes per task in the other mode, and a task is pending until both modes have theirs.

Episodes are counted from the evaluating actors (:meth:`EvaluationRounds.record`); the round closes into
``history`` when every task has them, or when the learner gives up on it (:meth:`EvaluationRounds.abandon`:
no actor could run it). When the next round is due while one is still open (training outran the
evaluators), ``overdue: wait`` (the default) queues the due round and marks the open one *overdue*: the
learner then gives every actor to the open round, so training pauses until it completes, and the queued
round opens as it closes (a round due while another is queued takes the queued one's place; the one it
replaces is recorded with no episodes). ``overdue: close`` closes the open round with the episodes it
has. An incomplete round's entry says ``"complete": false`` and why (``"reason"``). A history entry is ``{"step", "mode", "final", "tasks":
{task: mean}, "success": {task: rate}, "episodes": {task: n}, "stderr": {task: se}, "complete"}`` (se:
the sample standard deviation, ddof 1, over sqrt(n); tasks with n < 2 have none), and with both modes
``"other_mode": {"mode", "tasks", "success", "episodes", "stderr"}`` of the other mode. The state is plain
data (:meth:`EvaluationRounds.state_dict`) so a resumed run continues the round it was in; state saved
before the second mode and the final round's count existed loads too.
"""
from __future__ import annotations

import copy
import math
from typing import Any, Mapping, Optional, Sequence

from curricula.schema import EvaluationConfig


def mode_name(greedy: bool) -> str:
    """``"greedy"`` or ``"sampled"``: the name of an evaluation mode in the history and the results."""
    return "greedy" if greedy else "sampled"


def standard_error(values: Sequence[float]) -> Optional[float]:
    """The standard error of the mean: sample standard deviation (ddof 1) / sqrt(n); None for n < 2."""
    n = len(values)
    if n < 2:
        return None
    mean = sum(values) / n
    return math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1)) / math.sqrt(n)


def _summary(returns: Mapping[str, Sequence[float]], success: Mapping[str, Sequence[bool]]) -> dict[str, Any]:
    ses = {x: standard_error(r) for x, r in returns.items()}
    return {"tasks": {x: sum(r) / len(r) for x, r in returns.items() if r},
            "success": {x: sum(s) / len(s) for x, s in success.items() if s},
            "episodes": {x: len(r) for x, r in returns.items()},
            "stderr": {x: se for x, se in ses.items() if se is not None}}


def _side(labels: Sequence[str]) -> dict[str, dict[str, list]]:
    return {"returns": {x: [] for x in labels}, "success": {x: [] for x in labels}}


class EvaluationRounds:
    """The open evaluation round (if any), the history of closed ones, and the last round's step."""

    def __init__(self, evaluation: Optional[EvaluationConfig], labels: Sequence[str]) -> None:
        self.evaluation = evaluation if evaluation is not None and evaluation.enabled else None
        self.labels = list(labels)
        self.history: list[dict[str, Any]] = []
        self._round: Optional[dict[str, Any]] = None
        self._queued: Optional[tuple[int, bool]] = None  # (step, final) of the round due next (overdue: wait)
        self._skipped: list[dict[str, Any]] = []  # entries of queued rounds replaced before they opened
        self.last_step: Optional[int] = None
        # per task, the longest evaluation episode (env steps) of the latest round that played one: what an
        # evaluation job of the task costs, for dealing a round's tasks to several evaluators
        self.longest: dict[str, int] = {}
        self._longest_round: dict[str, Optional[int]] = {}  # task -> the round step its `longest` is from

    @property
    def both(self) -> bool:
        """Whether rounds collect the other mode's episodes too."""
        return self.evaluation is not None and bool(self.evaluation.both_modes)

    def episodes_for(self, final: bool) -> int:
        """Episodes per task (per mode) a round asks for: ``final_episodes`` in the final round."""
        if self.evaluation is None:
            return 0
        return int(self.evaluation.final_episodes if final else self.evaluation.episodes)

    def begin(self, at_step: int, final: bool = False) -> None:
        """Open the evaluation round of ``at_step`` (closing any open one); ``final``: the round at the end
        of the budget (it asks for ``final_episodes``)."""
        if self._round is not None:
            if self.evaluation is not None and self.evaluation.overdue == "wait":
                if self._queued is not None:
                    self._skipped.append(self._empty_entry(*self._queued, "a later evaluation was due before "
                                                           "this one could start"))
                self._queued = (int(at_step), bool(final))
                return
            self._close("the next evaluation was due before this one completed")
        self._open(int(at_step), bool(final))

    def _new_round(self, at_step: int, final: bool) -> dict[str, Any]:
        return {"step": at_step, "final": final, "episodes": self.episodes_for(final),
                **_side(self.labels), "other": _side(self.labels) if self.both else None, "versions": {}}

    def _open(self, at_step: int, final: bool) -> None:
        self._round = self._new_round(at_step, final)
        self.last_step = at_step

    @property
    def overdue(self) -> bool:
        """Whether the next round is due and waits for the open one (``overdue: wait``): every actor
        should evaluate the open round now."""
        return self._queued is not None

    @property
    def round_step(self) -> Optional[int]:
        """The step of the open round (it identifies the round's episodes), or None."""
        return None if self._round is None else int(self._round["step"])

    @property
    def round_episodes(self) -> Optional[int]:
        """Episodes per task (per mode) the open round asks for, or None when no round is open."""
        return None if self._round is None else int(self._round["episodes"])

    def pending(self) -> bool:
        """Whether a round is open."""
        return self._round is not None

    def _task_pending(self, task: str, rnd: Optional[Mapping[str, Any]] = None) -> bool:
        rnd = self._round if rnd is None else rnd
        assert rnd is not None
        m = rnd["episodes"]
        return len(rnd["returns"][task]) < m or (rnd["other"] is not None and len(rnd["other"]["returns"][task]) < m)

    def pending_tasks(self) -> list[str]:
        """Tasks of the open round that still need episodes (in either mode), in task-list order."""
        if self._round is None or self.evaluation is None:
            return []
        return [x for x in self._round["returns"] if self._task_pending(x)]

    def record(self, task: str, episode_return: float, success: Optional[bool] = None,
               greedy: Optional[bool] = None, version: Optional[int] = None, length: Optional[int] = None) -> bool:
        """Count one finished evaluation episode; True when the set of pending tasks changed.

        ``greedy``: the mode the episode was played in (None: the primary mode); ``version``: the policy
        version that played it (the round reports each task's lowest and highest); ``length``: its env
        steps (:attr:`longest`). Episodes beyond the round's count per task and mode, of the other mode
        without ``both_modes``, of unknown tasks, or with no round open are ignored. The round closes (into
        ``history``) when every task has its episodes.
        """
        rnd, ev = self._round, self.evaluation
        if rnd is None or ev is None or task not in rnd["returns"]:
            return False
        if length is not None:
            same = self._longest_round.get(task) == rnd["step"]
            self.longest[task] = max(int(length), self.longest.get(task, 0)) if same else int(length)
            self._longest_round[task] = rnd["step"]
        side = rnd if greedy is None or bool(greedy) == bool(ev.greedy) else rnd["other"]
        if side is None or len(side["returns"][task]) >= rnd["episodes"]:
            return False
        was_pending = self._task_pending(task)
        side["returns"][task].append(float(episode_return))
        if version is not None:
            lo, hi = rnd["versions"].get(task, (int(version), int(version)))
            rnd["versions"][task] = [min(lo, int(version)), max(hi, int(version))]
        if success is not None:
            side["success"][task].append(bool(success))
        if self._task_pending(task) or not was_pending:
            return False
        if not self.pending_tasks():
            self._close()
        return True

    def abandon(self, reason: str) -> None:
        """Close the open round now with the episodes it has (``"complete": false`` and ``reason``)."""
        if self._round is not None:
            self._close(reason)

    def _entry(self, rnd: Mapping[str, Any], reason: str) -> dict[str, Any]:
        assert self.evaluation is not None
        primary = bool(self.evaluation.greedy)
        complete = not any(self._task_pending(x, rnd) for x in rnd["returns"])
        entry = {"step": rnd["step"], "mode": mode_name(primary), "final": rnd["final"],
                 **_summary(rnd["returns"], rnd["success"]), "complete": complete}
        if rnd["other"] is not None:
            entry["other_mode"] = {"mode": mode_name(not primary),
                                   **_summary(rnd["other"]["returns"], rnd["other"]["success"])}
        if rnd.get("versions"):  # the policy versions that played each task's episodes: [lowest, highest]
            entry["policy_versions"] = {k: list(v) for k, v in rnd["versions"].items()}
        if not complete:
            entry["reason"] = reason or "closed before every task had its episodes"
        return entry

    def _empty_entry(self, step: int, final: bool, reason: str) -> dict[str, Any]:
        return self._entry(self._new_round(step, final), reason)

    def _close(self, reason: str = "") -> None:
        """Close the open round into the history (then the replaced and the queued rounds: one opens)."""
        assert self._round is not None
        self.history.append(self._entry(self._round, reason))
        self.history.extend(self._skipped)
        self._round, self._skipped = None, []
        if self._queued is not None:
            step, final = self._queued
            self._queued = None
            self._open(step, final)

    def final_done(self, total_steps: int) -> bool:
        """No round is open and the final evaluation (if one is configured) has run."""
        if self._round is not None:
            return False
        ev = self.evaluation
        if ev is None or not ev.at_end:
            return True
        return self.last_step is not None and self.last_step >= total_steps

    def state_dict(self) -> dict[str, Any]:
        """The open round (both modes), the queued one, the history and the last round's step as plain data."""
        return {"round": copy.deepcopy(self._round), "history": copy.deepcopy(self.history),
                "last_eval_step": self.last_step,
                "queued": list(self._queued) if self._queued is not None else None,
                "skipped": copy.deepcopy(self._skipped)}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`state_dict` output (also that of the versions before ``final_episodes`` and
        ``both_modes``: their round asks for ``episodes`` and, with ``both_modes`` on, collects the other
        mode from none)."""
        rnd = state["round"]

        def side(d: Mapping[str, Any]) -> dict[str, dict[str, list]]:
            out = _side(self.labels)
            out["returns"].update({k: [float(x) for x in v] for k, v in d["returns"].items()})
            out["success"].update({k: [bool(x) for x in v] for k, v in d["success"].items()})
            return out

        if rnd is None:
            self._round = None
        else:
            final = bool(rnd.get("final", False))
            other = rnd.get("other")
            self._round = {"step": int(rnd["step"]), "final": final,
                           "episodes": int(rnd.get("episodes") or self.episodes_for(final)), **side(rnd),
                           "other": (side(other) if other is not None else _side(self.labels)) if self.both else None,
                           "versions": {k: [int(x) for x in v] for k, v in (rnd.get("versions") or {}).items()}}
        self.history = copy.deepcopy([dict(h) for h in state["history"]])
        self.last_step = state["last_eval_step"]
        queued = state.get("queued")  # absent in state saved before `overdue`
        self._queued = (int(queued[0]), bool(queued[1])) if queued is not None and self._round is not None else None
        self._skipped = copy.deepcopy([dict(h) for h in state.get("skipped") or []])
