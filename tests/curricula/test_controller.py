"""The curriculum controller under a fake step clock: transitions, shares, evaluation, EWC gate, resume."""
from __future__ import annotations

import json
import random
from collections import Counter
from typing import Any

import pytest

from curricula.controller import (Assignment, Controller, EvalDue, StageStart, TaskBoundary, apportion)
from curricula.loader import parse_config
from curricula.schema import GROW_DEFAULTS, RunConfig

THREE = """tasks:
  - {id: MiniHack-Room-Random-5x5-v0, name: A, type: room}
  - {id: MiniHack-Corridor-R2-v0, name: B, type: corridor}
  - {id: MiniHack-HideNSeek-v0, name: C, type: hide}
"""


def sequential(extra: str = "", spt: int = 100, cycles: int = 2) -> RunConfig:
    return parse_config(THREE + f"curriculum:\n  steps_per_task: {spt}\n  cycles: {cycles}\n" + extra)


STAGED = """tasks:
  - {id: dpnet/Go1-Flat-v0, name: Flat, type: walking}
  - {id: dpnet/Go1-Slope-v0, name: Slope, type: walking}
  - {id: dpnet/Go1-Gap-v0, name: Gap, type: parkour}
  - {id: dpnet/Go1-Climb-v0, name: Climb, type: parkour}
optimizer: {lr: 0.001, weight_decay: 0.0}
model: {arch: dpnet-mlp, hidden: [8, 8], span: 0, backbone_gating: false}
curriculum:
  smoothness: {weight: 0.2, epsilon: 0.25}
  regularizer: {kind: ewc, lambda_: 5, min_task_steps: 0}
  stages:
    - name: walk
      steps: 1000
      tasks: [{task: Flat}, {task: Slope}]
    - name: parkour-a
      steps: 2000
      role: compositional
      regularize: true
      weight_decay: 0.01
      lr: 0.0005
      grow: dpnet
      grow_model: {span: 2}
      tasks: [{task: Flat, share: 4}, {task: Slope, share: 4}, {task: Gap, share: 12}]
    - name: parkour-b
      steps: 1500
      role: compositional
      smoothness_weight: 0.07
      regularize: true
      tasks: [{task: Flat, share: 2}, {task: Slope, share: 2}, {task: Gap, share: 3}, {task: Climb, share: 3}]
"""


def staged(text: str = STAGED) -> RunConfig:
    return parse_config(text)


def clock(ctl: Controller, increments: list[int] | int, total: int | None = None) -> list[Any]:
    """Drive ``advance`` like the learner: from step 0 (``advance(-1, 0)``) in the given increments."""
    total = ctl.total_steps if total is None else total
    events = list(ctl.advance(-1, 0))
    step, k = 0, 0
    while step < total:
        inc = increments if isinstance(increments, int) else increments[k % len(increments)]
        events += ctl.advance(step, step + inc)
        step += inc
        k += 1
    return events


# -- sequential ------------------------------------------------------------------------------------

def test_sequential_positions_and_cycles() -> None:
    ctl = Controller(sequential())
    assert ctl.total_steps == 600 and [t.label for t in ctl.sequence] == ["A", "B", "C"] * 2
    assert ctl.steps_per_task == 100 and [t.label for t in ctl.order] == ["A", "B", "C"]
    for step, (index, cycle, task, task_steps) in {0: (0, 0, "A", 0), 99: (0, 0, "A", 99), 100: (1, 0, "B", 0),
                                                   299: (2, 0, "C", 99), 300: (3, 1, "A", 0),
                                                   599: (5, 1, "C", 99)}.items():
        pos = ctl.position(step)
        assert (pos.index, pos.cycle, pos.task.label, pos.task_steps, pos.done) == (index, cycle, task, task_steps,
                                                                                    False)
        assert pos.tasks == frozenset({task}) == ctl.active_tasks(step) and pos.stage is None
    assert ctl.position(600).done and ctl.position(600).task.label == "C"
    assert ctl.task_schedule() == {"A": [(0, 100), (300, 400)], "B": [(100, 200), (400, 500)],
                                   "C": [(200, 300), (500, 600)]}


