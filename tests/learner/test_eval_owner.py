"""Two actors evaluating one task: only the task's owner's episodes count, so a round does not take the
first episodes to arrive (the short ones) from whichever evaluator finishes them first."""
from __future__ import annotations

import torch

from curricula.loader import parse_config
from learner.run.evaluators import EvaluatorWatch
from learner.run.state import Run
from protocol.episodes import EpisodeStat, EvalReport

CONFIG = """
name: owner
seed: 2
tasks:
  - {id: MiniHack-Room-Random-5x5-v0, name: room}
env: {observation: glyph-crop}
actors: {envs_per_actor: 2, unroll_length: 4}
model: {arch: cnn, channels: [4], hidden: [8]}
curriculum:
  steps_per_task: 1000
  evaluation: {episodes: 3, every_steps: 500, actors: 2, both_modes: false}
"""


def _report(run: Run, step: int, successes: list[bool]) -> EvalReport:
    eps = tuple(EpisodeStat("room", 1.0 if s else -1.0, 5 if s else 50, s, "eval") for s in successes)
    return EvalReport(run.run_id, step, "room", eps)


def test_only_the_owners_episodes_count() -> None:
    run = Run("r1", parse_config(CONFIG), None, torch.device("cpu"))
    run.controller.begin_eval(500)
    jobs = run.reassign(["a0", "a1", "a2"])  # two evaluators (evaluation.actors), one trains
    assert sorted(n for n, j in jobs.items() if j.mode == "eval") == ["a0", "a1"]
    assert run.evaluators.owner == {"room": "a0"}
    # a1 finishes three short successes first: not counted, the round stays open
    assert run.record_eval(_report(run, 500, [True, True, True]), "a1") == (False, False)
    assert run.controller.eval_pending()
    assert run.record_eval(_report(run, 500, [False, True]), "a0") == (False, False)
    assert run.record_eval(_report(run, 500, [False]), "a0") == (True, True)  # the owner's plan closes it
    h = run.controller.history[-1]
    assert h["episodes"] == {"room": 3} and abs(h["success"]["room"] - 1 / 3) < 1e-12


def test_ownership_is_kept_while_the_owner_evaluates_and_moves_when_it_leaves() -> None:
    from curricula.allocation import ActorJob

    def Job(task: str, mode: str = "eval", *also: str) -> ActorJob:
        return ActorJob(task, mode, also=tuple(also))

    w = EvaluatorWatch(60.0)
    w.jobs(100, {"b": Job("T"), "c": Job("U")}, 0.0)
    assert w.owner == {"T": "b", "U": "c"}
    w.jobs(100, {"a": Job("T"), "b": Job("T"), "c": Job("U")}, 1.0)  # "a" joins T: "b" keeps it
    assert w.owner["T"] == "b" and w.counts("b", "T") and not w.counts("a", "T")
    w.jobs(100, {"a": Job("T"), "b": Job("T", "train"), "c": Job("U")}, 2.0)  # "b" leaves T
    assert w.owner["T"] == "a" and w.counts("a", "T")
    assert w.counts("anyone", "V")  # a task nobody was assigned: no owner, everything counts
    w.jobs(200, {"c": Job("T")}, 3.0)  # a new round: owners start afresh
    assert w.owner == {"T": "c"}
    # a job of several tasks owns each of them that nobody owns yet
    w.jobs(300, {"b": Job("U", "eval", "V"), "c": Job("T")}, 4.0)
    assert w.owner == {"T": "c", "U": "b", "V": "b"}
    w.jobs(300, {"a": Job("V"), "b": Job("U", "eval", "V"), "c": Job("T", "eval", "W")}, 5.0)
    assert w.owner == {"T": "c", "U": "b", "V": "b", "W": "c"} and not w.counts("a", "V")
    w.jobs(300, {"a": Job("V"), "b": Job("U", "train"), "c": Job("T", "eval", "W")}, 6.0)  # "b" leaves
    assert w.owner["V"] == "a" and w.counts("a", "V")
