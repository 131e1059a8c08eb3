"""Checkpoint and resume: a run stopped after its first task boundary and resumed ends in the same
curriculum state as one run straight through; a truncated checkpoint falls back to the previous one,
and a run directory without a usable checkpoint is refused with a clear message."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

pytestmark = [pytest.mark.slow, pytest.mark.timeout(400)]

CONFIG = """
name: resume
seed: 5
tasks:
  - {id: MiniHack-Room-Random-5x5-v0, type: room}
  - {id: MiniHack-Room-Dark-5x5-v0, type: room, steps: 24000}
actors: {count: 2, envs_per_actor: 4, unroll_length: 10}
learner: {batch_size: 8, log_every_s: 0.25, checkpoint_every_s: 2}
model: {arch: cnn, channels: [4], hidden: [16]}
curriculum:
  order: explicit
  steps_per_task: 6000
  regularizer: {kind: ewc, lambda_: 10, fisher_samples: 32, min_task_steps: 0}
  evaluation: {episodes: 2, every_steps: 6000, actors: 1}
"""


TOTAL = 30000  # 6,000 steps of the first task, 24,000 of the second


def _max_step(run_dir: Path) -> int:
    path = run_dir / "metrics.jsonl"
    if not path.exists():
        return 0
    return max((json.loads(l)["step"] for l in path.read_text().splitlines() if l.strip()), default=0)


def _final_state(run_dir: Path) -> dict:
    summary = json.loads((run_dir / "summary.json").read_text())
    ckpt = torch.load(run_dir / "checkpoints" / "latest.pt", weights_only=True)
    evals = json.loads((run_dir / "evaluations.json").read_text())
    results = json.loads((run_dir / "results.json").read_text())
    return {
        "state": summary["state"],
        "done": ckpt["env_steps"] >= TOTAL,
        "eval_steps": [e["step"] for e in evals],
        "snapshots": [s["task"] for s in ckpt["continual"]["snapshots_taken"]],
        "history_steps": [h["step"] for h in ckpt["controller"]["history"]],
        "tasks": sorted(t["task"] for t in results["tasks"]),
    }


def test_stop_and_resume_matches_a_straight_run(tmp_path: Path, dpnet_popen) -> None:
    cfg = tmp_path / "c.yaml"
    cfg.write_text(CONFIG)
    straight, resumed = tmp_path / "straight", tmp_path / "resumed"
    p = dpnet_popen(str(cfg), "--run-dir", str(straight))
    out, _ = p.communicate(timeout=300)
    assert p.returncode == 0, out[-2000:]

    p = dpnet_popen(str(cfg), "--run-dir", str(resumed))
    deadline = time.monotonic() + 200
    # past the first task boundary (EWC snapshot, evaluation due), with 23,500 steps of headroom before the
    # end: metrics come every quarter second, and the longer second task leaves a fast machine several
    # seconds between the sighting and the end of the run
    while _max_step(resumed) < 6500:
        assert time.monotonic() < deadline and p.poll() is None, "the run did not get past its first task"
        time.sleep(0.3)
    p.send_signal(signal.SIGINT)
    out1, _ = p.communicate(timeout=60)
    assert p.returncode == 0, out1[-2000:]
    stopped = json.loads((resumed / "summary.json").read_text())
    assert stopped["state"] == "stopped" and 6000 < stopped["env_steps"] < TOTAL

    p = dpnet_popen("--resume", str(resumed))
    out2, _ = p.communicate(timeout=300)
    assert p.returncode == 0, out2[-2000:]
    assert "resumed run" in (resumed / "logs" / "learner.log").read_text()

    a, b = _final_state(straight), _final_state(resumed)
    assert a["state"] == b["state"] == "finished" and a["done"] and b["done"]
    # one EWC snapshot, at the boundary between the tasks (none is needed after the last task)
    assert a["snapshots"] == b["snapshots"] == ["Room-Random-5x5"]
    assert a["eval_steps"] == b["eval_steps"] == a["history_steps"] == [0, 6000, 12000, 18000, 24000, 30000]
    assert a["tasks"] == b["tasks"] == ["Room-Dark-5x5", "Room-Random-5x5"]


def test_truncated_or_missing_checkpoint(tmp_path: Path) -> None:
    from learner.run.checkpoints import CheckpointError, latest_checkpoint, save_atomic

    ck = tmp_path / "checkpoints"
    ck.mkdir()
    good = {"model": {"w": torch.zeros(2)}, "model_config": {"arch": "cnn"}, "env_steps": 1}
    save_atomic(dict(good, env_steps=1), str(ck / "latest.pt"))
    save_atomic(dict(good, env_steps=2), str(ck / "latest.pt"))  # the first becomes previous.pt
    assert latest_checkpoint(str(tmp_path))[1]["env_steps"] == 2
    data = (ck / "latest.pt").read_bytes()
    (ck / "latest.pt").write_bytes(data[: len(data) // 2])  # a crash mid-write of a foreign tool
    path, state = latest_checkpoint(str(tmp_path))
    assert path.endswith("previous.pt") and state["env_steps"] == 1
    (ck / "previous.pt").unlink()
    with pytest.raises(CheckpointError, match="no usable checkpoint in .*latest.pt: not a readable checkpoint"):
        latest_checkpoint(str(tmp_path))
    # the command line refuses such a directory before starting anything
    (tmp_path / "config.yaml").write_text(CONFIG)
    out = subprocess.run([sys.executable, "-m", "deploy.cli", "run", "--resume", str(tmp_path)], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 2 and "no usable checkpoint" in out.stderr
