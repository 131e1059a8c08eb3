"""No lost state, every unroll accounted for -- with real processes and real signals.

* ``kill -9`` of the learner and its supervisor right after the second task boundary of a sequential
  EWC curriculum: the boundary checkpoints carry both Fisher snapshots, ``dpnet run --resume`` continues
  at the third task from that checkpoint, and ``metrics.jsonl`` holds no step twice (what the killed
  learner wrote after its checkpoint was cut back). An actor killed in the resumed run is restarted and
  its ended incarnation's unrolls lost in flight are counted from sequence numbers.
* A learner SIGSTOPped for longer than the liveness window and then continued: the actor reconnects as
  the same incarnation, and ``actors/restarts`` stays 0.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path
from typing import Any, Callable

import pytest
import torch

from deploy.supervisor import _alive

pytestmark = [pytest.mark.slow, pytest.mark.timeout(180)]

SEQUENTIAL = """
name: nolost
seed: 3
tasks:
  - {id: MiniHack-Room-Random-5x5-v0, type: room}
  - {id: MiniHack-Room-Dark-5x5-v0, type: room}
  - {id: MiniHack-Room-Monster-5x5-v0, type: room, steps: 8000}
actors: {count: 2, envs_per_actor: 4, unroll_length: 10}
learner: {batch_size: 8, log_every_s: 0.5}
model: {arch: cnn, channels: [4], hidden: [16]}
curriculum:
  order: explicit
  steps_per_task: 2000
  regularizer: {kind: ewc, lambda_: 10, fisher_samples: 32, min_task_steps: 0}
  evaluation: {episodes: 1, final_episodes: 1, actors: 1}
