"""An actor outlives its learner: SIGKILL the learner, start a new one on the same address, and the
actor reconnects (with back-off) and trains for the new learner; a learner's SHUTDOWN ends it cleanly."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from protocol.endpoints import free_tcp_base

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]

CONFIG = """
name: reconnect
tasks: [{id: MiniHack-Room-Random-5x5-v0}]
actors: {envs_per_actor: 2, unroll_length: 8}
learner: {batch_size: 2, log_every_s: 0.5}
model: {arch: cnn, channels: [4], hidden: [16]}
curriculum: {steps_per_task: 100000000}
"""


def _received(run_dir: Path) -> int:
    path = run_dir / "metrics.jsonl"
    if not path.exists():
        return 0
    vals = [json.loads(l).get("protocol/received", 0) for l in path.read_text().splitlines() if l.strip()]
    return max(vals, default=0)


def _wait(pred, timeout, what):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


def _learner(address: str, cfg: Path, run_dir: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "deploy.cli", "learner", "--bind", address, "--config", str(cfg),
                             "--run-dir", str(run_dir), "--exit-when-done"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)


def test_actor_reconnects_to_a_restarted_learner(tmp_path: Path) -> None:
    cfg = tmp_path / "c.yaml"
    cfg.write_text(CONFIG)
    address = free_tcp_base()
    d1, d2 = tmp_path / "run1", tmp_path / "run2"
    d1.mkdir(), d2.mkdir()
    log = tmp_path / "actor.log"
    env = dict(os.environ, TMPDIR=str(tmp_path))
    learner = _learner(address, cfg, d1)
    actor = subprocess.Popen([sys.executable, "-m", "deploy.cli", "actor", "--connect", address, "--name", "a",
                              "--log-file", str(log)], stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, env=env)
    try:
        _wait(lambda: _received(d1) > 5, 90, "the first learner to receive unrolls")
        learner.send_signal(signal.SIGKILL)
        learner.wait(10)
        time.sleep(3)  # the actor notices (liveness 5 x 0.3 s) and starts reconnecting
        assert actor.poll() is None, "the actor died with its learner"
        learner = _learner(address, cfg, d2)
        _wait(lambda: _received(d2) > 5, 90, "the restarted learner to receive unrolls from the same actor")
        learner.send_signal(signal.SIGTERM)  # a clean stop: SHUTDOWN to the actors
        assert learner.wait(30) == 0
        assert actor.wait(30) == 0
    finally:
        for p in (learner, actor):
            if p.poll() is None:
                p.kill()
                p.wait()
    text = log.read_text()
    assert "reconnecting" in text and "joined as actor" in text
    acc = json.loads((d2 / "accounting.json").read_text())
    assert any(k.startswith("a#") and v["received"] > 0 for k, v in acc["senders"].items())