def test_sequential_per_task_steps_override() -> None:
    cfg = parse_config(THREE.replace("name: B,", "name: B, steps: 250,") + "curriculum: {steps_per_task: 100}\n")
    ctl = Controller(cfg)
    assert [(s.name, s.start, s.end) for s in ctl.segments] == [("A", 0, 100), ("B", 100, 350), ("C", 350, 450)]
    assert ctl.position(349).task.label == "B" and ctl.position(350).task.label == "C"


def test_boundaries_exactly_at_task_ends_also_in_one_jump() -> None:
    ctl = Controller(sequential())
    assert ctl.boundaries(0, 99) == [] and ctl.boundaries(100, 199) == []
    (b,) = ctl.boundaries(99, 100)
    assert (b.at_step, b.finished, b.started, b.index) == (100, ("A",), ("B",), 0)
    jump = ctl.boundaries(50, 350)
    assert [(x.at_step, x.finished, x.started) for x in jump] == [(100, ("A",), ("B",)), (200, ("B",), ("C",)),
                                                                  (300, ("C",), ("A",))]
    (last,) = ctl.boundaries(590, 10_000)
    assert (last.at_step, last.finished, last.started) == (600, ("C",), ())
    assert ctl.boundaries(600, 700) == []


def test_ewc_snapshots_are_taken_at_exactly_the_task_boundaries() -> None:
    cfg = sequential("  regularizer: {kind: ewc, fisher_samples: 7}\n")
    ctl = Controller(cfg)
    snapshots = [(e.at_step, e.finished, e.regularizer.fisher_samples)
                 for e in clock(ctl, [33, 70, 1, 150]) if isinstance(e, TaskBoundary) and e.snapshot]
    assert snapshots == [(100, ("A",), 7), (200, ("B",), 7), (300, ("C",), 7), (400, ("A",), 7), (500, ("B",), 7)]
    # no regulariser: boundaries, but nothing to snapshot
    plain = Controller(sequential())
    assert [e.snapshot for e in clock(plain, 100) if isinstance(e, TaskBoundary)] == [False] * 6


def test_sequential_curriculum_has_no_stage_events_and_global_settings() -> None:
    cfg = sequential("  smoothness: {weight: 0.3}\n  regularizer: {kind: ewc, lambda_: 2}\n")
    ctl = Controller(cfg)
    assert not any(isinstance(e, StageStart) for e in clock(ctl, 40))
    s = ctl.stage_settings(250)
    assert (s.stage, s.name, s.smoothness_weight, s.regularizer.lambda_, s.lr) == (None, "C", 0.3, 2.0, cfg.optimizer.lr)
    assert ctl.model_config(599) == cfg.model


def test_describe_keeps_the_old_keys() -> None:
    d = Controller(sequential()).describe(150)
    assert d["curriculum/task_index"] == 1 and d["curriculum/cycle"] == 0 and d["curriculum/task"] == "B"
    assert d["curriculum/progress"] == pytest.approx(0.25) and d["curriculum/task_progress"] == pytest.approx(0.5)


# -- staged ----------------------------------------------------------------------------------------

