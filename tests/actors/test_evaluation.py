"""An evaluator's greedy/sampled split on a real MiniHack task with a real policy, and the job it is sent."""
from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
import torch

from actors.actor import Actor
from actors.actor_task import ActorTask as _Task
from actors.eval_group import EvalGroup
from actors.evaluation import EvalPlan, eval_envs
from curricula.allocation import ActorJob
from curricula.loader import parse_config
from learner.models.distributions import categorical_log_probs
from learner.run.state import Run
from protocol.assignment import EvalSpec, TaskAssignment
from protocol.episodes import EVAL_GREEDY, EvalReport

CONFIG = """
name: evalsplit
seed: 5
tasks:
  - {id: MiniHack-Room-Random-5x5-v0, name: room}
env: {observation: glyph-crop, max_episode_steps: 12}
actors: {envs_per_actor: 4, unroll_length: 8}
model: {arch: cnn, channels: [4], hidden: [16]}
curriculum:
  steps_per_task: 1000
  evaluation: {episodes: 2, final_episodes: 3, every_steps: 500}
"""


@pytest.fixture(scope="module")
def run() -> Run:
    return Run("r1", parse_config(CONFIG), None, torch.device("cpu"))


def _open_round(run: Run, step: int) -> None:
    """Open the round of ``step`` now (an open one is given up on first, not waited for)."""
    while run.controller.eval_pending():
        run.controller.abandon_eval("the test opens the next round")
    run.controller.begin_eval(step)


def _job(run: Run) -> TaskAssignment:
    asg = run.payload(ActorJob("room", "eval", 0.0, False))
    return TaskAssignment.from_wire(asg.to_wire())  # what the actor reads off the wire


def test_the_job_asks_for_the_open_rounds_count(run: Run) -> None:
    ctl = run.controller
    _open_round(run, 500)
    assert _job(run).eval == EvalSpec(500, 2, False, True)  # a periodic round: episodes, both modes
    _open_round(run, 1000)
    assert _job(run).eval == EvalSpec(1000, 3, False, True)  # the final round: final_episodes


def test_plan_deals_the_slots_so_each_mode_gets_its_count() -> None:
    for envs, both in ((4, True), (1, True), (3, True), (5, False), (2, False)):
        spec = EvalSpec(0, 3, greedy=False, both=both)
        e = eval_envs(spec, envs)
        plan = EvalPlan(spec, e)
        got: Counter = Counter()
        rng, env = np.random.default_rng(envs), 0
        while not plan.done:  # episodes end in any order: each env still plays its own slots
            before = bool(plan.greedy[env])
            mode = plan.finished(env)
            if mode is not None:
                assert (mode == EVAL_GREEDY) == before  # the episode counts in the mode it was played in
                got[mode] += 1
            env = int(rng.integers(e))
        assert got == ({"eval": 3, EVAL_GREEDY: 3} if both else {"eval": 3})
    split = EvalPlan(EvalSpec(0, 5, both=True), 4)
    assert split.greedy.tolist() == [False, True, False, True]  # an even E: half greedy, half sampled


def test_greedy_envs_take_the_argmax_and_sampled_envs_draw(run: Run) -> None:
    _open_round(run, 500)
    task = _Task(_job(run), actor_id=0, incarnation=0, envs_override=4)
    try:
        policy, obs = task.policy, task.obs[0]
        assert task.E == 4 and task.plan is not None
        mask = np.array([True, False, True, False])
        differs = 0
        for _ in range(20):
            g = torch.Generator()
            g.set_state(policy.generator.get_state())
            a, logp, probs = policy.act(obs, greedy=mask)
            with torch.inference_mode():
                logits = categorical_log_probs(policy.model(torch.from_numpy(obs)).policy, policy.mask)
            drawn = torch.multinomial(logits.exp(), 1, generator=g).squeeze(-1).numpy()
            best = logits.argmax(-1).numpy()
            assert np.array_equal(a[mask], best[mask])  # greedy: argmax of the (masked) logits
            assert np.array_equal(a[~mask], drawn[~mask])  # sampled: the policy's own draw
            assert np.allclose(logp, logits.numpy()[np.arange(4), a], atol=1e-6)
            differs += int(np.sum(a[~mask] != best[~mask]))
            local = task.union.to_local(task.asg.env_id, a) if task.union is not None else a
            obs = task.envs.step(local).obs
        assert differs >= 10  # of 40 sampled actions of a fresh (near-uniform) policy: not the argmax
        assert np.array_equal(policy.act(obs, greedy=True)[0], policy.act(obs, greedy=np.ones(4, bool))[0])
        with pytest.raises(ValueError, match="entries"):
            policy.act(obs, greedy=np.ones(3, bool))
    finally:
        task.close()


