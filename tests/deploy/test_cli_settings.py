"""Config settings the CLI reads: learner.device picks the learner's device unless --device is given;
actors.threads and learner.threads reach the processes `dpnet run` starts; the removed heartbeat_s is an
unknown key."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from curricula.loader import parse_config
from curricula.validate import ConfigError
from deploy.cli import build_parser

CONFIG = """name: settings
tasks: [{id: MiniHack-Room-Random-5x5-v0}]
actors: {threads: 3}
learner: {device: cpu, threads: 2}
model: {arch: cnn, channels: [4], hidden: [16]}
"""


class _Recorder:
    """Stands in for Supervisor / LearnerService and records how it was made."""

    made: list[dict[str, Any]] = []

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        _Recorder.made.append(kwargs)
        self.endpoints = type("E", (), {})()

    def run(self) -> int:
        return 0

    def serve(self) -> int:
        return 0

    def submit(self, *args: Any, **kwargs: Any) -> None:
        pass


@pytest.fixture
def config(tmp_path: Path) -> str:
    path = tmp_path / "settings.yaml"
    path.write_text(CONFIG, encoding="utf-8")
    _Recorder.made = []
    return str(path)


@pytest.mark.parametrize("flags, device", [([], "cpu"), (["--device", "cuda:1"], "cuda:1")])
def test_dpnet_run_takes_the_device_and_threads_from_the_config(monkeypatch, tmp_path: Path, config: str,
                                                                flags: list[str], device: str) -> None:
    monkeypatch.setattr("deploy.supervisor.Supervisor", _Recorder)
    args = build_parser().parse_args(["run", config, "--run-dir", str(tmp_path / "run"), "--address",
                                      "tcp://127.0.0.1:1", *flags])
    assert args.fn(args) == 0
    (made,) = _Recorder.made
    assert made["device"] == device and made["learner_threads"] == 2 and made["actor_threads"] == 3


@pytest.mark.parametrize("flags, device", [([], "auto"), (["--config", "CONFIG"], "cpu"),
                                           (["--config", "CONFIG", "--device", "cuda"], "cuda")])
def test_dpnet_learner_device(monkeypatch, config: str, flags: list[str], device: str) -> None:
    monkeypatch.setattr("learner.service.LearnerService", _Recorder)
    monkeypatch.setattr("signal.signal", lambda *a: None)
    args = build_parser().parse_args(["learner", "--bind", "tcp://127.0.0.1:1",
                                      *[config if f == "CONFIG" else f for f in flags]])
    assert args.fn(args) == 0
    (made,) = _Recorder.made
    assert made["device"] == device


def test_heartbeat_s_is_no_run_setting() -> None:
    with pytest.raises(ConfigError) as info:
        parse_config(CONFIG.replace("threads: 3", "threads: 3, heartbeat_s: 0.5"), "s.yaml")
    assert str(info.value).startswith("s.yaml: actors.heartbeat_s: unknown key")


def test_status_names_the_stage_of_a_staged_run() -> None:
    """A joint or locomotion stage trains its tasks together: status names the stage, not its first task."""
    from deploy.client_commands import _position

    assert _position({"curriculum/task": "Room-Random-5x5"}) == "task Room-Random-5x5"
    assert _position({"curriculum/task": "Room-Random-5x5", "curriculum/stage": "joint"}) == "stage joint"


@pytest.mark.parametrize("argv, message", [
    (["run", "c.yaml", "--actors", "-1"], "argument --actors: expected an integer in [0, 10000], got -1"),
    (["run", "c.yaml", "--envs", "0"], "argument --envs: expected an integer in [1, 4096], got 0"),
    (["actor", "--connect", "tcp://127.0.0.1:5555", "--envs", "5000"], "argument --envs: expected an integer in"),
    (["status", "--learner", "tcp://h:1", "--timeout", "-3"], "argument --timeout: expected a finite number > 0, got -3"),
    (["analyze", "RUN", "--task", "T", "--steps", "0"], "argument --steps: expected an integer >= 1, got 0"),
    (["analyze", "RUN", "--task", "T", "--control-hz", "inf"], "argument --control-hz: expected a finite number > 0"),
    (["eval-tlr", "RUN", "--agents", "0"], "argument --agents: expected an integer in [1, 100000], got 0"),
    (["probe", "c.yaml", "--steps", "x"], "argument --steps: expected an integer, got 'x'"),
    (["actors", "scale", "-3"], "argument N: expected an integer in [0, 10000], got -3"),
    (["watch", "RUN", "--refresh", "nan"], "argument --refresh: expected a finite number > 0, got nan"),
])
def test_counts_and_durations_out_of_range_are_usage_errors(argv: list[str], message: str,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    """`--actors -1` started a run that waited for actors that never came; `analyze --steps 0` was a numpy error."""
    with pytest.raises(SystemExit) as exit_:
        build_parser().parse_args(argv)
    assert exit_.value.code == 2 and message in capsys.readouterr().err


def test_counts_in_range_parse() -> None:
    args = build_parser().parse_args(["run", "c.yaml", "--actors", "0", "--envs", "4096"])
    assert (args.actors, args.envs) == (0, 4096)
    args = build_parser().parse_args(["analyze", "RUN", "--task", "T", "--steps", "1", "--control-hz", "50"])
    assert (args.steps, args.control_hz) == (1, 50.0)
    assert build_parser().parse_args(["watch", "RUN", "--status-every", "0"]).status_every == 0.0  # 0: never


def test_a_negative_status_interval_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        build_parser().parse_args(["watch", "RUN", "--status-every", "-1"])
    assert "argument --status-every: expected a finite number >= 0, got -1" in capsys.readouterr().err


def test_the_last_line_names_a_killing_signal_and_the_resume(caplog) -> None:
    """A learner killed with SIGKILL made the supervisor send the user to learner.log, which has no cause."""
    import logging

    from deploy.cli import log_end

    with caplog.at_level(logging.INFO, logger="dpnet"):
        log_end("/runs/r", -9)
        log_end("/runs/r", 1)
        log_end("/runs/r", 0)
    killed, failed, done = (r.getMessage() for r in caplog.records)
    assert killed == ("failed (exit -9): /runs/r; the learner was killed by SIGKILL (from outside: its log ends "
                      "without a cause); continue the run with `dpnet run --resume /runs/r`")
    assert failed == "failed (exit 1): /runs/r; the cause is in /runs/r/logs/learner.log"
    assert done == "done: /runs/r"


def test_resume_of_a_missing_directory_says_so(tmp_path) -> None:
    import subprocess
    import sys

    missing, empty = tmp_path / "nope", tmp_path / "empty"
    empty.mkdir()
    for path, text in ((missing, "no such directory"), (empty, "not a run directory (no config.yaml)")):
        out = subprocess.run([sys.executable, "-m", "deploy.cli", "run", "--resume", str(path)], capture_output=True,
                             text=True, timeout=120)
        assert out.returncode == 2 and out.stderr.strip() == f"dpnet: error: --resume {path}: {text}"