def test_stage_transitions_and_growth_only_where_asked() -> None:
    ctl = Controller(staged())
    assert ctl.total_steps == 4500 and ctl.staged and ctl.sequence == []
    assert [t.label for t in ctl.order] == ["Flat", "Slope", "Gap", "Climb"]
    events = clock(ctl, [300, 7, 999])
    starts = [e for e in events if isinstance(e, StageStart)]
    assert [(e.at_step, e.stage, e.name) for e in starts] == [(0, 0, "walk"), (1000, 1, "parkour-a"),
                                                              (3000, 2, "parkour-b")]
    assert [e.grow for e in starts] == [None, {**GROW_DEFAULTS, "span": 2}, None]
    bounds = [(e.at_step, e.finished, e.started) for e in events if isinstance(e, TaskBoundary)]
    assert bounds == [(1000, ("Flat", "Slope"), ("Flat", "Slope", "Gap")),
                      (3000, ("Flat", "Slope", "Gap"), ("Flat", "Slope", "Gap", "Climb")),
                      (4500, ("Flat", "Slope", "Gap", "Climb"), ())]
    pos = ctl.position(1500)
    assert (pos.stage, pos.stage_name, pos.task_steps, pos.tasks) == (1, "parkour-a", 500,
                                                                      frozenset({"Flat", "Slope", "Gap"}))
    assert ctl.active_tasks(999) == frozenset({"Flat", "Slope"})
    assert ctl.model_config(999)["span"] == 0
    assert ctl.model_config(1000)["span"] == 2 and ctl.model_config(1000)["backbone_gating"] is True


def test_at_one_step_the_snapshot_comes_before_growth() -> None:
    ctl = Controller(staged())
    kinds = [type(e).__name__ for e in ctl.events(999, 1000)]
    assert kinds == ["TaskBoundary", "StageStart"]
    b = ctl.events(999, 1000)[0]
    assert b.snapshot and b.regularizer.lambda_ == 5.0  # the next stage uses EWC
    assert not ctl.events(2999, 4500)[-1].snapshot  # the run's last boundary: nothing follows


def test_smoothness_weight_per_stage_with_epsilon() -> None:
    ctl = Controller(staged())
    atomic, comp, explicit = ctl.stage_settings(0), ctl.stage_settings(1000), ctl.stage_settings(3000)
    assert (atomic.role, atomic.smoothness_weight) == ("atomic", pytest.approx(0.2))
    assert (comp.role, comp.smoothness_weight) == ("compositional", pytest.approx(0.25 * 0.2))
    assert explicit.smoothness_weight == pytest.approx(0.07)  # smoothness_weight overrides the role
    assert all(a.smoothness_weight == pytest.approx(0.05) for a in ctl.assign(1500, ["x", "y"]).values())


def test_stage_settings_overrides() -> None:
    ctl = Controller(staged())
    s0, s1, s2 = ctl.stage_settings(500), ctl.stage_settings(2999), ctl.stage_settings(3000)
    assert (s0.regularizer, s0.weight_decay, s0.lr) == (None, 0.0, 0.001)
    assert (s1.regularizer.lambda_, s1.weight_decay, s1.lr) == (5.0, 0.01, 0.0005)
    assert (s2.regularizer.lambda_, s2.weight_decay, s2.lr) == (5.0, 0.0, 0.001)
    assert (s0.name, s1.name, s2.name) == ("walk", "parkour-a", "parkour-b")


# -- shares -> actors ------------------------------------------------------------------------------

@pytest.mark.parametrize("shares,n,expected", [
    ([4, 4, 4, 9, 9], 30, [4, 4, 4, 9, 9]),
    ([4, 4, 4, 9, 9], 16, [2, 2, 2, 5, 5]),
    ([4, 4, 4, 9, 9], 17, [3, 2, 2, 5, 5]),
    ([4, 4, 4, 9, 9], 5, [1, 1, 1, 1, 1]),
    ([4, 4, 4, 9, 9], 3, [1, 0, 0, 1, 1]),  # fewer actors than tasks: the largest shares
    ([4, 4, 4, 4.5, 4.5, 4.5, 4.5], 30, [4, 4, 4, 5, 5, 4, 4]),
    ([1, 100], 2, [1, 1]),  # at least one actor each when actors >= tasks
    ([1, 1, 100], 4, [1, 1, 2]),
    ([0.5, 0.5], 3, [2, 1]),  # a tie goes to the earlier task
    ([1.0], 0, [0]),
])
def test_apportion(shares: list[float], n: int, expected: list[int]) -> None:
    assert apportion(shares, n) == expected


