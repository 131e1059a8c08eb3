"""`actors.wait_for_new_params` and PPO epochs end to end: a real `dpnet run` of the Go1 on flat ground.

With one actor whose unroll fills a batch, waiting for new parameters makes every batch on-policy (lag 0
at every update); with a batch that needs two of its unrolls the wait ends (timeout, or the learner's
re-publication of unchanged weights) instead of deadlocking the run; with two actors, one of them stopped
for seconds, the other is not released early (the learner holds its unroll), so the batches stay
on-policy; with ``actors.lead_unrolls: 1`` an actor runs one unroll ahead and every batch has lag 1. The runs use the privileged critic block (``privileged_obs`` + ``model.actor_obs``) and
several gradient steps per batch (``learner.epochs`` x ``learner.minibatches``).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from benchmarks.common import read_metrics

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

CONFIG = """
name: on-policy
seed: 2
tasks:
  - id: dpnet/Go1-Flat-v0
    name: Flat
    type: walking
    env_kwargs: {{privileged_obs: true}}
env:
  observation: proprio-scandots
actors:
  count: 1
  envs_per_actor: 8
  unroll_length: 8
  wait_for_new_params: true
  param_wait_s: {wait}
learner:
  batch_size: {batch}
  epochs: 2
  minibatches: 2
  reward_clip: null
  log_every_s: 0.5
loss: {{policy_loss: ppo-clip, normalize_advantages: true, reduction: mean}}
optimizer: {{name: adam, lr: 3.0e-4, eps: 1.0e-8, grad_clip: 1.0, lr_schedule: adaptive-kl}}
model: {{arch: mlp, hidden: [32], normalize_obs: true, actor_obs: 921}}
curriculum:
  steps_per_task: {steps}
"""


def _run(tmp_path: Path, name: str, **fmt) -> tuple[dict, list[dict], Path]:
    cfg = tmp_path / f"{name}.yaml"
    cfg.write_text(CONFIG.format(**fmt))
    run_dir = tmp_path / name
    proc = subprocess.run([sys.executable, "-m", "deploy.cli", "run", str(cfg), "--run-dir", str(run_dir)],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    records = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines() if line.strip()]
    return summary, [r for r in records if "perf/policy_lag_max" in r], run_dir


def test_waiting_actors_make_every_batch_on_policy(tmp_path: Path) -> None:
    summary, records, run_dir = _run(tmp_path, "sync", wait=10.0, batch=8, steps=3200)
    assert summary["state"] == "finished" and summary["env_steps"] >= 3200
    assert records and all(r["perf/policy_lag_max"] == 0.0 for r in records)
    assert all(r["protocol/dropped_lag"] == 0 for r in records)
    trained = [r for r in records if "loss/gradient_steps" in r]
    assert trained and all(r["loss/gradient_steps"] == 4.0 for r in trained)  # 2 epochs x 2 minibatches
    # eval-tlr rebuilds the robot the policy was trained with: here with the 936-value privileged observation
    out = tmp_path / "tlr.json"
    proc = subprocess.run([sys.executable, "-m", "deploy.cli", "eval-tlr", str(run_dir), "--terrain", "flat",
                           "--agents", "10", "--max-steps", "20", "--json", str(out)],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-3000:]
    res = json.loads(out.read_text())
    assert res["env_config"] == f"{run_dir / 'config.yaml'} (task Flat)"
    assert set(res["terrains"]) == {"flat"} and 0.0 <= res["avg_tlr"] <= 10.0
    assert "flat         TLR" in proc.stdout


def test_an_actor_with_a_lead_of_one_collects_while_the_learner_trains(tmp_path: Path) -> None:
    # actors.lead_unrolls: 1, one actor whose unroll fills a batch: it starts its next unroll as soon as at
    # most one of its unrolls is untrained at the learner, on the weights it holds. So it collects unroll
    # k+1 while the learner trains on unroll k, and once that pipeline runs every batch is trained exactly
    # one version after the weights that made it: lag 1, never more, nothing dropped for lag
    text = CONFIG.format(wait=10.0, batch=8, steps=3200).replace("  param_wait_s: 10.0\n",
                                                                   "  param_wait_s: 10.0\n  lead_unrolls: 1\n")
    (tmp_path / "lead.yaml").write_text(text)
    run_dir = tmp_path / "lead"
    proc = subprocess.run([sys.executable, "-m", "deploy.cli", "run", str(tmp_path / "lead.yaml"), "--run-dir",
                           str(run_dir)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["state"] == "finished" and summary["env_steps"] >= 3200
    records = [r for r in read_metrics(str(run_dir)) if "perf/policy_lag_max" in r and r.get("perf/updates", 0) > 4]
    assert records and all(r["perf/policy_lag_max"] == 1.0 for r in records), \
        [(r["perf/updates"], r["perf/policy_lag_mean"], r["perf/policy_lag_max"]) for r in records]
    assert records[-1]["perf/policy_lag_mean"] == 1.0
    assert all(r["protocol/dropped_lag"] == 0 for r in records)


@pytest.mark.parametrize("wait, steps", [(0.2, 1600), (120.0, 800)])
def test_a_batch_larger_than_one_unroll_does_not_stall_the_waiting_actor(tmp_path: Path, wait: float,
                                                                          steps: int) -> None:
    # one actor, two of its unrolls per batch: after the first, no new parameters can come. The wait ends
    # at param_wait_s (0.2 s) or, with a wait far longer than this test may take (12 unrolls x 120 s), when
    # the idle learner re-publishes the same weights (about once a second: hence the shorter run)
    summary, records, _ = _run(tmp_path, f"wait{wait:g}", wait=wait, batch=16, steps=steps)
    assert summary["state"] == "finished" and summary["env_steps"] >= steps
    # the second unroll of each batch was made with the same parameters as the first
    assert records and max(r["perf/policy_lag_max"] for r in records) <= 1.0


# a 20-step time limit ends episodes on both tasks in every 40-step visit (8 envs x 40 = the 320-step
# rotation), so each task reports returns whatever the untrained robots do (falls alone left one task
# without a finished episode in a CI run)
ROTATING = CONFIG.replace("""    env_kwargs: {{privileged_obs: true}}
""", """    env_kwargs: {{privileged_obs: true}}
    max_episode_steps: 20
  - id: dpnet/Go1-Flat-v0
    name: Flat-B
    type: walking
    env_kwargs: {{privileged_obs: true}}
    max_episode_steps: 20