"""

ENDLESS = """
name: sigstop
tasks: [{id: MiniHack-Room-Random-5x5-v0}]
actors: {count: 1, envs_per_actor: 2, unroll_length: 8}
learner: {batch_size: 2, log_every_s: 0.5}
model: {arch: cnn, channels: [4], hidden: [16]}
curriculum: {steps_per_task: 100000000}
"""


def _wait(what: str, pred: Callable[[], Any], timeout_s: float, proc: subprocess.Popen) -> Any:
    deadline = time.monotonic() + timeout_s
    while not (value := pred()):
        assert proc.poll() is None, f"the run ended while waiting for {what}: {proc.stdout.read()[-2000:]}"
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.1)
    return value


def _read(path: Path) -> str:
    return path.read_text(errors="replace") if path.exists() else ""


def _records(path: Path) -> list[dict]:
    out = []
    for line in _read(path).splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            pass  # a line the killed learner did not finish
    return out


def _pids(run_dir: Path) -> dict:
    try:
        return json.loads((run_dir / "supervisor.json").read_text())
    except (OSError, ValueError):
        return {}


def _training(recs: list[dict]) -> list[dict]:
    """The periodic training records (not the evaluation rounds, which carry their round's step)."""
    return [r for r in recs if "perf/updates" in r]


def test_kill9_after_two_task_boundaries_resumes_at_the_third_task(tmp_path: Path, dpnet_popen) -> None:
    cfg, run_dir = tmp_path / "c.yaml", tmp_path / "run"
    cfg.write_text(SEQUENTIAL)
    log = run_dir / "logs" / "learner.log"
    p = dpnet_popen(str(cfg), "--run-dir", str(run_dir))
    try:
        boundary = re.compile(r"checkpoint at step ([\d,]+) \(task boundary")
        second = _wait("two task-boundary checkpoints", lambda: (m := boundary.findall(_read(log)))[1:] and m,
                       90, p)
        ckpt_step = int(second[1].replace(",", ""))
        # the killed learner must have written metrics after its checkpoint (they are what resume cuts)
        _wait("metrics after the checkpoint", lambda: any(r["step"] > ckpt_step for r in
                                                          _training(_records(run_dir / "metrics.jsonl"))), 30, p)
        learner_pid = _pids(run_dir)["learner"]["pids"][-1]
        os.kill(learner_pid, signal.SIGKILL)
        p.kill()  # and the supervisor: nothing gets to stop cleanly
        p.wait(10)
    finally:
        if p.poll() is None:
            p.kill()
    actor_pids = [pid for a in _pids(run_dir)["actors"].values() for pid in a["pids"]]
    deadline = time.monotonic() + 20
    while any(_alive(pid) for pid in [learner_pid, *actor_pids]):  # actors follow their supervisor (PDEATHSIG)
        assert time.monotonic() < deadline, "processes of the killed run are still alive"
        time.sleep(0.1)
    assert not (run_dir / "summary.json").exists()  # the run never finished

    state = torch.load(run_dir / "checkpoints" / "latest.pt", weights_only=True)
    assert state["env_steps"] == ckpt_step and 4000 <= ckpt_step < 12000  # the third task's first checkpoint
    snapshots = state["continual"]["snapshots_taken"]
    assert [s["task"] for s in snapshots] == ["Room-Random-5x5", "Room-Dark-5x5"]
    before = _records(run_dir / "metrics.jsonl")
    assert max(r["step"] for r in _training(before)) > ckpt_step

    resumed_at = time.time()
    p = dpnet_popen("--resume", str(run_dir))
    try:
        # records of the resumed learner only: until it cuts metrics.jsonl back, the killed one's are still there
        # (one may be past ckpt_step + 1500), and supervisor.json may still name the killed run's processes
        _wait("the resumed run to train", lambda: any(r["step"] > ckpt_step + 1500 and r["time"] > resumed_at for r in
                                                      _training(_records(run_dir / "metrics.jsonl"))), 60, p)
        os.kill(_pids(run_dir)["actors"]["actor-1"]["pids"][-1], signal.SIGKILL)  # an actor dies mid-run
        out, _ = p.communicate(timeout=90)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, out[-2000:]

    text = _read(log)
    assert f"at step {ckpt_step:,}" in text.split("resumed run", 1)[1].splitlines()[0]
    final = torch.load(run_dir / "checkpoints" / "latest.pt", weights_only=True)
    assert final["env_steps"] >= 12000 and json.loads((run_dir / "summary.json").read_text())["state"] == "finished"
    assert final["continual"]["snapshots_taken"] == snapshots  # the same two Fisher snapshots, no others

    recs = _records(run_dir / "metrics.jsonl")
    steps = [r["step"] for r in _training(recs)]
    assert steps == sorted(steps), "metrics.jsonl has steps the resumed run trained again"
    updates = [r["perf/updates"] for r in _training(recs)]
    assert updates == sorted(updates)
    # EWC pulls from the second task on, and the records say how hard (learner.algo.grad_share)
    pulls = [(r["curriculum/task_index"], r["loss/ewc_grad_share"], r["loss/ewc_grad_dominant"])
             for r in _training(recs) if "loss/ewc_grad_share" in r]
    assert pulls and all(s == d == 0.0 for i, s, d in pulls if i == 0)
    assert any(s > 0 and 0 < d < 1 for i, s, d in pulls if i >= 1)
    cut = _records(run_dir / "metrics.superseded.jsonl")
    assert cut and all(r["step"] >= ckpt_step for r in _training(cut))

    sup = _pids(run_dir)
    assert sup["actors"]["actor-1"]["restarts"] == 1
    acc = json.loads((run_dir / "accounting.json").read_text())
    killed = acc["senders"]["actor-1#0"]
    assert killed["lost"] == killed["last_seq"] + 1 - killed["received"] >= 0
    assert all(s["lost"] is not None for s in acc["senders"].values())  # the run ended: every incarnation did
    assert _training(recs)[-1]["protocol/lost"] == sum(s["lost"] for s in acc["senders"].values())


def test_reconnect_after_a_learner_sigstop_keeps_the_incarnation(tmp_path: Path, dpnet_popen) -> None:
    cfg, run_dir = tmp_path / "c.yaml", tmp_path / "run"
    cfg.write_text(ENDLESS)
    log = run_dir / "logs" / "learner.log"
    p = dpnet_popen(str(cfg), "--run-dir", str(run_dir))
    try:
        _wait("training", lambda: any(r.get("protocol/received", 0) > 5 for r in
                                      _records(run_dir / "metrics.jsonl")), 60, p)
        learner_pid = _pids(run_dir)["learner"]["pids"][-1]
        os.kill(learner_pid, signal.SIGSTOP)  # longer than both liveness windows (5 heartbeats of 1 s)
        time.sleep(8)
        os.kill(learner_pid, signal.SIGCONT)
        _wait("the actor to reconnect", lambda: "actor actor-0 reconnected (id 0, incarnation 0)" in _read(log), 30, p)
        seen = max(r.get("protocol/received", 0) for r in _records(run_dir / "metrics.jsonl"))
        _wait("training after the reconnect", lambda: max(r.get("protocol/received", 0) for r in
                                                          _records(run_dir / "metrics.jsonl")) > seen + 5, 30, p)
        p.send_signal(signal.SIGINT)
        out, _ = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, out[-2000:]
    actor_log = _read(run_dir / "logs" / "actor-0.log")
    assert "reconnecting" in actor_log and "reconnected as actor 0, incarnation 0" in actor_log
    acc = json.loads((run_dir / "accounting.json").read_text())
    assert list(acc["senders"]) == ["actor-0#0"]
    assert acc["senders"]["actor-0#0"]["lost"] == 0
    recs = _training(_records(run_dir / "metrics.jsonl"))
    assert recs and all(r["actors/restarts"] == 0 for r in recs)
    assert _pids(run_dir)["actors"]["actor-0"]["restarts"] == 0