def test_apportion_properties_on_random_shares() -> None:
    rng = random.Random(0)
    for _ in range(300):
        k = rng.randint(1, 7)
        shares = [rng.choice([0.01, 0.1, 1.0, 3.3, 10.0]) * rng.random() + 1e-3 for _ in range(k)]
        n = rng.randint(0, 40)
        counts = apportion(shares, n)
        assert sum(counts) == n and min(counts) >= 0
        if n >= k:
            assert min(counts) >= 1
        quotas = [n * s / sum(shares) for s in shares]
        if quotas and min(quotas) >= 1:  # no forced minimum: Hamilton rounding, within 1 of every quota
            assert all(abs(c - q) < 1 for c, q in zip(counts, quotas))


def test_assign_uses_shares_and_is_deterministic() -> None:
    ctl = Controller(staged())
    names = [f"actor-{i:02d}" for i in range(10)]
    a = ctl.assign(1500, names)
    b = ctl.assign(1500, list(reversed(names)) + names[:2])  # order and repeats do not matter
    assert a == b and list(a) == sorted(names)
    assert Counter(x.task for x in a.values()) == {"Flat": 2, "Slope": 2, "Gap": 6}
    assert all(x.mode == "train" for x in a.values())
    # contiguous blocks in the stage's task order over the sorted names
    assert [a[n].task for n in sorted(names)] == ["Flat"] * 2 + ["Slope"] * 2 + ["Gap"] * 6
    assert Counter(x.task for x in ctl.assign(3500, names).values()) == {"Flat": 2, "Slope": 2, "Gap": 3, "Climb": 3}
    assert ctl.assign(0, []) == {}


def test_rebalancing_when_actors_join_and_leave_moves_few() -> None:
    ctl = Controller(staged())
    names = [f"a{i}" for i in range(10)]
    first = ctl.assign(1500, names)
    # one leaves: 9 actors -> Flat 2, Slope 2, Gap 5 (quotas 1.8, 1.8, 5.4); only Gap loses one
    fewer = ctl.assign(1500, [n for n in names if n != "a0"], current=first)
    assert Counter(x.task for x in fewer.values()) == {"Flat": 2, "Slope": 2, "Gap": 5}
    moved = [n for n in fewer if fewer[n] != first[n]]
    assert moved == ["a9"] and fewer["a9"].task == "Flat"
    # without the previous assignment, contiguous blocks move more actors
    blocks = ctl.assign(1500, [n for n in names if n != "a0"])
    assert len([n for n in blocks if blocks[n] != first[n]]) > 1
    # two join: 12 actors -> Flat 3, Slope 2, Gap 7 (quotas 2.4, 2.4, 7.2; the tie goes to the earlier task);
    # nobody already placed moves
    more = ctl.assign(1500, names + ["b0", "b1"], current=first)
    assert Counter(x.task for x in more.values()) == {"Flat": 3, "Slope": 2, "Gap": 7}
    assert all(more[n] == first[n] for n in names)
    # a new stage re-balances everyone by the new shares, keeping those whose task still has room
    nxt = ctl.assign(3000, names, current=first)
    assert Counter(x.task for x in nxt.values()) == {"Flat": 2, "Slope": 2, "Gap": 3, "Climb": 3}
    assert sum(nxt[n].task != first[n].task for n in names) == 3
    assert all(a.smoothness_weight == pytest.approx(0.07) for a in nxt.values())


# -- evaluation ------------------------------------------------------------------------------------

def eval_cfg(every: int | None = 100, episodes: int = 2, actors: int = 1, extra: str = "", spt: int = 100,
             cycles: int = 2, **flags: bool | int | str) -> RunConfig:
    ev = f"{{episodes: {episodes}, actors: {actors}, greedy: true"
    ev += f", every_steps: {every}" if every else ""
    ev += "".join(f", {k}: {str(v).lower()}" for k, v in flags.items()) + "}"
    return sequential(f"  evaluation: {ev}\n" + extra, spt=spt, cycles=cycles)


