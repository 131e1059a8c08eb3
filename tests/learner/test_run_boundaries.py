"""A real LearnerService on loopback keeps runs apart and accounts for every unroll truthfully.

The service runs in-process (``serve()`` in a thread); the tests are its actors, sending real unrolls
over a real PUSH socket and evaluation reports over a real DEALER on the control socket, then read what
the learner wrote: ``accounting.json`` and ``metrics.jsonl`` of each run.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

import pytest
import zmq

from curricula.loader import parse_config
from learner.transport.accounting import FATES
from protocol.episodes import EpisodeStat, EvalReport
from protocol.messages import Kind, Message
from protocol.sockets import make_socket, send

pytestmark = pytest.mark.timeout(180)

T, E = 4, 2


def _config(name: str, tasks: list[str], steps_per_task: int, max_lag: int = 50) -> str:
    listed = "\n".join(f"  - {{id: MiniHack-Room-Random-5x5-v0, name: {t}, type: room}}" for t in tasks)
    return f"""
name: {name}
seed: 3
tasks:
{listed}
env:
  observation: glyph-crop
actors:
  count: 0
  envs_per_actor: {E}
  unroll_length: {T}
learner:
  batch_size: {E}
  device: cpu
  max_policy_lag: {max_lag}
  log_every_s: 3600
  checkpoint_every_s: 3600
model:
  arch: cnn
  channels: [4]
  hidden: [16]
curriculum:
  steps_per_task: {steps_per_task}
