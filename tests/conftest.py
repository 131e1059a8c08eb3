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