@pytest.mark.parametrize("increments", [1, 7, 100, 333, [250, 1, 49]])
def test_evaluation_due_exactly_every_n_steps(increments: Any) -> None:
    ctl = Controller(eval_cfg(every=100))
    due = [e.at_step for e in clock(ctl, increments) if isinstance(e, EvalDue)]
    assert due == [0, 100, 200, 300, 400, 500, 600]


def test_evaluation_start_end_flags_and_a_final_evaluation_off_the_grid() -> None:
    ctl = Controller(eval_cfg(every=250))
    assert [e.at_step for e in clock(ctl, 10) if isinstance(e, EvalDue)] == [0, 250, 500, 600]
    ctl = Controller(eval_cfg(every=250, at_start=False, at_end=False))
    assert [e.at_step for e in clock(ctl, 10) if isinstance(e, EvalDue)] == [250, 500]
    ctl = Controller(eval_cfg(every=None))
    assert [e.at_step for e in clock(ctl, 10) if isinstance(e, EvalDue)] == [0, 600]
    assert not any(isinstance(e, EvalDue) for e in clock(Controller(sequential()), 10))


def test_evaluation_round_assignment_and_history() -> None:
    ctl = Controller(eval_cfg(episodes=2, actors=2, both_modes=False, tasks_per_actor=1))  # one task a job
    names = ["n0", "n1", "n2", "n3"]
    assert ctl.advance(-1, 0)[-1] == EvalDue(0) and ctl.eval_pending()
    asg = ctl.assign(0, names)
    evaluators = {n: a for n, a in asg.items() if a.mode == "eval"}
    assert list(evaluators) == ["n0", "n1"]  # the first names evaluate, spread over the tasks
    assert [a.task for a in evaluators.values()] == ["A", "B"]
    assert all(a.greedy and a.smoothness_weight == 0.0 for a in evaluators.values())
    assert [asg[n] for n in ("n2", "n3")] == [Assignment("A", "train", 0.0)] * 2
    assert ctl.record_eval("A", 1.0, True) is False  # A still needs one more
    assert ctl.record_eval("A", 0.0, False) is True  # A done: re-assign
    assert ctl.record_eval("A", 5.0) is False  # beyond M: ignored
    assert ctl.record_eval("nope", 5.0) is False
    again = ctl.assign(10, names, current=asg)
    assert again["n1"] == asg["n1"] and again["n0"].task == "C"  # the keeper stays, the free one moves on
    ctl.record_eval("B", 2.0)
    ctl.record_eval("C", -1.0)
    ctl.record_eval("B", 4.0)
    assert ctl.record_eval("C", -3.0) is True and not ctl.eval_pending()
    assert ctl.history == [{"step": 0, "mode": "greedy", "final": False, "tasks": {"A": 0.5, "B": 3.0, "C": -2.0},
                            "success": {"A": 0.5}, "episodes": {"A": 2, "B": 2, "C": 2},
                            "stderr": {"A": 0.5, "B": 1.0, "C": 1.0}, "complete": True}]
    assert all(a.mode == "train" for a in ctl.assign(10, names).values())


def test_overdue_close_a_new_evaluation_closes_an_unfinished_one_and_jumps_record_skips() -> None:
    ctl = Controller(eval_cfg(episodes=2, both_modes=False, overdue="close"))
    ctl.advance(-1, 0)
    ctl.record_eval("A", 1.0)
    ctl.advance(0, 100)
    assert ctl.history[-1] == {"step": 0, "mode": "greedy", "final": False, "tasks": {"A": 1.0}, "success": {},
                               "episodes": {"A": 1, "B": 0, "C": 0}, "stderr": {}, "complete": False, "reason": "the next evaluation was due before this one completed"}
    ctl.advance(100, 350)  # 200 and 300 due in one jump: 100 closes empty, 200 skipped, 300 is open
    assert [h["step"] for h in ctl.history] == [0, 100, 200]
    assert ctl.history[-1]["tasks"] == {} and ctl.pending_eval_tasks() == ["A", "B", "C"]


