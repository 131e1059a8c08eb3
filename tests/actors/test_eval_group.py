"""An evaluation job of several tasks (actors.eval_group) plays exactly the episodes each task plays when it is
evaluated alone: real MiniHack tasks with different action sets (per-row legal-action masks), episodes of
different lengths (a task leaves the batch when its plan is done), feed-forward and recurrent cores (the
rows of the core state follow the tasks that stay)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from actors.actor import Actor
from actors.eval_group import EvalGroup, make_task
from curricula.allocation import ActorJob
from curricula.loader import parse_config
from learner.run.state import Run
from protocol.assignment import TaskAssignment
from protocol.cputime import ACTOR_COMPONENTS, CpuLedger
from protocol.episodes import EvalReport

CONFIG = """
name: evalgroup
seed: 3
tasks:
  - {id: MiniHack-Room-Random-5x5-v0, name: room, max_episode_steps: 9}
  - {id: MiniHack-Corridor-R2-v0, name: corridor, max_episode_steps: 40}
  - {id: MiniHack-Room-Dark-5x5-v0, name: dark}
env: {observation: glyph-crop, max_episode_steps: 25}
actors: {envs_per_actor: 4, unroll_length: 8}
model: {arch: cnn, channels: [8], hidden: [32]CORE}
curriculum:
  steps_per_task: 1000
  evaluation: {episodes: 3, greedy: true, both_modes: false, every_steps: 500}
