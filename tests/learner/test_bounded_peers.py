"""Every peer gets bounded resources: frame caps, a bounded registry and accounting, rate-limited reject
logs, and evaluators that deliver nothing lose their jobs. Real learners on loopback, real sockets, a real
actor process; no mocks."""
from __future__ import annotations

import functools
import json
import logging
import mmap
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Optional

import pytest
import zmq

from curricula.loader import parse_config
from learner.transport.accounting import OVERFLOW
from protocol.codec import decode
from protocol.control import request
from protocol.endpoints import derive_endpoints, free_tcp_base
from protocol.messages import Kind, Message
from protocol.sockets import make_socket, send

pytestmark = pytest.mark.timeout(240)

TASK = "MiniHack-Room-Random-5x5-v0"


def _config(name: str, steps: str = "1e9", evaluation: str = "") -> str:
    return f"""
name: {name}
seed: 3
tasks:
  - id: {TASK}
    type: room
env:
  observation: glyph-crop
actors: {{count: 0, envs_per_actor: 2, unroll_length: 8}}
learner: {{batch_size: 2, device: cpu, log_every_s: 3600, checkpoint_every_s: 3600}}
model: {{arch: cnn, channels: [8], hidden: [16]}}
curriculum:
  steps_per_task: {steps}
{evaluation}
"""


@pytest.fixture
def wait_for(wait_for: Callable[..., Any]) -> Callable[..., Any]:
    """The suite's ``wait_for``, polling every 50 ms."""
    return functools.partial(wait_for, poll_s=0.05)


def _status(endpoint: str, ctx: Optional[zmq.Context] = None) -> dict[str, Any]:
    reply = request(endpoint, Message(Kind.STATUS, sender="cli-test"), timeout_s=20, ctx=ctx)
    assert reply.kind is Kind.REPLY, reply
    return reply.meta


def _rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")


class FakeActor:
    """A raw DEALER that says HELLO and heartbeats, and does nothing else."""

    def __init__(self, ctx: zmq.Context, endpoint: str, name: str, heartbeat_s: float = 0.3) -> None:
        self.sock = make_socket(ctx, zmq.DEALER, endpoint, bind=False)
        self.name, self.heartbeat_s = name, heartbeat_s
        self.assignments: list[Any] = []
        self._stop = threading.Event()
        send(self.sock, Message(Kind.HELLO, sender=name, meta={"role": "actor"}))
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        next_beat = 0.0
        while not self._stop.is_set():
            if time.monotonic() >= next_beat:
                send(self.sock, Message(Kind.HEARTBEAT, sender=self.name))
                next_beat = time.monotonic() + self.heartbeat_s
            if self.sock.poll(50):
                msg = decode(self.sock.recv_multipart(copy=False))
                if msg.kind in (Kind.WELCOME, Kind.TASK_ASSIGNMENT):
                    self.assignments.append(msg.meta.get("assignment"))

    def stop(self) -> None:
        self._stop.set()
        self.thread.join(5)
        self.sock.close(0)