"""


@pytest.fixture
def learner(serve_learner: Callable[..., Any]) -> Any:
    """A LearnerService serving in a thread, a PUSH socket to it and a STATUS helper."""
    return serve_learner(push_hwm=1000)


def _accounting(run_dir: str) -> dict[str, Any]:
    return json.loads((Path(run_dir) / "accounting.json").read_text())


def _metrics(run_dir: str) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (Path(run_dir) / "metrics.jsonl").read_text().splitlines() if line]


def _check_fates(acc: dict[str, Any]) -> None:
    for key, s in acc["senders"].items():
        assert s["received"] == sum(s[f] for f in FATES), (key, s)


def test_task_switch_with_queued_batches_is_accounted_truthfully(learner, wait_for, make_trajectory) -> None:
    svc = learner.svc
    # max_lag 4: a's unrolls are all stamped version 0, and the fifth batch is trained at version 4 (a batch
    # more than max_lag behind when it is taken would be dropped for lag, and the switch would never come)
    cfg = parse_config(_config("switch", ["first", "second"], steps_per_task=5 * T * E, max_lag=4), "<switch>")
    run_id = svc.submit(cfg)
    cur = wait_for("the run", learner.current)
    spec = svc.gate.spec
    assert svc.gate.active_tasks == {"first"}
    mk = lambda sender, task, seq, version=0: make_trajectory(  # noqa: E731
        spec, E, run_id=run_id, task=task, sender=sender, seq=seq, seed=seq, version=version).to_message()
    for seq in range(12):  # far more than 5 batches: the receiver keeps the batch queue full
        send(learner.push, mk("a", "first", seq))
    wait_for("the switch to the second task", lambda: svc.gate.active_tasks == {"second"})
    wait_for("all of a's unrolls", lambda: learner.status()["protocol"]["received"] == 12)
    version = svc.gate.version
    send(learner.push, mk("b", "second", 0, version))
    send(learner.push, mk("b", "second", 1, version))
    send(learner.push, mk("b", "second", 2, 0))  # behind by more than max_policy_lag
    wait_for("b's unrolls", lambda: learner.status()["protocol"]["received"] == 15)
    wait_for("b's updates", lambda: svc.run.updates == 7)
    learner.stop()
    acc = _accounting(cur["run_dir"])
    assert acc["run_id"] == run_id
    _check_fates(acc)
    a, b = acc["senders"]["a#0"], acc["senders"]["b#0"]
    assert a["received"] == 12 and a["batched"] == 5  # exactly the first task's budget was trained
    assert a["discarded"] >= 2  # the batches queued at the switch: counted, not silently lost
    assert a["discarded"] + a["dropped_task"] + a["dropped_lag"] == 7
    assert (b["received"], b["batched"], b["dropped_lag"]) == (3, 2, 1)
    final = _metrics(cur["run_dir"])[-1]
    assert final["protocol/discarded"] == a["discarded"] and final["protocol/received"] == 15


def test_two_runs_one_after_another_share_nothing(learner, wait_for, make_trajectory) -> None:
    svc = learner.svc
    cfg1 = parse_config(_config("one", ["t1"], steps_per_task=2 * T * E), "<one>")
    cfg2 = parse_config(_config("two", ["t2"], steps_per_task=2 * T * E), "<two>")
    run1, run2 = svc.submit(cfg1), svc.submit(cfg2)
    cur1 = wait_for("run 1", lambda: (c := learner.current()) and c["run_id"] == run1 and c)
    spec = svc.gate.spec

    def unroll(run_id: str, sender: str, task: str, seq: int, ret: float):
        return make_trajectory(spec, E, run_id=run_id, task=task, sender=sender, seq=seq, seed=seq,
                               version=svc.gate.version, episodes=[EpisodeStat(task, ret, 5)]).to_message()

    for seq in range(2):  # run 1's whole budget
        send(learner.push, unroll(run1, "s1", "t1", seq, 1.0))
    cur2 = wait_for("run 2", lambda: (c := learner.current()) and c["run_id"] == run2 and c)
    # forged leftovers of run 1, sent after run 2 started: unrolls with episodes, and an evaluation report
    for seq in range(2, 5):
        send(learner.push, unroll(run1, "s1", "t1", seq, 99.0))
    dealer = make_socket(learner.ctx, zmq.DEALER, svc.endpoints.control, bind=False)
    try:
        forged = EvalReport(run1, 0, "t1", (EpisodeStat("t1", 99.0, 5, False, "eval"),) * 4)
        send(dealer, Message(Kind.METRICS, sender="s1", meta={"eval": forged.to_wire()}))
        wait_for("the forgeries to be counted", lambda: (p := learner.status()["protocol"])["unrolls_other_run"] == 3
                  and p["episodes_dropped_run"] == 3 + 4)
    finally:
        dealer.close(0)
    for seq in range(2):  # run 2's whole budget, from another sender
        send(learner.push, unroll(run2, "s2", "t2", seq, 2.0))
    wait_for("run 2 to finish", lambda: len(svc.finished) == 2)
    learner.stop()

    acc1, acc2 = _accounting(cur1["run_dir"]), _accounting(cur2["run_dir"])
    assert acc1["run_id"] == run1 and list(acc1["senders"]) == ["s1#0"] and acc1["senders"]["s1#0"]["batched"] == 2
    assert acc2["run_id"] == run2 and list(acc2["senders"]) == ["s2#0"]  # nothing of run 1's sender
    assert acc2["senders"]["s2#0"]["received"] == acc2["senders"]["s2#0"]["batched"] == 2
    assert acc2["unrolls_other_run"] == 3 and acc2["episodes_dropped_run"] == 7  # seen, dropped, counted
    _check_fates(acc1)
    _check_fates(acc2)
    m2 = _metrics(cur2["run_dir"])
    keys = {k for rec in m2 for k in rec}
    assert not [k for k in keys if "/t1/" in k], keys  # no statistic of run 1's task
    final = m2[-1]
    assert final["train/t2/episodes"] == 2 and final["train/t2/return"] == 2.0  # only run 2's episodes
    assert not [k for k in keys if k.startswith("eval/")]
    assert final["protocol/received"] == 2 and final["protocol/other_run"] == 3
    m1 = _metrics(cur1["run_dir"])[-1]
    assert m1["train/t1/episodes"] == 2 and m1["train/t1/return"] == 1.0  # the forged 99s reached no run
    summary2 = json.loads((Path(cur2["run_dir"]) / "summary.json").read_text())
    assert summary2["state"] == "finished" and set(summary2["episodes"]) == {"train/t2/return", "train/t2/success",
                                                                            "train/t2/length", "train/t2/episodes"}