def test_the_evaluator_reports_each_modes_episodes_tagged(run: Run) -> None:
    _open_round(run, 1000)  # the final round: 3 episodes per mode
    actor = Actor("tcp://127.0.0.1:1", name="ev")  # never started: no sockets are used
    posted = []
    actor.control.post = posted.append  # type: ignore[method-assign]
    task = EvalGroup(_job(run), 0, 0, envs_override=4)
    try:
        task.policy.load({k: v.numpy() for k, v in run.model.state_dict().items()}, 1)
        for _ in range(200):
            if task.eval_done:
                break
            actor._evaluate(task)
        assert task.eval_done
    finally:
        task.close()
        actor.ctx.destroy(linger=0)
    reports = [EvalReport.from_wire(m.meta["eval"]) for m in posted]
    assert reports and all(r.round == 1000 and r.task == "room" for r in reports)
    modes = Counter(ep.mode for r in reports for ep in r.episodes)
    assert modes == {"eval": 3, EVAL_GREEDY: 3}
    closed = [run.record_eval(r) for r in reports]  # the learner folds them in: the round completes
    assert closed[-1] == (True, True) and not run.controller.eval_pending()
    h = run.controller.history[-1]
    assert h["final"] and h["episodes"] == {"room": 3} and h["other_mode"]["episodes"] == {"room": 3}


def test_each_round_plays_fresh_levels_and_a_round_repeats(run: Run) -> None:
    """The evaluator's environments are seeded from the round: two rounds start from other levels (Room-Random's
    random layouts), the same round from the same ones; training tasks keep their seeds."""
    def first_obs(step: int) -> np.ndarray:
        _open_round(run, step)
        task = _Task(_job(run), 0, 0, envs_override=4)
        try:
            return task.obs[0].copy()
        finally:
            task.close()

    a, b, again = first_obs(500), first_obs(1000), first_obs(500)
    assert np.array_equal(a, again) and not np.array_equal(a, b)
    train = run.payload(ActorJob("room", "train", 0.0, False))
    t1, t2 = _Task(train, 0, 0, envs_override=4), _Task(train, 0, 0, envs_override=4)
    try:
        assert t1.seed == t2.seed and np.array_equal(t1.obs[0], t2.obs[0])
    finally:
        t1.close()
        t2.close()


def test_an_evaluation_job_keeps_the_weights_it_started_with(run: Run) -> None:
    """Weights published while a round's episodes run are not loaded into the evaluator (the round measures one
    version); they stay pending and a training job loads them."""
    from protocol.messages import Kind, Message

    _open_round(run, 500)
    actor = Actor("tcp://127.0.0.1:1", name="ev")  # never started: no sockets are used
    weights = {k: v.numpy() for k, v in run.model.state_dict().items()}
    newer = Message(Kind.PARAMETERS, policy_version=2, meta={"run": "r1"},
                    arrays={k: np.full_like(v, 0.5) for k, v in weights.items()})
    task = EvalGroup(_job(run), 0, 0, envs_override=4)
    train = _Task(run.payload(ActorJob("room", "train", 0.0, False)), 0, 0, envs_override=4)
    try:
        actor.task, actor.pending_params = task, Message(Kind.PARAMETERS, policy_version=1, meta={"run": "r1"},
                                                         arrays=weights)
        actor._apply_params()  # the job's first weights are loaded
        assert task.policy.version == 1 and actor.pending_params is None
        actor._evaluate(task)
        actor.pending_params = newer
        actor._apply_params()
        assert task.policy.version == 1 and actor.pending_params is newer
        first = next(iter(task.policy.model.state_dict().values()))
        assert not torch.all(first == 0.5)
        actor.task = train
        actor._apply_params()
        assert train.policy.version == 2 and actor.pending_params is None
    finally:
        task.close()
        train.close()
        actor.ctx.destroy(linger=0)
