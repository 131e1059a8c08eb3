"""A real LearnerService on loopback survives hostile input on its trajectory and control sockets.

The service runs in-process (a thread running ``serve()``) with a tiny MiniHack run that never ends by
itself; the test talks to it with raw ZeroMQ sockets, counts what the learner says it counted, and checks
that a well-formed unroll is still trained on afterwards.
"""
from __future__ import annotations

import dataclasses
import functools
import json
import os
import random
from typing import Any, Callable

import msgpack
import numpy as np
import pytest
import zmq

from curricula.loader import parse_config
from learner.transport.accounting import FATES
from protocol.codec import decode, encode
from protocol.episodes import EpisodeStat
from protocol.control import request
from protocol.messages import PROTOCOL_VERSION, Kind, Message
from protocol.sockets import make_socket, send

pytestmark = pytest.mark.timeout(120)

TASK_ID = "MiniHack-Room-Random-5x5-v0"
T, E = 4, 2
CONFIG = f"""
name: robustness
seed: 3
tasks:
  - id: {TASK_ID}
    type: room
env:
  observation: glyph-crop
actors:
  count: 0
  envs_per_actor: {E}
  unroll_length: {T}
learner:
  batch_size: {E}
  device: cpu
  log_every_s: 3600
  checkpoint_every_s: 3600
model:
  arch: cnn
curriculum:
  steps_per_task: 1e9
"""


@pytest.fixture
def wait_for(wait_for: Callable[..., Any]) -> Callable[..., Any]:
    """The suite's ``wait_for`` with these tests' 30 s limit."""
    return functools.partial(wait_for, timeout_s=30.0)


@pytest.fixture
def service(serve_learner: Callable[..., Any]) -> Any:
    """The learner in a thread, with the tiny run submitted, and a PUSH socket the test drives it with."""
    return serve_learner(push_hwm=100, config=parse_config(CONFIG, "<robustness test>"), exit_when_done=False)


def _unroll(make_trajectory, spec, run_id: str, task: str, seq: int, obs_shape=None) -> Message:
    """A well-formed TRAJECTORY of ``E`` columns for the run's spec (obs shape overridable), with one episode."""
    if obs_shape is not None:
        spec = dataclasses.replace(spec, obs_shape=tuple(obs_shape))
    return make_trajectory(spec, E, run_id=run_id, task=task, sender="fake-actor", seq=seq, seed=seq,
                           episodes=[EpisodeStat(task, 0.5, 3, True)]).to_message()


def _raw_header(**overrides: Any) -> bytes:
    head = {"v": PROTOCOL_VERSION, "k": int(Kind.TRAJECTORY), "s": "fake-actor", "i": 0, "q": 0, "p": 0,
            "m": {}, "a": []}
    head.update(overrides)
    return msgpack.packb(head, use_bin_type=True)


def test_learner_survives_bad_trajectories_and_control_garbage(service, make_trajectory, wait_for) -> None:
    svc = service.svc
    current = wait_for("the run to start", lambda: service.status()["current"])
    assert current["run_id"] == service.run_id and current["name"] == "robustness"
    spec = svc.gate.spec
    assert spec is not None and spec.unroll_length == T
    task = service.cfg.tasks[0].label
    before = service.status()["protocol"]
    assert before["malformed"] == 0 and before["rejected"] == 0

    # -- the trajectory socket ------------------------------------------------------------------------
    good = [bytes(f) for f in encode(_unroll(make_trajectory, spec, service.run_id, task, seq=1))]
    rng = random.Random(5)
    hostile = [
        [bytes(rng.getrandbits(8) for _ in range(64))],  # random bytes
        [bytes(rng.getrandbits(8) for _ in range(7)), b"\x00" * 3],  # random bytes, two frames
        good[:-1],  # truncated frame set: the last array frame is missing
        [good[0], good[1][:-2], *good[2:]],  # truncated array frame
        [_raw_header(v=PROTOCOL_VERSION + 1)],  # wrong protocol version
        [bytes(f) for f in encode(Message(Kind.HEARTBEAT, sender="fake-actor"))],  # not a TRAJECTORY
        [bytes(f) for f in encode(Message(Kind.PARAMETERS, sender="fake-actor", arrays={"w": np.zeros(3, np.float32)}))],
        [_raw_header(a=[["obs", "|O", [1]]]), b"\x00" * 8],  # object dtype
    ]
    for frames in hostile:
        service.push.send_multipart(frames)
    wrong_shape = _unroll(make_trajectory, spec, service.run_id, task, seq=2,
                          obs_shape=(spec.obs_shape[0] + 2, *spec.obs_shape[1:]))
    send(service.push, wrong_shape)  # decodes, but does not fit the run
    send(service.push, _unroll(make_trajectory, spec, "some-other-run", task, seq=3))  # fits, but for another run

    def counted() -> dict[str, int]:
        p = service.status()["protocol"]
        return p if p["malformed"] - before["malformed"] >= len(hostile) and p["rejected"] > before["rejected"] \
            and p["unrolls_other_run"] > before["unrolls_other_run"] else {}

    after = wait_for("the learner to count the hostile messages", counted)
    assert after["malformed"] - before["malformed"] == len(hostile)
    assert after["rejected"] - before["rejected"] == 1
    assert after["unrolls_other_run"] - before["unrolls_other_run"] == 1  # not this run's: counted apart
    assert after["episodes_dropped_run"] - before["episodes_dropped_run"] == 1  # with its episode
    assert after["received"] - before["received"] == 1  # only the decodable TRAJECTORY of this run is "received"
    assert service.thread.is_alive() and svc.receiver.is_alive()

    # -- the control socket ---------------------------------------------------------------------------
    dealer = make_socket(service.ctx, zmq.DEALER, svc.endpoints.control, bind=False)
    try:
        rejected_before = svc.control.rejected
        for frames, expect in [
            ([b"\xc1garbage"], "malformed message"),
            ([_raw_header(v=PROTOCOL_VERSION + 7, k=int(Kind.STATUS))], "protocol version"),
            ([b"", b"two frames, empty header"], "malformed message"),
            ([bytes(f) for f in encode(_unroll(make_trajectory, spec, service.run_id, task, seq=4))],
             "does not accept TRAJECTORY"),
        ]:
            dealer.send_multipart(frames)
            assert dealer.poll(10_000, zmq.POLLIN), f"no answer to {frames[0][:16]!r}"
            reply = decode(dealer.recv_multipart(copy=False))
            assert reply.kind is Kind.ERROR and reply.sender == "learner"
            assert expect in reply.meta["error"], reply.meta
        assert svc.control.rejected - rejected_before == 4
        # the same socket still gets proper answers
        send(dealer, Message(Kind.STATUS, sender="cli-dealer"))
        assert dealer.poll(10_000, zmq.POLLIN)
        answer = decode(dealer.recv_multipart(copy=False))
        assert answer.kind is Kind.REPLY and answer.meta["current"]["run_id"] == service.run_id
    finally:
        dealer.close(0)

    # -- still alive, still learning ------------------------------------------------------------------
    assert service.thread.is_alive()
    updates_before = service.status()["current"]["updates"]
    send(service.push, _unroll(make_trajectory, spec, service.run_id, task, seq=5))  # one unroll = one batch
    status = wait_for("an update on a good unroll after the garbage",
                       lambda: (s := service.status())["current"]["updates"] > updates_before and s)
    assert status["current"]["run_id"] == service.run_id
    assert status["protocol"]["batched"] - before["batched"] == 1
    assert status["protocol"]["malformed"] == after["malformed"]  # nothing new was miscounted
    assert service.thread.is_alive() and svc.receiver.is_alive() and svc.control.is_alive()

    # -- a clean stop writes the accounting: every received unroll has exactly one fate ---------------
    run_dir = status["current"]["run_dir"]
    service.stop()
    with open(os.path.join(run_dir, "accounting.json"), encoding="utf-8") as f:
        acc = json.load(f)
    assert acc["malformed"] == len(hostile) and acc["unrolls_other_run"] == 1 and acc["run_id"] == service.run_id
    fake = acc["senders"]["fake-actor#0"]
    assert (fake["received"], fake["rejected"], fake["batched"]) == (2, 1, 1)
    assert fake["received"] == sum(fake[k] for k in FATES)
    with open(os.path.join(run_dir, "summary.json"), encoding="utf-8") as f:
        assert json.load(f)["state"] == "stopped"


