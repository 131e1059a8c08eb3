"""`env.observation: glyph-map` end to end: `dpnet model-info` names the branched trunk, and a short real
`dpnet run` with a DPNet-CNN on the packed map + crop + blstats observation trains."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from deploy.model_info import model_info_text

REPO = Path(__file__).resolve().parents[2]

CONFIG = """
name: glyph-map
seed: 5
tasks:
  - id: MiniHack-Room-Random-5x5-v0
    type: room
env:
  observation: glyph-map
actors:
  count: 1
  envs_per_actor: 4
  unroll_length: 10
learner:
  batch_size: 4
  max_policy_lag: 50
  log_every_s: 1
model:
  arch: dpnet-cnn
  embedding_dim: 4
  channels: [8, 8]
  block_convs: 1
  pool: [3, 3]
  hidden: [16]
  span: 1
  gate_hidden: 8
  shared_trunk: true
  glyph_map: {crop_channels: [4], blstats_hidden: [8], map_pool: [5, 4]}
curriculum:
  steps_per_task: 600
"""


def test_model_info_names_the_branched_map_trunk() -> None:
    text = model_info_text(str(REPO / "curricula" / "models" / "minihack-quick-glyph-map.yaml"))
    assert "parameters: 270,785" in text and "obs (1767,) int16" in text
    assert "map trunk (branched: DPNet's shortcuts, self-dilation and gates live here) 124,256" in text
    assert "merged MLP 43,584" in text and "F_0 [16, 21, 79]" in text
    plain = model_info_text(str(REPO / "curricula" / "models" / "ablations" / "minihack-quick-glyph-map-plain.yaml"))
    assert "parameters: 258,337" in plain and "map trunk (plain convs) 83,136" in plain


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_a_short_glyph_map_run_trains(tmp_path: Path) -> None:
    cfg = tmp_path / "glyph-map.yaml"
    cfg.write_text(CONFIG)
    run_dir = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "deploy.cli", "run", str(cfg), "--run-dir", str(run_dir)],
                          check=False, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=150)
    assert proc.returncode == 0, proc.stdout[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["state"] == "finished" and summary["env_steps"] >= 600
    records = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines() if line.strip()]
    assert max(r.get("perf/updates", 0) for r in records) >= 5
    losses = [r["loss/total"] for r in records if "loss/total" in r]
    assert losses and all(abs(x) < 1e6 for x in losses)
    acc = json.loads((run_dir / "accounting.json").read_text())
    assert acc["malformed"] == 0 and all(s["rejected"] == 0 for s in acc["senders"].values())
