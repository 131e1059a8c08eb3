"""benchmarks/startup.py: reading the learner's log (the first-update line the learner writes, milestones with
millisecond timestamps) and the medians over launches."""
from __future__ import annotations

import logging
import time
from pathlib import Path

from benchmarks.startup import first_update, first_update_time, log_unix_time, median, milestones, summary
from deploy.logs import FORMAT


def _line(logger: str, message: str, at: float) -> str:
    """A learner.log line as deploy.logs' file handler writes it."""
    rec = logging.LogRecord(logger, logging.INFO, __file__, 1, message, None, None)
    rec.created, rec.msecs, rec.processName = at, (at % 1) * 1000, "learner"
    return logging.Formatter(FORMAT).format(rec)


def test_the_learners_first_update_line_is_found(tmp_path: Path) -> None:
    now = time.time()
    text = "\n".join([
        _line("learner.service", "learner listening on tcp://127.0.0.1:1 (trajectories ...)", now + 1.25),
        _line("learner.service", "run abc (quick) in /x: 1 tasks, 1,000 steps, model cnn (10 parameters) on cpu", now + 2.5),
        _line("learner.transport.control_server", "actor actor-0 joined (id 0, incarnation 0)", now + 3.0),
        _line("learner.transport.control_server", "actor actor-1 joined (id 1, incarnation 0)", now + 3.5),
        _line("learner.service", f"first update of run abc: 640 env steps trained (at unix time {now + 4.125:.3f})",
              now + 4.125)])
    assert first_update(text) == (640, round(now + 4.125, 3))
    assert abs(log_unix_time(text.splitlines()[0]) - (now + 1.25)) < 2e-3
    got = milestones(text, now)
    assert len(got["learner_bound"]) == 1 and abs(got["learner_bound"][0] - 1.25) < 2e-3
    assert len(got["run_started"]) == 1 and len(got["actor_joined"]) == 2
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "learner.log").write_text(text)
    assert first_update_time(str(tmp_path)) == round(now + 4.125, 3)
    assert first_update_time(str(tmp_path / "none")) is None and first_update("no such line") is None


def test_summary_takes_medians_of_the_launches_that_reached_a_first_update() -> None:
    runs = [{"first_trained_s": 4.0, "cpu_s": {"actor": 6.0, "total": 9.0}},
            {"first_trained_s": 6.0, "cpu_s": {"actor": 5.0, "total": 8.0}},
            {"first_trained_s": 5.0, "cpu_s": {"actor": 7.0, "total": 10.0}},
            {"first_trained_s": None}]
    s = summary(runs)
    assert (s["launches"], s["reached"], s["first_trained_s"]) == (4, 3, 5.0)
    assert s["cpu_s"] == {"actor": 6.0, "total": 9.0}
    assert median([]) is None and median([1.0, 3.0]) == 2.0
