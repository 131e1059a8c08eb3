"""Suite-wide settings and shared fixtures.

One torch thread per test process (tiny ops are far slower with 2 threads on a shared 2-core machine);
real processes started by tests set their own threads. ``real_run_dir``: one short real `dpnet run`
per session, reused by the metrics, watch, report and analyze tests."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread():
    saved = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(saved)


REAL_RUN_CONFIG = """
name: tiny
seed: 1
tasks:
  - id: MiniHack-Room-Random-5x5-v0
    type: room
env:
  observation: glyph-crop
actors:
  count: 1
  envs_per_actor: 4
  unroll_length: 10
learner:
  batch_size: 4
  log_every_s: 1
model:
  arch: cnn
  channels: [8, 8]
  hidden: [32]
curriculum:
  steps_per_task: 6000
"""


def make_real_run(base: Path) -> Path:
    """Run the tiny config once under ``base/real-run`` (reused if it already finished there)."""
    run_dir = base / "real-run"
    if (run_dir / "summary.json").exists():
        return run_dir
    cfg = base / "tiny.yaml"
    cfg.write_text(REAL_RUN_CONFIG)
    proc = subprocess.run([sys.executable, "-m", "deploy.cli", "run", str(cfg), "--run-dir", str(run_dir)],
                          capture_output=True, text=True, timeout=150)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert (run_dir / "summary.json").exists(), proc.stderr[-3000:]
    return run_dir


@pytest.fixture(scope="session")
def real_run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The directory of one short real run, shared by every test module of the session."""
    return make_real_run(tmp_path_factory.getbasetemp())


@pytest.fixture
def nle_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Point tempfile (where NLE makes its per-env ``nle*`` dirs) at a private directory and return it,
    so a test can check that closing its envs left none behind (``not any(nle_tmp.glob("nle*"))``)."""
    import tempfile

    root = tmp_path / "tmp"
    root.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(root))
    return root


def build_trajectory(spec, E: int = 2, *, run_id: str = "run", task: str = "t", sender: str = "s",
                     incarnation: int = 0, seq: int = 0, version: int = 0, seed: int = 0, trunc_at=(),
                     terminated_at=(), legal=None, episodes=(), core_state=None):
    """A well-formed :class:`~protocol.trajectory.Trajectory` of ``E`` columns fitting ``spec``.

    Observations count up from ``seed`` (so columns of different unrolls are told apart), actions are
    drawn from ``legal`` (categorical: default all actions; the mask marks exactly those), rewards are
    column index + ``seed``; ``trunc_at`` / ``terminated_at`` list ``(t, e)`` steps that end an episode.
    """
    import numpy as np

    from protocol.trajectory import Trajectory

    T, shape = spec.unroll_length, tuple(spec.obs_shape)
    rng = np.random.default_rng(seed)
    size = (T + 1) * E * int(np.prod(shape, dtype=np.int64))
    obs = ((seed + np.arange(size)) % 100).reshape(T + 1, E, *shape).astype(spec.obs_dtype)
    trunc, term = np.zeros((T, E), bool), np.zeros((T, E), bool)
    for t, e in trunc_at:
        trunc[t, e] = True
    for t, e in terminated_at:
        term[t, e] = True
    mask = None
    if spec.head == "categorical":
        legal = list(range(spec.num_actions)) if legal is None else list(legal)
        mask = np.zeros(spec.num_actions, bool)
        mask[legal] = True
        actions = rng.choice(legal, size=(T, E)).astype(np.int64)
        logp = np.full((T, E), -np.log(len(legal)), np.float32)
    else:
        actions = rng.standard_normal((T, E, spec.num_actions)).astype(np.float32)
        logp = rng.standard_normal((T, E)).astype(np.float32)
    return Trajectory(
        run_id=run_id, task=task, sender=sender, incarnation=incarnation, seq=seq, policy_version=version,
        obs=obs, actions=actions, behaviour_logp=logp,
        rewards=np.tile(np.arange(E, dtype=np.float32) + seed, (T, 1)), terminated=term, truncated=trunc,
        trunc_obs=np.full((len(trunc_at), *shape), seed % 100, spec.obs_dtype),
        trunc_index=np.asarray(list(trunc_at), np.int32).reshape(-1, 2), mask=mask, episodes=tuple(episodes),
        core_state=core_state)


@pytest.fixture
def make_trajectory():
    """The one builder of test unrolls: ``make_trajectory(spec, E, run_id=..., task=..., ...)`` (see
    :func:`build_trajectory`)."""
    return build_trajectory
