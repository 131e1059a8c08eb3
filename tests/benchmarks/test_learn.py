"""benchmarks/learn.py's summaries of a run's metrics: the first crossing and the late plateau."""
from __future__ import annotations

from benchmarks.learn import curve, evaluation_rounds, first_crossing, late_evaluation, late_window


def _records(rows: list[tuple[int, float | None, float | None, int]]) -> list[dict]:
    out = []
    for i, (step, ret, succ, episodes) in enumerate(rows):
        r = {"step": step, "time": 100.0 + i, "train/T/episodes": episodes}
        if ret is not None:
            r["train/T/return"] = ret
        if succ is not None:
            r["train/T/success"] = succ
        out.append(r)
    return out


def test_late_window_averages_the_records_of_the_last_third() -> None:
    m = _records([(0, None, None, 0), (300, -1.0, 0.2, 50), (600, 0.0, 0.5, 120),
                  (900, 1.0, 0.8, 200), (1200, 0.5, None, 260)])
    late = late_window(m, "T")
    # the last third of 1,200 steps starts at step 800: the records at 900 and 1,200
    assert late == {"return": 0.75, "success": 0.8, "records": 2}
    assert late_window(m, "T", fraction=1.0)["records"] == 4
    assert late_window(m, "other") == {"return": None, "success": None, "records": 0}


def test_first_crossing_needs_enough_episodes() -> None:
    m = _records([(100, 0.99, 1.0, 20), (200, 0.5, 0.5, 110), (300, 0.96, 1.0, 150)])
    assert first_crossing(m, "T", 0.95) == (300, 2.0)
    assert first_crossing(m, "T", 0.95, min_episodes=10) == (100, 0.0)
    assert first_crossing(m, "T", 0.99, t0=90.0) is None


def test_curve_keeps_the_task_records_thinned() -> None:
    m = _records([(s, s / 1000, 0.5, 100) for s in range(0, 1000, 10)] + [(2000, None, None, 0)])
    rows = curve(m, "T", points=10)
    assert len(rows) == 10 and rows[0] == [0, 0.0, 0.5] and rows[1][0] == 100
    assert curve(m, "other") == []


def test_evaluation_rounds_and_their_late_third(tmp_path) -> None:
    import json

    assert evaluation_rounds(str(tmp_path), "T") == [] and late_evaluation([])["success"] is None
    rounds = [{"step": 0, "tasks": {"T": {"return": 0.0, "success": 0.0, "episodes": 0}}},  # no episodes: skipped
              {"step": 400, "tasks": {"T": {"return": -1.0, "success": 0.25, "episodes": 8}}},
              {"step": 900, "tasks": {"T": {"return": 0.5, "success": 0.5, "episodes": 10}, "U": {}}},
              {"step": 1200, "tasks": {"T": {"return": 0.2, "success": 0.8, "episodes": 30}}},
              {"step": 1300, "tasks": {"U": {"return": 1.0, "success": 1.0, "episodes": 4}}}]
    (tmp_path / "evaluations.json").write_text(json.dumps(rounds))
    got = evaluation_rounds(str(tmp_path), "T")
    assert got == [[400, -1.0, 0.25, 8], [900, 0.5, 0.5, 10], [1200, 0.2, 0.8, 30]]
    late = late_evaluation(got)  # the last third of 1,200 steps: the rounds at 900 and 1,200, by episodes
    assert late["episodes"] == 40
    assert abs(late["success"] - (0.5 * 10 + 0.8 * 30) / 40) < 1e-12
    assert abs(late["return"] - (0.5 * 10 + 0.2 * 30) / 40) < 1e-12
