"""End-of-run results on hand-made evaluation histories whose answers are known by hand."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from curricula.results import (TABLE_S3, TABLE_S3_R_FINAL, compute_results, final_average_reward, final_rewards,
                               forgetting, forgetting_after_training, forward_transfer,
                               results_markdown, write_results)

# Three tasks trained in order A, B, C, twice (100 steps each), evaluated every 100 steps.
SCHEDULE = {"A": [(0, 100), (300, 400)], "B": [(100, 200), (400, 500)], "C": [(200, 300), (500, 600)]}
HISTORY = [
    {"step": 0, "tasks": {"A": 0.0, "B": -0.5, "C": 0.1}},
    {"step": 100, "tasks": {"A": 0.8, "B": -0.2, "C": 0.1}},
    {"step": 200, "tasks": {"A": 0.6, "B": 0.4, "C": 0.3}},
    {"step": 300, "tasks": {"A": 0.5, "B": 0.1, "C": 0.9}},
    {"step": 400, "tasks": {"A": 0.9, "B": 0.2, "C": 0.7}},
    {"step": 500, "tasks": {"A": 0.7, "B": 0.6, "C": 0.6}},
    {"step": 600, "tasks": {"A": 0.7, "B": 0.5, "C": 1.0}},
]


def test_final_rewards_and_r_final() -> None:
    final = final_rewards(HISTORY)
    assert final == {"A": 0.7, "B": 0.5, "C": 1.0}
    assert final_average_reward(final) == pytest.approx((0.7 + 0.5 + 1.0) / 3)
    assert final_average_reward({}) is None


def test_final_is_the_last_evaluation_that_has_the_task_in_step_order() -> None:
    shuffled = [HISTORY[3], {"step": 650, "tasks": {"A": 0.2}}, *HISTORY[:3], *HISTORY[4:]]
    assert final_rewards(shuffled) == {"A": 0.2, "B": 0.5, "C": 1.0}
    assert final_rewards(HISTORY, tasks=["C", "Z"]) == {"C": 1.0, "Z": None}


def test_forgetting_is_best_after_first_training_minus_final() -> None:
    f = forgetting(HISTORY, SCHEDULE)
    # A: evaluations from step 100 on: 0.8, 0.6, 0.5, 0.9, 0.7, 0.7 -> 0.9 - 0.7
    # B: from 200 on: 0.4, 0.1, 0.2, 0.6, 0.5 -> 0.6 - 0.5;  C: from 300 on: 0.9, 0.7, 0.6, 1.0 -> 0
    assert f == pytest.approx({"A": 0.2, "B": 0.1, "C": 0.0})
    assert forgetting(HISTORY, {"A": [], "D": [(0, 10)]}) == {"A": None, "D": None}


def test_forgetting_after_training_is_first_evaluation_after_first_training_minus_final() -> None:
    f = forgetting_after_training(HISTORY, SCHEDULE)
    # A: first evaluation from step 100 on: 0.8, final 0.7;  B: from 200: 0.4 - 0.5;  C: from 300: 0.9 - 1.0
    assert f == pytest.approx({"A": 0.1, "B": -0.1, "C": -0.1})
    assert forgetting_after_training(HISTORY, {"A": [], "D": [(0, 10)]}) == {"A": None, "D": None}
    # a task whose return never changes but whose evaluations are noisy: the maximum sees the noise, F' not
    noisy = [{"step": s, "tasks": {"A": v}} for s, v in ((100, 0.5), (200, 0.9), (300, 0.1), (400, 0.5))]
    assert forgetting(noisy, {"A": [(0, 100)]})["A"] == pytest.approx(0.4)
    assert forgetting_after_training(noisy, {"A": [(0, 100)]})["A"] == pytest.approx(0.0)


def test_forgetting_counts_evaluations_before_the_first_training_end_out() -> None:
    history = [{"step": 0, "tasks": {"A": 5.0}}, {"step": 50, "tasks": {"A": 9.0}},
               {"step": 100, "tasks": {"A": 1.0}}, {"step": 200, "tasks": {"A": 0.5}}]
    assert forgetting(history, {"A": [(0, 100)]}) == {"A": pytest.approx(0.5)}


def test_forgetting_is_not_measured_without_an_evaluation_between_training_and_the_end() -> None:
    """With evaluation.every_steps: null only step 0 and the final round exist: the tasks trained before the
    last read 0 forgetting ("nothing forgotten") although nothing was measured."""
    history = [{"step": 0, "tasks": {"A": 0.1, "B": 0.2, "C": 0.3}}, {"step": 620, "tasks": {"A": 0.4, "B": 0.5, "C": 0.9}}]
    once = {"A": [(0, 100)], "B": [(100, 600)], "C": [(600, 620)]}
    # A and B: other training came after them and before the final round; C was trained last (nothing after it)
    assert forgetting(history, once) == {"A": None, "B": None, "C": 0.0}
    assert forgetting_after_training(history, once) == {"A": None, "B": None, "C": 0.0}
    # trained twice: the one return after its first training is the final one, with its second training between
    assert forgetting(history, {"A": [(0, 100), (200, 300)]}) == {"A": None}
    # an evaluation at the end of A's training: measured
    history.insert(1, {"step": 100, "tasks": {"A": 0.8}})
    assert forgetting(history, once)["A"] == pytest.approx(0.4)
    res = compute_results(history, once)
    assert res["mean_forgetting"] == pytest.approx((0.4 + 0.0) / 2)


def test_forward_transfer_is_before_first_training_minus_step_zero() -> None:
    ft = forward_transfer(HISTORY, SCHEDULE)
    # A trained from step 0: 0;  B: eval at 100 (-0.2) - eval at 0 (-0.5);  C: eval at 200 (0.3) - 0.1
    assert ft == pytest.approx({"A": 0.0, "B": 0.3, "C": 0.2})
    assert forward_transfer(HISTORY[1:], SCHEDULE) == {"A": None, "B": None, "C": None}  # no step-0 evaluation


def test_forward_transfer_uses_the_last_evaluation_at_or_before_the_start() -> None:
    history = [{"step": 0, "tasks": {"B": 0.0}}, {"step": 40, "tasks": {"B": 0.25}},
               {"step": 90, "tasks": {"B": 0.5}}, {"step": 150, "tasks": {"B": 3.0}}]
    assert forward_transfer(history, {"B": [(120, 200)]}) == {"B": pytest.approx(0.5)}


def test_compute_results_and_means() -> None:
    res = compute_results(HISTORY, SCHEDULE, random_policy={"A": 0.1, "B": -0.1})
    assert [r["task"] for r in res["tasks"]] == ["A", "B", "C"]
    assert res["R_final"] == pytest.approx(2.2 / 3)
    assert res["mean_forgetting"] == pytest.approx(0.1)
    assert res["mean_forgetting_after"] == pytest.approx(-0.1 / 3)
    assert res["mean_forward_transfer"] == pytest.approx(0.25)  # A (trained from step 0) is left out
    assert res["tasks"][2]["random"] is None and res["random_R_final"] == pytest.approx(0.0)
    assert res["missing"] == [] and res["evaluations"] == 7
    json.dumps(res)  # plain data


def test_markdown_has_a_row_per_task_and_the_r_final_row() -> None:
    md = results_markdown(compute_results(HISTORY, SCHEDULE, random_policy={"A": 0.1}), paper=(), title="run")
    lines = md.splitlines()
    assert lines[0] == "### run"
    assert "| Task | Final reward | Forgetting (max) | Forgetting (after training) | Forward transfer | Random policy |" in lines
    assert "| A | 0.700 | 0.200 | 0.100 | 0.000 | 0.100 |" in lines
    assert "| B | 0.500 | 0.100 | -0.100 | 0.300 | – |" in lines
    assert "| C | 1.000 | 0.000 | -0.100 | 0.200 | – |" in lines
    assert "| **Final average reward (R_final, eq. 7)** | **0.733** | 0.100 | -0.033 | 0.250 | 0.100 |" in lines
    assert "Paper:" not in md


def test_markdown_with_the_paper_columns() -> None:
    history = [{"step": 0, "tasks": {"Room-Random-5x5": 0.5, "Mine": 0.0}},
               {"step": 10, "tasks": {"Room-Random-5x5": 0.9, "Mine": 0.2}}]
    schedule = {"Room-Random-5x5": [(0, 5)], "Mine": [(5, 10)]}
    md = results_markdown(compute_results(history, schedule))
    lines = md.splitlines()
    assert lines[0] == ("| Task | Final reward | Forgetting (max) | Forgetting (after training) | Forward transfer "
                        "| Paper: Ours | Paper: EWC |")
    # no evaluation between its training (0-5) and the final one at 10: its forgetting is not measured
    assert "| Room-Random-5x5 | 0.900 | – | – | 0.000 | 1.000 ± 0.000 | 0.897 ± 0.000 |" in lines
    assert "| Mine | 0.200 | 0.000 | 0.000 | 0.000 | – | – |" in lines
    assert "Paper columns: paper Table S3 (Appendix H): final rewards of the individual MiniHack tasks" in md
    assert ("| **Final average reward (R_final, eq. 7)** | **0.550** | 0.000 | 0.000 | 0.000 | 0.578 ± 0.001 | "
            "0.445 ± 0.001 |") in lines


def test_missing_tasks_are_named() -> None:
    res = compute_results(HISTORY, {**SCHEDULE, "D": [(600, 700)]})
    assert res["missing"] == ["D"] and res["R_final"] == pytest.approx(2.2 / 3)
    assert "Never evaluated (left out of R_final): D." in results_markdown(res)


def test_paper_table_s3_rows_average_to_its_final_row() -> None:
    for method, rows in TABLE_S3.items():
        assert len(rows) == 10
        mean = sum(m for m, _ in rows.values()) / 10
        assert mean == pytest.approx(TABLE_S3_R_FINAL[method][0], abs=0.0015), method


def test_write_results(tmp_path: Path) -> None:
    js, md = write_results(str(tmp_path / "run"), HISTORY, SCHEDULE, title="t")
    doc = json.loads(Path(js).read_text())
    assert doc["R_final"] == pytest.approx(2.2 / 3) and doc["history"][0]["step"] == 0
    assert doc["schedule"]["A"] == [[0, 100], [300, 400]]
    assert Path(md).read_text().startswith("### t\n")
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["results.json", "results.md"]


def test_learner_evaluation_records_are_read_too() -> None:
    records = [{"step": h["step"], "round": i, "avg_return": None,
                "tasks": {t: {"return": v, "success": None, "episodes": 3} for t, v in h["tasks"].items()}}
               for i, h in enumerate(HISTORY)]
    records[-1]["tasks"]["B"]["return"] = None  # not evaluated in the last round
    rows = [{k: v for k, v in r.items() if k != "final_n"} for r in compute_results(records, SCHEDULE)["tasks"]]
    assert rows == [{k: v for k, v in r.items() if k != "final_n"} for r in compute_results(
        [*HISTORY[:-1], {"step": 600, "tasks": {"A": 0.7, "C": 1.0}}], SCHEDULE)["tasks"]]
    assert [r["final_n"] for r in compute_results(records, SCHEDULE)["tasks"]] == [3, 3, 3]  # episodes read
    assert final_rewards(records)["B"] == 0.6