def test_an_evaluator_takes_its_share_of_the_round_and_keeps_it_until_all_of_it_is_done() -> None:
    """Jobs of several tasks (tasks_per_actor null): the round's tasks dealt round-robin to the evaluators;
    a job stays as it is while any of its tasks is pending (the actor is part way through the others);
    an evaluator whose tasks are all done doubles a pending one; a limit caps the tasks of a job."""
    ctl = Controller(eval_cfg(episodes=1, actors=1, both_modes=False, final_episodes=1))
    ctl.advance(-1, 0)
    asg = ctl.assign(0, ["n0", "n1"])
    assert asg["n0"] == Assignment("A", "eval", 0.0, True, ("B", "C")) and asg["n1"].mode == "train"
    assert asg["n0"].tasks == ("A", "B", "C")
    ctl.record_eval("A", 1.0)
    ctl.record_eval("C", 1.0)
    assert ctl.assign(1, ["n0", "n1"], current=asg) == asg  # B is pending: the job is unchanged
    ctl.record_eval("B", 1.0)
    assert all(a.mode == "train" for a in ctl.assign(2, ["n0", "n1"], current=asg).values())
    clock(ctl, 100)  # the budget is spent: everyone evaluates the final round, each a share
    final = ctl.assign(600, ["p", "q"])
    assert final == {"p": Assignment("A", "eval", 0.0, True, ("C",)), "q": Assignment("B", "eval", 0.0, True)}
    ctl.record_eval("B", 0.5)
    again = ctl.assign(600, ["p", "q"], current=final)
    assert again["p"] == final["p"] and again["q"] == Assignment("A", "eval", 0.0, True)  # q doubles A
    assert ctl.assign(600, ["p", "q"], current=again) == again  # the double does not displace p's job
    ctl = Controller(eval_cfg(episodes=1, actors=1, both_modes=False, tasks_per_actor=2))
    ctl.advance(-1, 0)
    assert ctl.assign(0, ["n0", "n1"])["n0"] == Assignment("A", "eval", 0.0, True, ("B",))


def test_a_job_of_an_earlier_round_is_dealt_afresh() -> None:
    """A new round (here the final one, every actor evaluating) deals its tasks over all evaluators, though
    one of them still holds the whole of the previous round's job."""
    ctl = Controller(eval_cfg(episodes=1, actors=1, both_modes=False, overdue="close"))
    ctl.advance(-1, 0)
    first = ctl.assign(0, ["p", "q"])
    assert first["p"].tasks == ("A", "B", "C") and first["p"].round == 0
    clock(ctl, 100)  # rounds at 100 .. 500 close the earlier ones incomplete; the final round opens at 600
    final = ctl.assign(600, ["p", "q"], current=first)
    assert final == {"p": Assignment("A", "eval", 0.0, True, ("C",)), "q": Assignment("B", "eval", 0.0, True)}
    assert final["p"].round == final["q"].round == 600


def test_several_evaluators_get_the_round_dealt_by_the_longest_episodes_of_the_last_one() -> None:
    """The costliest task first, each to the evaluator with the least cost so far: the two long tasks go
    to different evaluators, and the cheap ones fill in beside the shorter of them."""
    ctl = Controller(eval_cfg(episodes=1, actors=2, both_modes=False, extra=""))
    ctl.advance(-1, 0)
    for task, length in (("A", 10), ("B", 900), ("C", 1000)):
        ctl.record_eval(task, 0.0, length=length)
    assert ctl.rounds.longest == {"A": 10, "B": 900, "C": 1000}
    clock(ctl, 100)
    jobs = ctl.assign(600, ["p", "q"])  # the final round: both evaluate
    assert jobs == {"p": Assignment("C", "eval", 0.0, True), "q": Assignment("A", "eval", 0.0, True, ("B",))}
    ctl.record_eval("A", 0.0, length=30)  # a new round: its own longest episode replaces the old one
    assert ctl.rounds.longest["A"] == 30


