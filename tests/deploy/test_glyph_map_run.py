"""`env.observation: glyph-map` end to end: `dpnet model-info` names the branched trunk, and a short real
`dpnet run` with a DPNet-CNN on the packed map + crop + blstats observation trains (with the new-cells
exploration bonus on, whose per-episode extra the learner logs)."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from deploy.model_info import model_info_text

REPO = Path(__file__).resolve().parents[2]

CONFIG = {"name": "glyph-map", "seed": 5, "steps_per_task": 600,
          "env": {"observation": "glyph-map", "exploration_bonus": 0.05, "exploration_stop": "goal_seen"},
          "learner": {"max_policy_lag": 50},
          "model": {"arch": "dpnet-cnn", "embedding_dim": 4, "block_convs": 1, "pool": [3, 3], "hidden": [16], "span": 1,
                    "gate_hidden": 8, "shared_trunk": True,
                    "glyph_map": {"crop_channels": [4], "blstats_hidden": [8], "map_pool": [5, 4]}}}


def test_model_info_names_the_branched_map_trunk() -> None:
    text = model_info_text(str(REPO / "curricula" / "models" / "minihack-quick-glyph-map.yaml"))
    assert "parameters: 270,785" in text and "obs (1767,) int16" in text
    assert "map trunk (branched: DPNet's shortcuts, self-dilation and gates live here) 124,256" in text
    assert "merged MLP 43,584" in text and "F_0 [16, 21, 79]" in text
    plain = model_info_text(str(REPO / "curricula" / "models" / "ablations" / "minihack-quick-glyph-map-plain.yaml"))
    assert "parameters: 258,337" in plain and "map trunk (plain convs) 83,136" in plain


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_a_short_glyph_map_run_trains(tmp_path: Path, tiny_config, dpnet_run_to_end) -> None:
    run_dir = dpnet_run_to_end(tiny_config(**CONFIG), tmp_path / "run")
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["state"] == "finished" and summary["env_steps"] >= 600
    records = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines() if line.strip()]
    assert max(r.get("perf/updates", 0) for r in records) >= 5
    losses = [r["loss/total"] for r in records if "loss/total" in r]
    assert losses and all(abs(x) < 1e6 for x in losses)
    # the new-cells bonus reached the actors (its per-episode extra is logged) and the returns stay the task's
    bonus = [v for r in records for k, v in r.items() if k.startswith("train/") and k.endswith("/reward/exploration")]
    assert bonus and all(0.0 <= v <= 0.05 * 21 * 79 for v in bonus)
    assert all(v <= 1.0 for r in records for k, v in r.items() if k.startswith("train/") and k.endswith("/return"))
    acc = json.loads((run_dir / "accounting.json").read_text())
    assert acc["malformed"] == 0 and all(s["rejected"] == 0 for s in acc["senders"].values())
