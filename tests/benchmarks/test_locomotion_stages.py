"""benchmarks/locomotion_stages.py: per-stage SPS, lag and lr from a run's records, against figures worked
out by hand, and on a real run's metrics.jsonl."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.common import read_metrics
from benchmarks.locomotion_stages import format_summary, stage_summary


def _rec(step: int, t: float, stage: str | None, lag: float, lr: float, **extra) -> dict:
    r = {"step": step, "time": t, "perf/updates": step // 100, "perf/policy_lag_mean": lag, "perf/policy_lag_max": 2 * lag, "loss/lr": lr, **extra}
    if stage is not None:
        r["curriculum/stage"] = stage
    return r


def test_each_stage_runs_from_the_last_record_before_it() -> None:
    recs = [_rec(100, 10.0, "walk", 0.0, 1e-3, **{"curriculum/terrain_level/Flat": 1.5}),
            _rec(300, 12.0, "walk", 0.0, 3e-3, **{"curriculum/terrain_level/Flat": 2.5}),
            {"step": 300, "time": 12.5, "eval/Flat/return": 4.0},  # an evaluation round's record
            _rec(500, 14.0, "parkour", 1.0, 2e-4),
            _rec(600, 16.0, "parkour", 0.5, 1e-4),
            _rec(1000, 20.0, "parkour", 0.0, 4e-4, **{"curriculum/terrain_level/Gap": 0.5})]
    walk, parkour = stage_summary(recs)
    # walk: from its own first record (100 steps at t=10) to its last: 200 steps in 2 s
    assert walk["stage"] == "walk" and walk["steps"] == [100, 300] and walk["wall_s"] == 2.0 and walk["sps"] == 100.0
    assert walk["lag_mean"] == 0.0 and walk["lag_max"] == 0.0 and walk["lr_median"] == pytest.approx(2e-3)
    assert walk["levels"] == {"Flat": 2.5}
    # parkour: from walk's last record (300 at t=12): 700 steps in 8 s; lags 1, 0.5, 0; lr 2e-4, 1e-4, 4e-4
    assert parkour["steps"] == [300, 1000] and parkour["wall_s"] == 8.0 and parkour["sps"] == 87.5
    assert parkour["lag_mean"] == 0.5 and parkour["lag_max"] == 2.0 and parkour["lr_median"] == pytest.approx(2e-4)
    assert parkour["levels"] == {"Gap": 0.5}
    text = format_summary([walk, parkour])
    assert text.splitlines()[2].split()[:2] == ["parkour", "300-1,000"]


def test_a_stage_met_twice_is_two_entries_and_no_records_give_none() -> None:
    recs = [_rec(10, 1.0, "a", 0, 1e-3), _rec(20, 2.0, "b", 0, 1e-3), _rec(30, 3.0, "a", 0, 1e-3)]
    assert [s["stage"] for s in stage_summary(recs)] == ["a", "b", "a"]
    unnamed = stage_summary([_rec(10, 1.0, None, 0, 1e-3), _rec(30, 2.0, None, 0, 1e-3)])
    assert [(s["stage"], s["sps"]) for s in unnamed] == [("run", 20.0)]
    assert stage_summary([]) == []
    # records after the budget was spent span no steps: no rate, rather than 0 (the first stage's window
    # begins at its first record)
    done = stage_summary([_rec(2000, 1.0, None, 0, 1e-3), _rec(2000, 2.0, None, 0, 1e-3)])
    assert [(s["steps"], s["sps"]) for s in done] == [([2000, 2000], None)]


@pytest.mark.timeout(300)
def test_on_a_real_run(tmp_path: Path, tiny_config) -> None:
    cfg = tmp_path / "c.yaml"
    cfg.write_text(tiny_config("st", 1, 2000))
    run_dir = tmp_path / "run"
    subprocess.run([sys.executable, "-m", "deploy.cli", "run", str(cfg), "--run-dir", str(run_dir)], check=True,
                   stdout=subprocess.DEVNULL, timeout=240)
    stages = stage_summary(read_metrics(str(run_dir)))
    assert stages and all(s["sps"] is None or s["sps"] > 0 for s in stages)
    assert stages[-1]["steps"][1] >= 2000 and all(s["lr_median"] is not None for s in stages)
    out = subprocess.run([sys.executable, "benchmarks/locomotion_stages.py", str(run_dir)], check=True,
                         capture_output=True, text=True).stdout
    assert out.splitlines()[1].split()[:2] == ["stage", "steps"]