def test_single_actor_evaluates_and_after_the_budget_everyone_does() -> None:
    ctl = Controller(eval_cfg(episodes=1, actors=1, both_modes=False, final_episodes=1, overdue="close",
                              tasks_per_actor=1))
    ctl.advance(-1, 0)
    assert ctl.assign(0, ["solo"])["solo"].mode == "eval"  # training waits for the round
    clock(ctl, 100)
    assert ctl.position(600).done and ctl.eval_pending() and not ctl.finished(600)
    final = ctl.assign(600, ["p", "q", "r"])
    assert [a.mode for a in final.values()] == ["eval"] * 3 and [a.task for a in final.values()] == ["A", "B", "C"]
    for t in ("A", "B", "C"):
        ctl.record_eval(t, 0.5)
    assert ctl.finished(600) and ctl.history[-1]["step"] == 600


def test_overdue_wait_holds_training_until_the_open_round_completes() -> None:
    """The default: a round due while one is open queues; every actor finishes the open one, which
    closes complete, then the queued one opens and training resumes beside one evaluator."""
    ctl = Controller(eval_cfg(episodes=2, actors=1, both_modes=False))
    names = ["n0", "n1", "n2"]
    ctl.advance(-1, 0)
    ctl.record_eval("A", 1.0)
    assert [a.mode for a in ctl.assign(50, names).values()].count("train") == 2 and not ctl.rounds.overdue
    ctl.advance(50, 100)  # 100 is due while 0 still needs episodes
    assert ctl.eval_round_step == 0 and ctl.rounds.overdue and ctl.history == []
    assert ctl.describe(100)["curriculum/eval_overdue"] == 1
    held = ctl.assign(100, names)
    assert all(a.mode == "eval" for a in held.values()) and {a.task for a in held.values()} == {"A", "B", "C"}
    state = ctl.state_dict()  # a checkpoint taken while held resumes held
    back = Controller(eval_cfg(episodes=2, actors=1, both_modes=False))
    back.load_state_dict(json.loads(json.dumps(state)))
    assert back.rounds.overdue and back.eval_round_step == 0
    for c in (ctl, back):
        for t, x in (("A", 3.0), ("B", 0.0), ("B", 1.0), ("C", 2.0)):
            c.record_eval(t, x)
        assert c.eval_round_step == 0 and c.record_eval("C", 2.0) is True  # the last one closes round 0 ...
        assert c.history[-1] == {"step": 0, "mode": "greedy", "final": False,
                                 "tasks": {"A": 2.0, "B": 0.5, "C": 2.0}, "success": {},
                                 "episodes": {"A": 2, "B": 2, "C": 2},
                                 "stderr": {"A": 1.0, "B": 0.5, "C": 0.0}, "complete": True}
        assert c.eval_round_step == 100 and not c.rounds.overdue  # ... and opens the queued one
        assert [a.mode for a in c.assign(100, names).values()].count("train") == 2
    assert back.history == ctl.history

    # two rounds due while one is open: the later one waits, the one it replaced is recorded empty
    ctl.advance(100, 200)
    ctl.advance(200, 300)
    assert ctl.eval_round_step == 100 and ctl.rounds.overdue
    ctl.abandon_eval("test")  # giving up on the open round (no evaluator left) also releases the queue
    assert [h["step"] for h in ctl.history] == [0, 100, 200] and ctl.eval_round_step == 300
    assert ctl.history[-1]["tasks"] == {} and ctl.history[-1]["complete"] is False
    assert ctl.history[-1]["reason"] == "a later evaluation was due before this one could start"
    assert ctl.history[-2]["reason"] == "test"


