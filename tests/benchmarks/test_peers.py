"""benchmarks/peers.py: parsing the peer's output (captured from a real Sample Factory run), the summaries and
the dpnet side's config and readings.

``data/peer_sample_factory_window.txt`` is the output of `benchmarks/peer_sample_factory.py` in a 40-second
window (2 workers x 16 envs, a loaded 2-core host), from the config dump on, paths replaced by placeholders.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

from benchmarks.common import read_metrics
from benchmarks.ledger import peer_role
from benchmarks.peers import (PEER_SCRIPT, dpnet_config, parse_peer_output, peer_summary, ratio, return_label,
                              steady_window, steps_at)

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def window_run() -> dict:
    return parse_peer_output((DATA / "peer_sample_factory_window.txt").read_text(encoding="utf-8"))


def test_the_captured_output_parses_into_pids_model_ticks_and_result(window_run: dict) -> None:
    assert window_run["model"] == {"params": 213209, "actions": 8}
    assert set(window_run["pids"]["workers"]) == {"learner_proc0", "inference_proc0-0", "rollout_proc0",
                                                  "rollout_proc1"}
    ticks, stop = window_run["ticks"], window_run["result"]["stop"]
    assert len(ticks) == 17 and ticks[0]["steps"] == 0
    assert (ticks[-1]["t"], ticks[-1]["steps"]) == (stop["t"], stop["steps"])  # the last tick is the stop
    assert [t["t"] for t in ticks] == sorted(t["t"] for t in ticks)
    assert window_run["result"]["stop"]["why"] == "window" and window_run["targets"] == []


def test_the_summary_of_a_window_run(window_run: dict) -> None:
    s = peer_summary(window_run, 0.95)
    assert s["steps"] == 45056 and s["seconds"] == pytest.approx(40.023)
    assert s["sps_from_launch"] == pytest.approx(45056 / 40.023)
    assert s["steady_window"] == [19.624, 40.023]  # the first tick with trained steps to the last
    assert s["sps_steady"] == pytest.approx((45056 - 4096) / (40.023 - 19.624))
    assert s["target_steps"] is None and s["target_wall_s"] is None and s["params"] == 213209
    assert s["startup_s"] == pytest.approx(6.906, abs=1e-3)


def test_a_target_line_is_the_crossing(window_run: dict) -> None:
    text = (DATA / "peer_sample_factory_window.txt").read_text(encoding="utf-8")
    parsed = parse_peer_output(text + '\x1b[0m[peer] {"kind": "target", "threshold": 0.95, "t": 38.0, "steps": 40000, '
                                      '"mean_return": 0.951, "episodes_in_mean": 100}\n[peer] {not json\n')
    s = peer_summary(parsed, 0.95)
    assert (s["target_steps"], s["target_wall_s"]) == (40000, 38.0)


def test_steady_window_needs_trained_steps_and_time() -> None:
    assert steady_window([{"t": 1.0, "steps": 0}, {"t": 2.0, "steps": 0}]) is None
    assert steady_window([{"t": 1.0, "steps": 0}, {"t": 2.0, "steps": 5}, {"t": 4.0, "steps": 9}]) == (
        {"t": 2.0, "steps": 5}, {"t": 4.0, "steps": 9})
    assert ratio(3.0, 2.0) == 1.5 and ratio(None, 2.0) is None and ratio(1.0, 0.0) is None


def test_peer_roles_from_the_pids_line(window_run: dict) -> None:
    pids = window_run["pids"]
    role = peer_role(pids["workers"], pids["main"])
    assert role(pids["main"], "") == "runner"
    assert role(pids["workers"]["rollout_proc1"], "") == "rollout"
    assert role(pids["workers"]["inference_proc0-0"], "") == "inference"
    assert role(pids["workers"]["learner_proc0"], "") == "learner"
    assert role(1, "") == "other"


def test_dpnet_runs_the_shipped_default_with_the_peers_counts() -> None:
    cfg = dpnet_config(envs=8, actors=2, seed=3, log_every_s=2.0)
    assert cfg["tasks"][0]["id"] == "MiniHack-Room-Random-5x5-v0" and cfg["model"] == {"arch": "cnn"}
    assert cfg["actors"]["count"] == 2 and cfg["actors"]["envs_per_actor"] == 8 and cfg["seed"] == 3
    assert cfg["env"]["observation"] == "glyph-crop" and cfg["learner"]["log_every_s"] == 2.0


def test_steps_at_a_time_and_the_return_label(real_run_dir: Path) -> None:
    m = read_metrics(str(real_run_dir))
    assert return_label(m) == "Room-Random-5x5"
    a, b, closing = m[1], m[-2], m[-1]
    assert steps_at(m, a["time"]) == pytest.approx(a["step"])
    assert a["step"] <= steps_at(m, (a["time"] + b["time"]) / 2) <= b["step"]
    after = b["step"] + b["perf/sps"] * 0.5  # past the last periodic record: at its rate
    assert steps_at(m, b["time"] + 0.5) == pytest.approx(min(after, closing["step"]))
    assert steps_at(m, b["time"] + 1000) == closing["step"]  # never more than were trained


def test_the_peer_runner_imports_nothing_of_dpnet() -> None:
    tree = ast.parse(Path(PEER_SCRIPT).read_text(encoding="utf-8"))
    names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert not names & {"protocol", "actors", "learner", "curricula", "deploy", "benchmarks"}
