"""The one metrics stream, written and read back: JSON lines and TensorBoard events hold the same values.

``real_run_dir`` (tests/conftest.py) is a short real `dpnet run`, made once per test session.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from learner.run.metrics import JsonlSink, MultiSink, TensorBoardSink, read_jsonl

def _scalars(logdir: Path) -> dict[str, list[tuple[int, float]]]:
    acc = EventAccumulator(str(logdir), size_guidance={"scalars": 0})
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def _numeric(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def test_sinks_write_values_that_read_back_identically(tmp_path: Path) -> None:
    sinks = MultiSink([JsonlSink(str(tmp_path / "metrics.jsonl")), TensorBoardSink(str(tmp_path / "tb"))])
    written = [(0, {"perf/sps": 12.5, "loss/total": -0.25, "actors/alive": 2, "curriculum/task": "Room"}),
               (40, {"perf/sps": 1234.0625, "loss/total": float("nan"), "actors/alive": True,
                     "curriculum/task": "Corridor"}),
               (80, {"perf/sps": 0.0, "loss/total": 3.0, "actors/alive": 0, "curriculum/task": "Room"})]
    for step, values in written:
        sinks.write(step, values)
    sinks.close()
    recs = read_jsonl(str(tmp_path / "metrics.jsonl"))
    assert [r["step"] for r in recs] == [0, 40, 80]
    assert [r["curriculum/task"] for r in recs] == ["Room", "Corridor", "Room"]
    assert [r["perf/sps"] for r in recs] == [12.5, 1234.0625, 0.0]
    assert [r["loss/total"] for r in recs] == [-0.25, None, 3.0]  # NaN is written as null
    assert [r["actors/alive"] for r in recs] == [2, 1, 0]  # bool as int
    tb = _scalars(tmp_path / "tb")
    assert set(tb) == {"perf/sps", "loss/total", "actors/alive"}  # strings are not scalars
    assert tb["perf/sps"] == [(0, 12.5), (40, 1234.0625), (80, 0.0)]
    assert tb["loss/total"] == [(0, -0.25), (80, 3.0)]  # the null is skipped, not written as 0
    assert tb["actors/alive"] == [(0, 2.0), (40, 1.0), (80, 0.0)]


def test_a_real_run_writes_the_same_records_to_jsonl_and_tensorboard(real_run_dir: Path, real_run_steps: int) -> None:
    recs = read_jsonl(str(real_run_dir / "metrics.jsonl"))
    assert len(recs) >= 2
    summary = json.loads((real_run_dir / "summary.json").read_text())
    assert recs[-1]["step"] == summary["env_steps"] >= real_run_steps
    for key in ("perf/sps", "perf/learner_samples_per_s", "perf/policy_lag_mean", "perf/policy_lag_max",
                "loss/pg", "loss/baseline", "loss/entropy", "loss/total", "grad/norm", "actors/alive",
                "actors/restarts", "protocol/received", "protocol/dropped_lag", "protocol/rejected",
                "train/Room-Random-5x5/return", "curriculum/progress"):
        assert key in recs[-1], key
    assert recs[-1]["curriculum/task"] == "Room-Random-5x5"
    assert recs[-1]["curriculum/progress"] == 1.0
    tb = _scalars(real_run_dir / "tb")
    numeric = {k for r in recs for k, v in r.items() if _numeric(v) and k not in ("step", "time")}
    assert set(tb) == numeric
    for key in numeric:
        expected = [(r["step"], float(np.float32(r[key]))) for r in recs if _numeric(r.get(key))]
        got = [(s, float(v)) for s, v in tb[key]]
        assert [s for s, _ in got] == [s for s, _ in expected], key
        for (_, g), (_, e) in zip(got, expected):
            assert math.isclose(g, e, rel_tol=1e-6, abs_tol=1e-6), (key, g, e)
