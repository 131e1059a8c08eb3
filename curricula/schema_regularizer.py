"""The continual-learning regulariser block of a run configuration (``curriculum.regularizer`` and a
stage's ``regularizer``); part of :mod:`curricula.schema`, which re-exports it."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from curricula.limits import MAX_STEPS, MAX_WEIGHT
from curricula.validate import setting as _f


@dataclass(frozen=True)
class RegularizerConfig:
    """The continual-learning regulariser: EWC (Kirkpatrick et al. 2017), optionally online (Schwarz et
    al. 2018). The penalty is ``lambda_ / 2 * sum_snapshots sum_i F_i (theta_i - theta*_i)^2``
    (``learner.algo.ewc.ewc_penalty``); a snapshot (Fisher, theta*) is taken at every task boundary.

    A block must say its ``kind``; no block (or ``kind: none``) means no regulariser.

    ``min_task_steps`` (Table S1 "EWC, min. task steps", CORA's ``ewc_per_task_min_frames``): the
    penalty applies only while the task being trained now has trained at least this many steps,
    counted as ``min_task_steps_scope`` says:

    - ``total`` (CORA's semantics): all steps this task has trained in the run so far, earlier cycles
      included. With 1e6 steps per task and a 1e6 minimum (Table S1) the penalty is OFF for the whole
      first cycle (no task ever reaches 1e6 before its visit ends) and ON for the whole second cycle;
    - ``visit``: steps since the current visit of the task began (the penalty is off for the first
      ``min_task_steps`` of every visit).

    In a staged curriculum the "task" is the stage (its tasks train together, and stages are not
    repeated, so both scopes count the steps since the stage began). ``0`` applies the penalty from
    the first step after the first snapshot.
    """

    kind: Literal["none", "ewc"] = field(metadata={"doc": "ewc, or none (no regulariser)"})
    lambda_: float = _f(100.0, "EWC lambda: weight of the penalty against the loss (its scale depends on "
                               "loss.reduction: sum over T and B, as in Table S1's IMPALA, or mean)", min=0.0,
                       max=MAX_WEIGHT)
    fisher_samples: int = _f(100, "states from the finished task's recent data used to estimate the "
                                  "diagonal Fisher at each snapshot", min=1, max=1_000_000)
    fisher_estimator: Literal["expected", "sampled"] = _f(
        "expected", "expected: exact E_a~pi over the actions; sampled: one action a~pi per state")
    normalize_fisher: bool = _f(False, "normalise each snapshot's Fisher (Table S1: no)")
    normalize_method: Literal["norm", "max"] = _f(
        "norm", "with normalize_fisher: norm divides each tensor by its L2 norm (CORA), max by the global max")
    online: bool = _f(False, "online EWC: one running snapshot, older Fisher decayed by online_decay")
    online_decay: float = _f(1.0, "online EWC's gamma in [0, 1] (only with online: true)", min=0.0, max=1.0)
    min_task_steps: int = _f(0, "the penalty applies once the task trained now has trained at least this "
                                "many steps, counted per min_task_steps_scope (see RegularizerConfig)", min=0,
                         max=MAX_STEPS)
    min_task_steps_scope: Literal["total", "visit"] = _f(
        "total", "total: the task's steps over the whole run, earlier cycles included (CORA); visit: steps "
                 "since the current visit of the task began")

    def validate(self) -> None:
        """Cross-field checks."""
        if self.kind == "none" and self != RegularizerConfig("none"):
            raise ValueError("kind: 'none' means no regulariser; set kind: ewc to use these settings")
        if not self.online and self.online_decay != 1.0:
            raise ValueError(f"online_decay: only used with online: true, got {self.online_decay!r}")

    @property
    def enabled(self) -> bool:
        """Whether this block asks for a regulariser."""
        return self.kind != "none"
