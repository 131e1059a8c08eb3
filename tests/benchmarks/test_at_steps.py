"""benchmarks/at_steps.py: a run's curve from its directory or its kept copy, and the drawn figure."""
from __future__ import annotations

import json
import os

from benchmarks.at_steps import plot_curves, run_curve


def test_run_curve_reads_the_run_directory_then_the_kept_curve(tmp_path) -> None:
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    recs = [{"step": 10, "train/T/return": 0.1, "train/T/success": 0.5}, {"step": 20, "loss/total": 1.0},
            {"step": 30, "train/T/return": 0.3}]
    (run_dir / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs) + '{"step": 4')
    kept = [[5, 0.0, 0.0]]
    assert run_curve({"run_dir": str(run_dir), "curve": kept}, "T") == [[10, 0.1, 0.5], [30, 0.3, None]]
    assert run_curve({"run_dir": str(tmp_path / "gone"), "curve": kept}, "T") == kept
    assert run_curve({"run_dir": None}, "T") == []


def test_plot_curves_writes_a_png(tmp_path) -> None:
    out = tmp_path / "c.png"
    plot_curves({"a": [[[0, -1.0, 0.3], [10, 0.0, None]]], "b": [[[0, 0.0, 0.5]], []]}, "T", str(out))
    assert os.path.getsize(out) > 1000 and out.read_bytes()[:4] == b"\x89PNG"