""").replace("""curriculum:
  steps_per_task: {steps}
""", """curriculum:
  stages:
    - {{name: both, steps: {steps}, rotate_every_steps: 320, tasks: [{{task: Flat}}, {{task: Flat-B}}]}}
""")


def test_moving_between_parked_tasks_keeps_every_batch_on_policy(tmp_path: Path) -> None:
    # one actor rotating over two tasks every 5 batches: it parks each task and resumes it, and the unroll
    # of a task it moves to waits for weights newer than its previous task's last unroll (per actor, not
    # per task), so no move queues an extra unroll on old weights
    cfg = tmp_path / "rot.yaml"
    cfg.write_text(ROTATING.format(wait=10.0, batch=8, steps=3200))
    run_dir = tmp_path / "rot"
    proc = subprocess.run([sys.executable, "-m", "deploy.cli", "run", str(cfg), "--run-dir", str(run_dir)],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:]
    records = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines() if line.strip()]
    lags = [r["perf/policy_lag_max"] for r in records if "perf/policy_lag_max" in r]
    assert lags and max(lags) == 0.0
    trained = {k.split("/")[1] for r in records for k in r if k.startswith("train/") and k.endswith("/return")}
    assert trained == {"Flat", "Flat-B"}
    log = (run_dir / "logs" / "actor-0.log").read_text()
    # built once each (3200 steps / 320 = 10 moves): every later visit resumed the parked task
    assert log.count("running Flat (") == 1 and log.count("running Flat-B (") == 1


def _lag_records(run_dir: Path) -> list[dict]:
    """The run's training records so far (``benchmarks.common.read_metrics``: a half-written line is skipped)."""
    return [r for r in read_metrics(str(run_dir)) if "perf/policy_lag_max" in r]


def test_a_stalled_actor_leaves_the_waiting_one_waiting_and_batches_on_policy(tmp_path: Path, dpnet_popen,
                                                                              wait_for) -> None:
    # two actors, one unroll of each per batch. actor-1 is stopped (SIGSTOP) for longer than two of the idle
    # learner's re-publishes. The learner holds actor-0's unroll for the next batch, so its re-publishes do
    # not list actor-0 as needed: actor-0 keeps waiting for new weights. Released on the unchanged weights,
    # it would send a second unroll on them; that unroll fills the batch, actor-1's unroll goes into the
    # next one a version late, and from then on every batch carries one such unroll (each version takes two
    # unrolls and receives two): policy lag 1 for the rest of the run (as it was before the learner said
    # whom it needs). Re-publishes actor-1 reads late, after it continues, were sent before its unroll
    # arrived: they do not release it a second time on the same weights
    cfg = tmp_path / "two.yaml"
    cfg.write_text(CONFIG.format(wait=30.0, batch=16, steps=100_000_000).replace("count: 1", "count: 2"))
    run_dir = tmp_path / "two"
    p = dpnet_popen(str(cfg), "--run-dir", str(run_dir))
    out = ""
    try:
        def running(what: str, pred) -> bool:
            assert p.poll() is None, f"the run ended while waiting for {what}: {p.stdout.read()[-3000:]}"
            return pred()

        wait_for("training", lambda: running("training", lambda: sum(
            r.get("perf/updates", 0) > 0 for r in _lag_records(run_dir)) >= 2), 90.0, 0.2)
        pid = json.loads((run_dir / "supervisor.json").read_text())["actors"]["actor-1"]["pids"][-1]
        os.kill(pid, signal.SIGSTOP)  # 3.5 s: three re-publishes, inside the 5 s liveness window
        time.sleep(3.5)
        os.kill(pid, signal.SIGCONT)
        stalled = max(r["perf/updates"] for r in _lag_records(run_dir))
        wait_for("40 more updates", lambda: running("40 more updates", lambda: max(
            r["perf/updates"] for r in _lag_records(run_dir)) >= stalled + 40), 90.0, 0.2)
        p.send_signal(signal.SIGINT)
        out, _ = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, out[-3000:]
    recs = _lag_records(run_dir)
    after = [r for r in recs if r["perf/updates"] > stalled]
    assert after and all(r["perf/policy_lag_max"] == 0.0 for r in after), \
        [(r["perf/updates"], r["perf/policy_lag_max"]) for r in after]
    assert max(r["protocol/dropped_lag"] for r in recs) == 0
