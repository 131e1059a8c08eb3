"""A two-stage quadruped run end to end (issue 14): stage 1 walking with the terrain and command curricula,
stage 2 grows the DPNet-MLP and adds a parkour task; stopped after the growth and resumed from that
checkpoint (``dpnet run --resume``), it finishes with the grown network and logs the terrain levels."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

CONFIG = """
name: loco-stages
seed: 3
tasks:
  - {id: dpnet/Go1-Flat-v0, name: Flat, type: walking}
  - {id: dpnet/Go1-Gap-v0, name: Gap, type: parkour}
env:
  observation: proprio-scandots
  env_kwargs: {terrain_curriculum: true, curriculum_levels: 3, max_init_level: 1, tiles: [1, 3],
               commands: {lin_vel_x: [0.0, 1.0], lin_vel_y: [0.0, 0.0], yaw_rate: [0.0, 0.0]},
               command_curriculum: true}
  max_episode_steps: 40
actors: {count: 2, envs_per_actor: 4, unroll_length: 16, wait_for_new_params: true}
learner: {batch_size: 4, epochs: 1, minibatches: 1, log_every_s: 1, checkpoint_every_s: 1, reward_clip: null}
loss: {policy_loss: ppo-clip, reduction: mean}
model:
  arch: dpnet-mlp
  encoders: [{name: scandots, start: 0, size: 792, hidden: [8]}]
  hidden: [16, 16]
  gating: light
  span: 0
  shared_trunk: false
curriculum:
  smoothness: {weight: 1.0e-5, epsilon: 0.0}
  regularizer: {kind: ewc, lambda_: 1.0, fisher_samples: 8, min_task_steps: 0}
  evaluation: {every_steps: 100000, episodes: 1, actors: 1}
  stages:
    - {name: walk, steps: 600, role: atomic, tasks: [{task: Flat}]}
    - name: parkour
      steps: 1500
      role: compositional
      regularize: true
      weight_decay: 1.0e-4
      grow: dpnet
      grow_model: {span: 2}
      rotate_every_steps: 300
      tasks: [{task: Flat}, {task: Gap}]
"""


def _run(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "deploy.cli", "run", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def _grown_checkpoint(run_dir: Path) -> bool:
    from learner.run.checkpoints import CheckpointError, latest_checkpoint

    try:
        _, state = latest_checkpoint(str(run_dir))
    except (CheckpointError, FileNotFoundError, OSError):
        return False
    return int(state.get("model_rev", 0)) >= 1 and state["env_steps"] < 2000


def test_two_stage_run_grows_and_resumes(tmp_path: Path) -> None:
    import torch

    cfg = tmp_path / "c.yaml"
    cfg.write_text(CONFIG)
    run = tmp_path / "run"
    p = _run(str(cfg), "--run-dir", str(run))
    deadline = time.monotonic() + 150
    while not _grown_checkpoint(run):
        assert time.monotonic() < deadline and p.poll() is None, (p.stdout.read() if p.poll() is not None else "")[-3000:]
        time.sleep(0.3)
    p.send_signal(signal.SIGINT)
    out1, _ = p.communicate(timeout=60)
    assert p.returncode == 0, out1[-2000:]
    assert json.loads((run / "summary.json").read_text())["state"] == "stopped"

    p = _run("--resume", str(run))
    out2, _ = p.communicate(timeout=150)
    assert p.returncode == 0, out2[-2000:]
    assert "resumed run" in (run / "logs" / "learner.log").read_text()
    ckpt = torch.load(run / "checkpoints" / "latest.pt", weights_only=True)
    assert ckpt["env_steps"] >= 2100 and ckpt["model_rev"] >= 1 and ckpt["model_config"]["span"] == 2
    assert [s["task"] for s in ckpt["continual"]["snapshots_taken"]] == ["Flat"]  # EWC snapshot of stage 1
    metrics = [json.loads(l) for l in (run / "metrics.jsonl").read_text().splitlines() if l.strip()]
    levels = [m["curriculum/terrain_level/Flat"] for m in metrics if "curriculum/terrain_level/Flat" in m]
    assert levels and all(1.0 <= v <= 10.0 for v in levels)
    assert any("curriculum/terrain_level/Gap" in m for m in metrics)
    assert any("curriculum/lin_vel_x_max/Flat" in m for m in metrics)
