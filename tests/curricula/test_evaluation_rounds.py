"""Evaluation rounds that measure: the final round's episode count, both modes, standard errors, resume."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from curricula.controller import Controller
from curricula.evaluation import standard_error
from curricula.loader import parse_config
from curricula.results import write_results
from curricula.schema import EvaluationConfig, RunConfig
from learner.run.files import eval_metrics, eval_record

TASKS = """tasks:
  - {id: MiniHack-Room-Random-5x5-v0, name: A, type: room}
  - {id: MiniHack-Corridor-R2-v0, name: B, type: corridor}
"""


def config(evaluation: str, spt: int = 100) -> RunConfig:
    return parse_config(TASKS + f"curriculum:\n  steps_per_task: {spt}\n  evaluation: {{{evaluation}}}\n")


def se(xs: list[float]) -> float:
    """By hand: sample standard deviation (n - 1) over sqrt(n)."""
    m = sum(xs) / len(xs)
    return math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1) / len(xs))


def test_defaults_and_limits() -> None:
    ev = EvaluationConfig(5)
    assert (ev.final_episodes, ev.both_modes) == (20, True)
    with pytest.raises(Exception, match="final_episodes"):
        config("episodes: 2, final_episodes: 0")


def test_the_final_round_asks_final_episodes_and_the_others_episodes() -> None:
    ctl = Controller(config("episodes: 2, final_episodes: 4, every_steps: 100, both_modes: false, overdue: close"))
    ctl.advance(-1, 0)
    assert ctl.eval_round_episodes == 2  # step 0: a periodic round
    for _ in range(2):
        for t in "AB":
            ctl.record_eval(t, 1.0)
    assert not ctl.eval_pending() and ctl.history[-1]["final"] is False
    ctl.advance(0, 100)
    assert ctl.eval_round_step == 100 and ctl.eval_round_episodes == 2
    ctl.advance(100, 200)  # the budget (2 tasks x 100) is spent: the final round
    assert ctl.eval_round_step == 200 and ctl.eval_round_episodes == 4
    assert ctl.history[-1]["step"] == 100 and ctl.history[-1]["complete"] is False
    for i in range(3):
        assert ctl.record_eval("A", float(i)) is False
        ctl.record_eval("B", 0.0)
    assert ctl.pending_eval_tasks() == ["A", "B"] and not ctl.finished(200)  # 3 of 4
    assert ctl.record_eval("A", 3.0) is True and ctl.pending_eval_tasks() == ["B"]
    assert ctl.record_eval("A", 9.0) is False  # beyond the count: ignored
    ctl.record_eval("B", 0.0)
    last = ctl.history[-1]
    assert ctl.finished(200) and last["final"] is True and last["episodes"] == {"A": 4, "B": 4}
    assert last["tasks"]["A"] == 1.5 and last["stderr"]["A"] == pytest.approx(se([0.0, 1.0, 2.0, 3.0]))
    assert last["stderr"]["B"] == 0.0


def test_both_modes_are_collected_and_a_task_is_pending_until_both_have_theirs() -> None:
    ctl = Controller(config("episodes: 2, final_episodes: 3, at_start: false"))  # sampled primary, both modes
    ctl.advance(-1, 200)
    assert ctl.eval_round_episodes == 3
    for x in (1.0, 2.0, 4.0):
        ctl.record_eval("A", x, True, greedy=False)
    assert ctl.pending_eval_tasks() == ["A", "B"]  # A has its sampled episodes, not the greedy ones
    assert ctl.record_eval("A", 7.0, greedy=False) is False  # a 4th sampled one: ignored
    ctl.record_eval("A", 5.0, False, greedy=True)
    ctl.record_eval("A", 5.0, False, greedy=True)
    assert ctl.record_eval("A", 6.0, True, greedy=True) is True and ctl.pending_eval_tasks() == ["B"]
    for x in (0.0, 1.0, 2.0):
        ctl.record_eval("B", x, greedy=True)
    assert ctl.pending_eval_tasks() == ["B"]
    for x in (-1.0, -1.0, -4.0):
        ctl.record_eval("B", x, greedy=None)  # None: the primary mode
    assert not ctl.eval_pending() and ctl.finished(200)
    h = ctl.history[-1]
    assert h["mode"] == "sampled" and h["complete"] is True
    assert h["tasks"] == {"A": pytest.approx(7 / 3), "B": -2.0} and h["success"] == {"A": 1.0}
    assert h["stderr"] == {"A": pytest.approx(se([1.0, 2.0, 4.0])), "B": pytest.approx(se([-1.0, -1.0, -4.0]))}
    other = h["other_mode"]
    assert other["mode"] == "greedy" and other["tasks"] == {"A": pytest.approx(16 / 3), "B": 1.0}
    assert other["episodes"] == {"A": 3, "B": 3} and other["success"] == {"A": pytest.approx(1 / 3)}
    assert other["stderr"]["A"] == pytest.approx(se([5.0, 5.0, 6.0]))

    rec = eval_record(h)  # evaluations.json: tasks stays the primary mode's
    assert rec["tasks"]["A"] == {"return": pytest.approx(7 / 3), "success": 1.0, "episodes": 3}
    assert rec["other_mode"]["mode"] == "greedy" and rec["other_mode"]["tasks"]["B"]["return"] == 1.0
    m = eval_metrics(rec)
    assert m["eval/A/return"] == pytest.approx(7 / 3) and m["eval/A/return_greedy"] == pytest.approx(16 / 3)
    assert m["eval/A/success_greedy"] == pytest.approx(1 / 3) and m["eval/B/return_se"] == pytest.approx(se([-1, -1, -4]))
    assert m["eval/avg_return_greedy"] == pytest.approx((16 / 3 + 1.0) / 2)


def test_greedy_primary_and_the_other_mode_ignored_without_both_modes() -> None:
    ctl = Controller(config("episodes: 1, final_episodes: 2, greedy: true, at_start: false"))
    ctl.advance(-1, 200)
    ctl.record_eval("A", 1.0, greedy=True)
    ctl.record_eval("A", 3.0, greedy=False)
    ctl.advance(200, 200)
    ctl.abandon_eval("test")
    h = ctl.history[-1]
    assert (h["mode"], h["other_mode"]["mode"], h["tasks"], h["other_mode"]["tasks"]) == ("greedy", "sampled",
                                                                                         {"A": 1.0}, {"A": 3.0})
    one = Controller(config("episodes: 1, final_episodes: 1, both_modes: false, at_start: false"))
    one.advance(-1, 200)
    assert one.record_eval("A", 5.0, greedy=True) is False and one.pending_eval_tasks() == ["A", "B"]
    one.record_eval("A", 2.0, greedy=False)
    one.record_eval("B", 2.0)
    assert one.finished(200) and "other_mode" not in one.history[-1] and one.history[-1]["tasks"]["A"] == 2.0


def test_a_round_with_both_modes_survives_a_checkpoint_and_old_state_loads() -> None:
    cfg = config("episodes: 2, final_episodes: 3, at_start: false")
    ctl = Controller(cfg)
    ctl.advance(-1, 200)
    ctl.record_eval("A", 1.0, True, greedy=False)
    ctl.record_eval("A", 2.0, False, greedy=True)
    state = json.loads(json.dumps(ctl.state_dict()))
    back = Controller(cfg)
    back.load_state_dict(state)
    assert back.eval_round_episodes == 3 and back.state_dict() == ctl.state_dict()
    for c in (ctl, back):
        for mode in (False, True):
            for t in "AB":
                for x in (3.0, 4.0, 5.0):
                    c.record_eval(t, x, greedy=mode)
    assert back.history == ctl.history and back.finished(200)

    # a checkpoint of the version before: no count, no final flag, no other mode, history without modes
    old = {"format_version": 1, "schedule": state["schedule"], "last_eval_step": 200,
           "round": {"step": 200, "returns": {"A": [1.0], "B": []}, "success": {"A": [True], "B": []}},
           "history": [{"step": 0, "tasks": {"A": 0.5}, "success": {}, "episodes": {"A": 1, "B": 0},
                        "complete": False, "reason": "x"}]}
    resumed = Controller(cfg)
    resumed.load_state_dict(old)
    assert resumed.eval_round_episodes == 2 and resumed.pending_eval_tasks() == ["A", "B"]
    resumed.record_eval("A", 3.0)
    for t in "AB":
        for _ in range(2):
            resumed.record_eval(t, 0.0, greedy=True)
    resumed.record_eval("B", 1.0)
    resumed.record_eval("B", 1.0)
    assert resumed.history[-1]["tasks"] == {"A": 2.0, "B": 1.0} and resumed.finished(200)
    assert eval_record(resumed.history[0]) == {"step": 0, "tasks": {"A": {"return": 0.5, "success": None, "episodes": 1},
                                                                     "B": {"return": None, "success": None,
                                                                           "episodes": 0}},
                                               "avg_return": 0.5, "complete": False, "reason": "x"}


def test_results_have_the_standard_error_of_every_final_reward(tmp_path: Path) -> None:
    ctl = Controller(config("episodes: 2, final_episodes: 4"))
    rng = np.random.default_rng(3)
    ctl.advance(-1, 0)
    for t in "AB":
        for g in (False, True):
            for _ in range(2):
                ctl.record_eval(t, 0.0, greedy=g)
    final = {(t, g): [float(x) for x in rng.normal(0.5 if g else 0.2, 0.3, 4).round(3)] for t in "AB"
             for g in (False, True)}
    ctl.advance(0, 200)
    for (t, g), xs in final.items():
        for x in xs:
            ctl.record_eval(t, x, greedy=g)
    assert ctl.finished(200)
    json_path, md_path = write_results(str(tmp_path), ctl.history, ctl.task_schedule(), ["A", "B"])
    doc = json.loads(Path(json_path).read_text())
    assert (doc["mode"], doc["other_mode"]) == ("sampled", "greedy")
    for row in doc["tasks"]:
        xs, gs = final[(row["task"], False)], final[(row["task"], True)]
        assert row["final"] == pytest.approx(np.mean(xs)) and row["final_n"] == 4
        assert row["final_se"] == pytest.approx(se(xs)) and row["final_se"] == pytest.approx(
            np.std(xs, ddof=1) / 2)
        assert row["final_other"] == pytest.approx(np.mean(gs)) and row["final_other_se"] == pytest.approx(se(gs))
    ses = [se(final[(t, False)]) for t in "AB"]
    assert doc["R_final"] == pytest.approx(np.mean(final[("A", False)] + final[("B", False)]))
    assert doc["R_final_se"] == pytest.approx(math.sqrt(ses[0] ** 2 + ses[1] ** 2) / 2)
    assert doc["R_final_other"] == pytest.approx((np.mean(final[("A", True)]) + np.mean(final[("B", True)])) / 2)
    md = Path(md_path).read_text().splitlines()
    assert md[0].startswith("| Task | Final reward (sampled, ± s.e., n) | Final reward (greedy, ± s.e.) |")
    row_a = next(line for line in md if line.startswith("| A |"))
    xs, gs = final[("A", False)], final[("A", True)]
    assert row_a.startswith(f"| A | {np.mean(xs):.3f} ± {se(xs):.3f} (n=4) | {np.mean(gs):.3f} ± {se(gs):.3f} |")
    assert f"**{doc['R_final']:.3f} ± {doc['R_final_se']:.3f}**" in "\n".join(md)
    assert "ddof 1" in "\n".join(md)


def test_standard_error_helper() -> None:
    assert standard_error([]) is None and standard_error([1.0]) is None
    assert standard_error([1.0, 2.0, 4.0]) == pytest.approx(np.std([1, 2, 4], ddof=1) / math.sqrt(3))


def test_a_round_records_the_policy_versions_that_played_each_task() -> None:
    """Each task's lowest and highest version go into the round's record (evaluations.json), also across a
    checkpoint of the open round; episodes without a version leave a task out."""
    cfg = config("episodes: 2, final_episodes: 2, at_start: false, both_modes: false")
    ctl = Controller(cfg)
    ctl.advance(-1, 200)
    ctl.record_eval("A", 1.0, True, version=7)
    back = Controller(cfg)
    back.load_state_dict(json.loads(json.dumps(ctl.state_dict())))
    for c in (ctl, back):
        c.record_eval("A", 0.0, False, version=5)
        c.record_eval("B", 1.0, True)
        c.record_eval("B", 1.0, True)
    assert ctl.history == back.history and ctl.history[-1]["policy_versions"] == {"A": [5, 7]}
    assert eval_record(ctl.history[-1])["policy_versions"] == {"A": [5, 7]}
