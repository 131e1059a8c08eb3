"""The progress line's return field: one task's running return, or the mean over a stage's tasks."""
from __future__ import annotations

import pytest

from learner.run.progress import fmt_duration, return_text


def test_one_task_shows_its_running_return_and_episode_count() -> None:
    ep = {"train/A/return": 0.84, "train/A/episodes": 389}
    assert return_text("A", ["A"], ep, 100) == "A return +0.840 (last 100 of 389 eps)"
    assert return_text("A", ["A"], {"train/A/return": -0.5, "train/A/episodes": 7}, 100) == \
        "A return -0.500 (last 7 of 7 eps)"
    assert return_text("A", ["A"], {}, 100) == "A return n/a"


def test_several_tasks_show_the_mean_over_those_with_episodes() -> None:
    """A joint stage: the first task alone would freeze while the actors play the others."""
    ep = {"train/A/return": 1.0, "train/A/episodes": 500, "train/B/return": 0.2, "train/B/episodes": 3,
          "train/C/return": None, "train/D/return": -0.3, "train/other/return": 9.0}
    text = return_text("joint", ["A", "B", "C", "D"], ep, 100)
    assert text == f"joint (4 tasks) mean return {(1.0 + 0.2 - 0.3) / 3:+.3f} (3 of 4 tasks with episodes)"
    assert return_text("joint", ["A", "B"], {}, 100) == "joint (2 tasks) mean return n/a"


@pytest.mark.parametrize("seconds, text", [(0, "0m00s"), (65.9, "1m05s"), (3600, "1h00m"), (7322, "2h02m"),
                                           (-3, "0m00s"), (float("inf"), "?")])
def test_durations(seconds: float, text: str) -> None:
    assert fmt_duration(seconds) == text
