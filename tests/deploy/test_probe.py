"""`dpnet probe`: tasks without a direct reward are trained alone and get one; given rewards stay."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from curricula.loader import load_config

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]


def test_probe_fills_in_missing_direct_rewards(tmp_path: Path) -> None:
    cfg = tmp_path / "c.yaml"
    cfg.write_text("""
name: probe-test
tasks:
  - {id: MiniHack-Room-Random-5x5-v0, type: room}
  - {id: MiniHack-Room-Dark-5x5-v0, type: room, direct_reward: 0.5}
actors: {count: 1, envs_per_actor: 4, unroll_length: 10}
learner: {batch_size: 4, log_every_s: 0.5}
model: {arch: cnn, channels: [4], hidden: [16]}
curriculum: {order: atomic-to-compositional, steps_per_task: 100}
""")
    out = subprocess.run([sys.executable, "-m", "deploy.cli", "probe", str(cfg), "--steps", "3000",
                          "--runs-root", str(tmp_path / "runs")], capture_output=True, text=True, timeout=200)
    assert out.returncode == 0, out.stdout + out.stderr
    probed = load_config(str(tmp_path / "c.probed.yaml"))
    rewards = {t.label: t.direct_reward for t in probed.tasks}
    assert rewards["Room-Dark-5x5"] == 0.5  # given: used as is
    assert rewards["Room-Random-5x5"] is not None and -1.0 <= rewards["Room-Random-5x5"] <= 1.0
    assert "Room-Dark-5x5: direct reward +0.500 (given)" in out.stdout
    assert "atomic-to-compositional order:" in out.stdout
    assert not (tmp_path / "runs" / "probe-Room-Dark-5x5").exists()  # nothing trained for a given reward


@pytest.mark.parametrize("text, expected", [
    ("name: x\ntasks: [a\n", "not valid YAML at line 3"),
    ("- 1\n- 2\n", "expected a mapping at the top level"),
])
def test_probe_names_the_file_on_bad_yaml(tmp_path: Path, text: str, expected: str) -> None:
    """Broken YAML is a one-line `dpnet: error: FILE: ...`, as for run and check, not a traceback."""
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(text)
    out = subprocess.run([sys.executable, "-m", "deploy.cli", "probe", str(cfg), "--runs-root", str(tmp_path)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode != 0
    assert out.stderr.strip().splitlines() == [out.stderr.strip().splitlines()[-1]], out.stderr
    assert out.stderr.startswith(f"dpnet: error: {cfg}: <top level>: {expected}"), out.stderr