"""


def _run(core: str) -> Run:
    run = Run("r1", parse_config(CONFIG.replace("CORE", core)), None, torch.device("cpu"))
    torch.manual_seed(0)
    with torch.no_grad():  # weights with a clear preference (a fresh head is near uniform: argmax near-ties)
        for p in run.model.parameters():
            p.mul_(3.0)
    while run.controller.eval_pending():
        run.controller.abandon_eval("the test opens its own round")
    run.controller.begin_eval(500)
    return run


def _open(run: Run, step: int) -> None:
    while run.controller.eval_pending():
        run.controller.abandon_eval("the test opens another round")
    run.controller.begin_eval(step)


def _play(run: Run, job: ActorJob, spares: dict | None = None, keep: bool = False
          ) -> dict[str, list[tuple[float, int, bool]]]:
    """Every counted episode of the job, per task: (return, length, success), in the order they ended
    (``spares``: play on these tasks' environments where they fit; ``keep``: leave the job's own in
    ``spares`` instead of closing them)."""
    asg = TaskAssignment.from_wire(run.payload(job).to_wire())  # what the actor reads off the wire
    group = make_task(asg, 0, 0, envs_override=None, spares=spares)
    assert isinstance(group, EvalGroup)
    out: dict[str, list[tuple[float, int, bool]]] = {}
    try:
        group.policy.load({k: v.numpy() for k, v in run.model.state_dict().items()}, 1)
        for _ in range(100):
            if group.eval_done:
                break
            _taken, finished = group.play(group.T, CpuLedger(ACTOR_COMPONENTS))
            for task, eps in finished.items():
                out.setdefault(task, []).extend((e.episode_return, e.length, e.success) for e in eps)
        assert group.eval_done
    finally:
        if keep and spares is not None:
            spares.update(group.spares())
        else:
            group.close()
    out["reused"] = [(float(group.reused), 0, False)]
    return out


@pytest.mark.parametrize("core", ["", ", core: {kind: lstm, hidden: 16}"])
def test_a_job_of_three_tasks_plays_what_each_task_plays_alone(core: str) -> None:
    run = _run(core)
    assert run.info.union is not None  # the tasks' action sets differ: the batch mixes masks
    together = _play(run, ActorJob("room", "eval", 0.0, True, ("corridor", "dark")))
    alone = {t: _play(run, ActorJob(t, "eval", 0.0, True))[t] for t in ("room", "corridor", "dark")}
    assert set(together) == {"room", "corridor", "dark", "reused"}
    assert together.pop("reused") == [(0.0, 0, False)]
    assert together == alone
    assert all(len(v) == 3 for v in together.values())
    lengths = {t: max(n for _r, n, _s in eps) for t, eps in alone.items()}
    assert len(set(lengths.values())) > 1, lengths  # the tasks left the batch at different steps


def test_the_next_round_plays_on_the_last_rounds_environments_and_plays_what_fresh_ones_play() -> None:
    """An evaluator keeps a job's environments for its next job: reseeded for the new round, they play the
    new round's episodes exactly (fresh levels, not the last round's), and only tasks whose environments fit
    are reused."""
    run = _run(", core: {kind: lstm, hidden: 16}")
    job = ActorJob("room", "eval", 0.0, True, ("corridor", "dark"))
    spares: dict = {}
    first = _play(run, job, spares, keep=True)
    assert len(spares) == 3
    _open(run, 1000)
    fresh = _play(run, job)
    _open(run, 1000)
    reused = _play(run, ActorJob("room", "eval", 0.0, True, ("corridor",)), spares, keep=True)
    assert reused.pop("reused") == [(2.0, 0, False)] and fresh.pop("reused") == [(0.0, 0, False)]
    assert reused == {t: fresh[t] for t in ("room", "corridor")}
    assert first["corridor"] != fresh["corridor"] or first["room"] != fresh["room"]  # another round's levels
    # the job's two tasks are kept for the next one; the one it did not play is left (the actor closes it)
    assert {t.asg.task: t.asg.eval.round for t in spares.values()} == {"room": 1000, "corridor": 1000, "dark": 500}
    for t in spares.values():
        t.close()


def test_the_actor_reports_each_tasks_episodes_and_the_learner_closes_the_round() -> None:
    run = _run("")
    actor = Actor("tcp://127.0.0.1:1", name="ev")  # never started: no sockets are used
    posted = []
    actor.control.post = posted.append  # type: ignore[method-assign]
    group = make_task(TaskAssignment.from_wire(run.payload(ActorJob("room", "eval", 0.0, True,
                                                                    ("corridor", "dark"))).to_wire()), 0, 0, None)
    try:
        group.policy.load({k: v.numpy() for k, v in run.model.state_dict().items()}, 1)
        while not group.eval_done:
            actor._evaluate(group)
        assert actor.steps > 0
    finally:
        group.close()
        actor.ctx.destroy(linger=0)
    reports = [EvalReport.from_wire(m.meta["eval"]) for m in posted]
    assert {r.task for r in reports} == {"room", "corridor", "dark"} and all(r.round == 500 for r in reports)
    results = [run.record_eval(r) for r in reports]
    assert results[-1] == (True, True) and not run.controller.eval_pending()
    assert run.controller.history[-1]["episodes"] == {"room": 3, "corridor": 3, "dark": 3}


def test_masks_per_environment_and_rows_that_leave() -> None:
    """ActorPolicy's per-environment masks: each row's illegal actions are never chosen, and keep_rows keeps
    the masks and core state of the rows that stay."""
    from actors.policy import ActorPolicy

    run = _run(", core: {kind: lstm, hidden: 16}")
    policy = ActorPolicy(run.model_config, run.info.space_meta(), seed=1)
    A = policy.model.num_actions
    mask = np.ones((4, A), bool)
    mask[1, 1:] = False  # row 1 may only take action 0
    mask[3, :-1] = False  # row 3 only the last
    policy.set_mask(mask)
    obs = np.zeros((4, 9, 9), np.int16)
    for _ in range(20):
        a = policy.act(obs)[0]
        assert a[1] == 0 and a[3] == A - 1
    state = {k: v.clone() for k, v in policy.state.items()}
    policy.keep_rows(np.array([1, 3]))
    assert all(torch.equal(policy.state[k], state[k][[1, 3]]) for k in state)
    assert policy.act(obs[:2])[0].tolist() == [0, A - 1]
    with pytest.raises(ValueError, match="legal-action flags"):
        policy.set_mask(np.ones((2, 3, A), bool))


def test_an_actor_keeps_its_last_jobs_environments_for_the_next_job_and_closes_the_rest() -> None:
    run = _run("")
    actor = Actor("tcp://127.0.0.1:1", name="ev")  # never started: no sockets are used

    def assign(job: ActorJob) -> None:
        actor.assignment = TaskAssignment.from_wire(run.payload(job).to_wire())
        actor._sync_task()

    try:
        assign(ActorJob("room", "eval", 0.0, True, ("corridor",)))
        assert isinstance(actor.task, EvalGroup) and actor.task.reused == 0
        assign(ActorJob("room", "train", 0.0))  # back to training: the job's environments are kept
        kept = dict(actor.eval_spares)
        assert {t.asg.task for t in kept.values()} == {"room", "corridor"}
        _open(run, 1000)
        assign(ActorJob("room", "eval", 0.0, True))
        assert isinstance(actor.task, EvalGroup) and actor.task.reused == 1 and actor.eval_spares == {}
        corridor = next(t for t in kept.values() if t.asg.task == "corridor")
        assert corridor.envs._closed  # the task the new job did not play on is closed
    finally:
        actor._close_task()
        actor.parked.close_all()
        actor.ctx.destroy(linger=0)
