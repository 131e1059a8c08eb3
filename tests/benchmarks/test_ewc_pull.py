"""benchmarks/ewc_pull.py: the per-visit medians of EWC's pull, and a clear refusal of runs that never logged it."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from benchmarks.common import ROOT
from benchmarks.ewc_pull import visits


def _rec(step: int, index: int, active: int, share: float, **extra: float) -> dict:
    return {"step": step, "curriculum/task_index": index, "curriculum/task": f"t{index}",
            "curriculum/regularizer_active": active, "loss/ewc": 10 * share, "loss/ewc_grad_norm": 2 * share,
            "loss/ewc_grad_share": share, "loss/ewc_grad_dominant": share / 2, "loss/pg": -5.0,
            "grad/norm": 40.0, **extra}


def test_visits_take_medians_over_the_records_with_the_penalty_on() -> None:
    recs = [_rec(100, 0, 0, 0.0), _rec(200, 0, 0, 0.0),
            _rec(300, 1, 0, 0.0),  # the first record of visit 1 still carries the last inactive update
            _rec(400, 1, 1, 0.1), _rec(500, 1, 1, 0.3), _rec(600, 1, 1, 0.2),
            {"step": 650, "eval/t0/return": 1.0},  # an evaluation record: no curriculum fields
            _rec(700, 2, 1, 0.4)]
    rows = visits(recs)
    assert [r["index"] for r in rows] == [0, 1, 2]
    first, second, third = rows
    assert first["active_records"] == 0 and first["share"] is None and first["dominant"] is None
    assert (second["first_step"], second["last_step"], second["records"], second["active_records"]) == (300, 600, 4, 3)
    assert second["share"] == 0.2 and second["dominant"] == 0.1 and second["ewc"] == 2.0
    assert second["pull_norm"] == 0.4 and second["grad_norm"] == 40.0 and second["pg"] == -5.0
    assert third["share"] == 0.4 and third["task"] == "t2"


def test_the_script_reads_runs_and_refuses_one_without_the_pull(tmp_path: Path) -> None:
    good, old = tmp_path / "good", tmp_path / "old"
    good.mkdir()
    old.mkdir()
    with open(good / "metrics.jsonl", "w") as f:
        for r in (_rec(100, 0, 0, 0.0), _rec(200, 1, 1, 0.25)):
            f.write(json.dumps(r) + "\n")
        f.write('{"step": 3')  # a half-written last line is skipped
    (old / "metrics.jsonl").write_text(json.dumps({"step": 5, "curriculum/task_index": 0, "loss/ewc": 0.0}) + "\n")
    script = str(Path(ROOT) / "benchmarks" / "ewc_pull.py")
    out = tmp_path / "pull"
    res = subprocess.run([sys.executable, script, str(good), "--label", "g", "--out", str(out)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    data = json.loads((tmp_path / "pull.json").read_text())
    assert data["runs"]["g"]["visits"][1]["share"] == 0.25 and (tmp_path / "pull.png").stat().st_size > 0
    res = subprocess.run([sys.executable, script, str(good), str(old), "--out", str(out)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "no loss/ewc_grad_share" in res.stderr and str(old) in res.stderr
    res = subprocess.run([sys.executable, script, str(good), "--label", "a", "b"], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 2 and "2 names for 1 run directories" in res.stderr
