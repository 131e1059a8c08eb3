"""A short real `dpnet run` with a recurrent core: MiniHack, glyph-crop, ``core: {kind: lstm, hidden: 32}``.

The actor sends each unroll's initial core state, the learner's spec requires it in the model's shapes:
the run must train to the end with no unroll rejected and a sane policy lag.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from learner.transport.accounting import FATES

pytestmark = [pytest.mark.slow, pytest.mark.timeout(180)]

# The actor waits for each new version before its next unroll (actors.wait_for_new_params), so the lag bound
# below holds by design: a free-running actor's lag depends on how fast it runs beside the learner (it was 2
# on a quiet host and up to 14 once the env step got faster on a loaded one), which a test cannot fix.
CONFIG = {"name": "tiny-lstm", "seed": 2, "steps_per_task": 4000, "model": {"core": {"kind": "lstm", "hidden": 32}}}


def test_a_recurrent_run_trains_to_the_end_without_rejections(tmp_path: Path, tiny_config, dpnet_run_to_end) -> None:
    text = tiny_config(**CONFIG).replace("unroll_length: 10", "unroll_length: 10\n  wait_for_new_params: true")
    assert "wait_for_new_params: true" in text
    run_dir = dpnet_run_to_end(text, tmp_path / "run")
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["state"] == "finished" and summary["env_steps"] >= 4000
    acc = json.loads((run_dir / "accounting.json").read_text())
    assert acc["malformed"] == 0
    for key, s in acc["senders"].items():
        assert s["rejected"] == 0, (key, s)
        assert s["received"] == sum(s[f] for f in FATES), (key, s)
        assert s["batched"] > 0, (key, s)
    records = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines() if line.strip()]
    lags = [r["perf/policy_lag_max"] for r in records if "perf/policy_lag_max" in r]
    assert lags and max(lags) <= 2  # one actor that waits for each version: at most a version behind
    assert max(r.get("perf/updates", 0) for r in records) >= 90