def test_a_600_mb_frame_is_refused_before_the_learner_reads_it(tmp_path: Path, wait_for) -> None:
    cfg = tmp_path / "c.yaml"
    cfg.write_text(_config("oversize"))
    address = free_tcp_base()
    ep = derive_endpoints(address)
    learner = subprocess.Popen([sys.executable, "-m", "deploy.cli", "learner", "--bind", address, "--config", str(cfg),
                                "--run-dir", str(tmp_path / "run")], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ctx = zmq.Context()
    big = mmap.mmap(-1, 600 * 2**20)  # 600 MB of zero pages: cheap to hold here
    try:
        wait_for("the run to start", lambda: _status(ep.control, ctx)["current"], 120)
        time.sleep(1.0)
        before = _rss_kib(learner.pid)
        push = make_socket(ctx, zmq.PUSH, ep.trajectories, bind=False)
        push.send(memoryview(big), copy=False)
        dealer = make_socket(ctx, zmq.DEALER, ep.control, bind=False)
        dealer.send(memoryview(big), copy=False)
        time.sleep(4.0)
        after = _rss_kib(learner.pid)
        assert after - before < 64 * 1024, f"learner RSS grew by {(after - before) / 1024:.0f} MiB"
        status = _status(ep.control, ctx)  # still serving, still in its run
        assert status["current"]["name"] == "oversize" and learner.poll() is None
        push.close(0)
        dealer.close(0)
    finally:
        learner.terminate()
        learner.wait(60)
        ctx.destroy(linger=0)
        big.close()


def test_a_flood_of_forged_names_leaves_the_learner_bounded_and_the_next_run_clean(caplog, serve_learner,
                                                                                   wait_for) -> None:
    caplog.set_level(logging.INFO, logger="learner")
    srv = serve_learner(heartbeat_s=0.2, status_timeout_s=20)  # liveness 1 s
    svc = srv.svc
    try:
        run1 = svc.submit(parse_config(_config("flood"), "<flood>"))
        wait_for("run 1", lambda: (c := srv.status()["current"]) and c["run_id"] == run1)
        caplog.clear()
        t0 = time.monotonic()
        push = make_socket(srv.ctx, zmq.PUSH, svc.endpoints.trajectories, bind=False, hwm=100_000)
        for i in range(50_000):  # decodes and names the run, but fits nothing: counted per sender, rejected
            send(push, Message(Kind.TRAJECTORY, sender=f"forged-{i}", meta={"run": run1, "task": "x"}))
        hello = make_socket(srv.ctx, zmq.DEALER, svc.endpoints.control, bind=False, hwm=100_000)
        for i in range(10_000):
            send(hello, Message(Kind.HELLO, sender=f"fake-{i}", meta={"role": "actor"}))
        for i in range(10_000):
            hello.send(b"\xc1 not msgpack")
        wait_for("the flood to be counted",
                  lambda: (p := srv.status()["protocol"])["rejected"] == 50_000 and p["registry_evicted"] >= 8_976
                  and svc.control.rejected >= 10_000, 120)
        protocol = srv.status()["protocol"]
        assert protocol["registry_size"] <= 1024 and protocol["senders_overflow"] == 50_000 - 512
        ours = [r for r in caplog.records if r.name.startswith("learner.transport")]
        lines = [r for r in ours if r.levelno >= logging.WARNING]
        elapsed = time.monotonic() - t0  # the rate-limited lines come at most once a second per kind
        # 70,000 bad messages, a handful of lines (40 on an idle machine; a loaded one takes longer)
        assert len(lines) < 40 + 4 * max(0.0, elapsed - 10), [r.getMessage() for r in lines][:80]
        assert any("rejected" in r.getMessage() and "in the last" in r.getMessage() for r in lines)
        # joins: one line each for the first 64, then one a second per kind (a loaded machine takes longer)
        assert len(ours) - len(lines) < 64 + 3 * (elapsed + 10)
        push.close(0)
        hello.close(0)
        time.sleep(1.5)  # the fakes are dead now
        run2 = svc.submit(parse_config(_config("after-flood"), "<after>"))
        svc._handle_request(Message(Kind.CANCEL, meta={"run_id": run1}))
        cur = wait_for("run 2", lambda: (c := srv.status()["current"]) and c["run_id"] == run2 and c)
        status = srv.status()
        assert status["protocol"]["received"] == 0 and status["protocol"]["registry_size"] == 0
        assert status["actors"] == []
    finally:
        srv.stop()
    run1_dir = Path(srv.svc.finished[0]["run_dir"])
    size = (run1_dir / "accounting.json").stat().st_size
    acc = json.loads((run1_dir / "accounting.json").read_text())
    assert size < 300_000, f"accounting.json is {size} bytes"
    assert len(acc["senders"]) == 513 and acc["senders"][OVERFLOW]["received"] == 50_000 - 512
    assert acc["senders"][OVERFLOW]["rejected"] == 50_000 - 512 and acc["senders_overflow"] == 50_000 - 512
    acc2 = json.loads((Path(cur["run_dir"]) / "accounting.json").read_text())
    assert acc2["senders"] == {} and acc2["senders_overflow"] == 0


def _evaluations(run_dir: str) -> list[dict[str, Any]]:
    path = Path(run_dir) / "evaluations.json"
    return json.loads(path.read_text()) if path.exists() else []


EVAL = "  evaluation: {episodes: 2, actors: 1, at_start: true, at_end: false, actor_timeout_s: %s}"


def test_a_fake_evaluator_loses_its_job_and_the_round_completes(tmp_path: Path, serve_learner, wait_for) -> None:
    srv = serve_learner(heartbeat_s=0.3, status_timeout_s=20)
    svc = srv.svc
    fake = FakeActor(srv.ctx, svc.endpoints.control, "a-fake")  # sorts first: the first evaluator
    log_path = tmp_path / "actor.log"
    actor = subprocess.Popen([sys.executable, "-m", "deploy.cli", "actor", "--connect", srv.address, "--name", "z-real",
                              "--log-file", str(log_path)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_for("both actors", lambda: len(svc.control.alive_names()) == 2, 90)
        run = svc.submit(parse_config(_config("evaluate", evaluation=EVAL % 5), "<eval>"))
        cur = wait_for("the run", lambda: (c := srv.status()["current"]) and c["run_id"] == run and c)
        rounds = wait_for("the step-0 round to close", lambda: _evaluations(cur["run_dir"]), 120)
        assert rounds[0]["step"] == 0 and rounds[0]["complete"], rounds
        assert all(t["episodes"] == 2 for t in rounds[0]["tasks"].values()), rounds
        assert svc.run.evaluators.timed_out >= 1  # the fake had the job first and lost it
        assert any(a and a.get("mode") == "eval" for a in fake.assignments)
    finally:
        fake.stop()
        srv.stop()
        actor.wait(30)


def test_a_round_no_actor_can_run_closes_incomplete_with_a_reason(serve_learner, wait_for) -> None:
    srv = serve_learner(heartbeat_s=0.3, status_timeout_s=20)
    svc = srv.svc
    fake = FakeActor(srv.ctx, svc.endpoints.control, "only-fake")
    try:
        wait_for("the fake", lambda: svc.control.alive_names() == ["only-fake"])
        run = svc.submit(parse_config(_config("nobody", evaluation=EVAL % 1), "<nobody>"))
        cur = wait_for("the run", lambda: (c := srv.status()["current"]) and c["run_id"] == run and c)
        rounds = wait_for("the round to be given up", lambda: _evaluations(cur["run_dir"]), 30)
        assert rounds[0]["complete"] is False and "no live actor produced evaluation episodes" in rounds[0]["reason"]
        assert "only-fake" in rounds[0]["reason"]
    finally:
        fake.stop()
        srv.stop()