def test_status_and_submit_errors_are_answered(service, make_trajectory, wait_for) -> None:
    wait_for("the run to start", lambda: service.status()["current"])
    endpoint = service.svc.endpoints.control
    bad_yaml = request(endpoint, Message(Kind.SUBMIT, meta={"config": "tasks: [{type: room}]\n", "source": "x.yaml"}),
                       timeout_s=10, ctx=service.ctx)
    assert bad_yaml.kind is Kind.ERROR and bad_yaml.meta["error"].startswith("x.yaml: tasks[0].id: required key")
    unknown = request(endpoint, Message(Kind.SUBMIT, meta={"config": f"tasks: [{{id: {TASK_ID[:-4]}x-v0}}]\n",
                                                             "source": "y.yaml"}), timeout_s=10, ctx=service.ctx)
    assert unknown.kind is Kind.ERROR and "unknown task" in unknown.meta["error"]
    no_text = request(endpoint, Message(Kind.SUBMIT, meta={"config": 5}), timeout_s=10, ctx=service.ctx)
    assert no_text.kind is Kind.ERROR and "YAML text" in no_text.meta["error"]
    cancel = request(endpoint, Message(Kind.CANCEL, meta={"run_id": "nope"}), timeout_s=10, ctx=service.ctx)
    assert cancel.kind is Kind.ERROR and "no queued or running run 'nope'" in cancel.meta["error"]
    status = service.status()
    assert status["current"]["run_id"] == service.run_id and status["queued"] == []
    assert service.thread.is_alive()
    _train_one(service, make_trajectory, wait_for)


def _train_one(service, make_trajectory, wait_for) -> None:
    before = service.svc.run.updates
    send(service.push, _unroll(make_trajectory, service.svc.gate.spec, service.run_id, service.cfg.tasks[0].label,
                               seq=100))
    wait_for("an update", lambda: not service.thread.is_alive() or service.svc.run.updates > before)


def test_stopping_a_run_before_its_first_update_is_clean(service, wait_for) -> None:
    current = wait_for("the run to start", lambda: service.status()["current"])
    service.stop()
    with open(os.path.join(current["run_dir"], "summary.json"), encoding="utf-8") as f:
        assert json.load(f)["state"] == "stopped"


def test_an_unroll_with_a_malformed_episode_is_rejected_not_fatal(service, make_trajectory, wait_for) -> None:
    wait_for("the run to start", lambda: service.status()["current"])
    task = service.cfg.tasks[0].label
    msg = _unroll(make_trajectory, service.svc.gate.spec, service.run_id, task, seq=1)
    msg.meta["episodes"] = [{"task": task, "return": 1.0, "length": float("inf")}]
    send(service.push, msg)
    wait_for("the rejection", lambda: not service.thread.is_alive() or service.status()["protocol"]["rejected"])
    assert service.svc.run.episodes.count == {}  # nothing of the malformed unroll was recorded
    _train_one(service, make_trajectory, wait_for)  # a good unroll after it still trains
    assert service.svc.run.updates == 1
    service.stop()  # re-raises what killed serve()