def test_finished_without_evaluation_is_the_budget() -> None:
    ctl = Controller(sequential())
    assert not ctl.finished(599) and ctl.finished(600)


# -- regulariser gate ------------------------------------------------------------------------------

def test_min_task_steps_total_scope_is_off_in_cycle_one_on_in_cycle_two() -> None:
    """Table S1's setting: min_task_steps = steps_per_task, counted over the run (CORA)."""
    ctl = Controller(sequential("  regularizer: {kind: ewc, min_task_steps: 100, min_task_steps_scope: total}\n"))
    assert not any(ctl.regularizer_active(s) for s in range(0, 300))
    assert all(ctl.regularizer_active(s) for s in range(300, 600))
    assert not ctl.regularizer_active(600)


def test_min_task_steps_visit_scope_and_zero() -> None:
    ctl = Controller(sequential("  regularizer: {kind: ewc, min_task_steps: 30, min_task_steps_scope: visit}\n"))
    assert not any(ctl.regularizer_active(s) for s in range(0, 130))  # first task: no snapshot yet
    assert ctl.regularizer_active(130) and ctl.regularizer_active(199)
    assert not ctl.regularizer_active(300 + 29) and ctl.regularizer_active(300 + 30)
    assert ctl.regularizer_active(150, task_steps=0) is False and ctl.regularizer_active(110, task_steps=30)
    zero = Controller(sequential("  regularizer: {kind: ewc}\n"))
    assert not zero.regularizer_active(99) and zero.regularizer_active(100)


def test_regularizer_only_in_stages_that_ask() -> None:
    ctl = Controller(staged())
    assert not any(ctl.regularizer_active(s) for s in (0, 500, 999))
    assert all(ctl.regularizer_active(s) for s in (1000, 2000, 3000, 4499))
    gated = Controller(staged(STAGED.replace("min_task_steps: 0", "min_task_steps: 100, min_task_steps_scope: total")))
    assert not gated.regularizer_active(1099) and gated.regularizer_active(1100)
    assert not gated.regularizer_active(3099) and gated.regularizer_active(3100)  # a stage is its own "task"


# -- resume ----------------------------------------------------------------------------------------

def test_state_dict_round_trip_mid_run_continues_exactly() -> None:
    cfg = eval_cfg(episodes=3, actors=2)
    names = ["a", "b", "c"]

    def drive(ctl: Controller, start: int, stop: int, log: list) -> None:
        step = start
        while step < stop:
            nxt = min(stop, step + 37)
            for e in ctl.advance(step, nxt):
                log.append(e)
            asg = ctl.assign(nxt, names)
            for n, a in asg.items():
                if a.mode == "eval":
                    ctl.record_eval(a.task, float(nxt % 11), nxt % 2 == 0)
            log.append(tuple(sorted((n, a.task, a.mode) for n, a in asg.items())))
            step = nxt

    ref = Controller(cfg)
    ref.advance(-1, 0)
    ref_log: list = []
    drive(ref, 0, 600, ref_log)

    first = Controller(cfg)
    first.advance(-1, 0)
    log: list = []
    drive(first, 0, 222, log)  # stops in the middle of an evaluation round
    assert first.eval_pending()
    state = json.loads(json.dumps(first.state_dict()))  # plain data
    resumed = Controller(cfg)
    resumed.load_state_dict(state)
    drive(resumed, 222, 600, log)
    assert log == ref_log and resumed.history == ref.history and resumed.finished(600) == ref.finished(600)
    with pytest.raises(ValueError, match="different curriculum schedule"):
        Controller(eval_cfg(spt=50)).load_state_dict(state)
    with pytest.raises(ValueError, match="format_version"):
        resumed.load_state_dict({**state, "format_version": 99})
