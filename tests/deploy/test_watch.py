"""`dpnet watch` on recorded run directories and against a live metrics socket on loopback.

Plain mode is checked line by line; the rich dashboard runs under a real pseudo-terminal. The live
"learner" here is a PUB socket on the learner's metrics endpoint plus a ROUTER on its control
endpoint that answers STATUS, both bound at a free loopback address.
"""
from __future__ import annotations

import io
import json
import os
import pty
import re
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Optional

import pytest
import zmq

from deploy.watch import main, watch
from learner.run.metrics import read_jsonl
from protocol.endpoints import derive_endpoints, free_tcp_base
from protocol.messages import Kind, Message
from protocol.sockets import make_socket, recv_routed, send, send_routed

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]|\x1b\][^\x07]*\x07|\r")
# the live dashboard's row of a task evaluated at least twice: train —, eval +0.xxx, change -0.020
LIVE_ROW = re.compile(r"Room-Random-5x5\s*│\s*room\s*│\s*—\s*│\s*\+0\.\d+\s*│\s*-0\.020")
ENV = {**os.environ, "COLUMNS": "150", "LINES": "60", "TERM": "xterm-256color", "PYTHONFAULTHANDLER": "1"}


def test_replay_in_plain_mode_prints_a_row_per_record_and_evaluation(tmp_path: Path, make_synthetic_run: Callable) -> None:
    truth = make_synthetic_run(tmp_path / "run")
    out = io.StringIO()
    assert watch(str(tmp_path / "run"), out=out) == 0
    lines = out.getvalue().splitlines()
    assert lines[0] == f"watching {tmp_path / 'run'}"
    progress = [l for l in lines if l.startswith("step ")]
    evals = [l for l in lines if l.startswith("eval step ")]
    assert len(progress) == 12 and len(evals) == len(truth["evaluations"]) == 6
    assert progress[0].startswith("step 250/3,000 (8.3%) | task 1/3 Room-Random-5x5 (room) · cycle 1 | ETA 0m05s")
    assert "| 505 SPS (avg 500) | lag 1.5/4 | actors 2 alive, 1 restarts |" in progress[0]
    assert progress[-1].startswith("step 3,000/3,000 (100.0%) | task 3/3 Room-Dark-5x5 (room)")
    # the evaluation at 1,500: Room-Random-5x5 fell from 0.8 to 0.7 (forgetting), Corridor-R2 rose
    assert evals[2] == ("eval step 1,500 | Room-Random-5x5 +0.700 (-0.100) | Corridor-R2 +0.150 (+0.650) | "
                        "Room-Dark-5x5 -0.500 (+0.000) | avg +0.117")
    assert evals[0].startswith("eval step 500 | Room-Random-5x5 +0.150 (—)")
    table = lines[lines.index(next(l for l in lines if l.startswith("task "))):]
    assert re.match(r"Room-Random-5x5\s+room\s+\+0\.350\s+\+0\.400\s+-0\.100\s+\+0\.800$", table[1]), table[1]
    assert re.match(r"Room-Dark-5x5\s+room\s+\+0\.750\s+\+0\.800\s+\+0\.650\s+\+0\.800$", table[3]), table[3]
    assert re.match(r"average\s+\+0\.600$", table[4]), table[4]
    assert lines[-1] == "watch: finished after 12 records"


def test_replay_of_the_real_run(real_run_dir: Path, real_run_steps: int, capsys: pytest.CaptureFixture[str]) -> None:
    recs = read_jsonl(str(real_run_dir / "metrics.jsonl"))
    assert main([str(real_run_dir)]) == 0  # stdout is not a TTY here: plain lines
    printed = capsys.readouterr().out
    progress = [l for l in printed.splitlines() if l.startswith("step ")]
    assert [int(l.split()[1].split("/")[0].replace(",", "")) for l in progress] == [r["step"] for r in recs]
    last = recs[-1]
    head = f"step {last['step']:,}/{real_run_steps:,} (100.0%) | task 1/1 Room-Random-5x5 (room)"
    assert progress[-1].startswith(head)
    assert f"train Room-Random-5x5 {last['train/Room-Random-5x5/return']:+.3f}" in progress[-1]
    assert printed.splitlines()[-1] == f"watch: finished after {len(recs)} records"


def _read_pty(fd: int, proc: subprocess.Popen, until: Callable[[str], bool], timeout: float) -> str:
    """Read the pseudo-terminal until ``until(text)``, the process exits, or the timeout."""
    buf, deadline = b"", time.monotonic() + timeout
    while time.monotonic() < deadline:
        if select.select([fd], [], [], 0.1)[0]:
            try:
                chunk = os.read(fd, 65536)
            except OSError:  # the child closed its side
                break
            buf += chunk
            if until(ANSI.sub("", buf.decode("utf-8", "replace"))):
                break
        elif proc.poll() is not None:
            break
    return ANSI.sub("", buf.decode("utf-8", "replace"))


def _spawn_tty(args: list[str]) -> tuple[subprocess.Popen, int]:
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "deploy.watch", *args], stdin=slave, stdout=slave, stderr=slave,
                            env=ENV, close_fds=True)
    os.close(slave)
    return proc, master


def test_dashboard_on_a_terminal_shows_curriculum_throughput_losses_and_tasks(tmp_path: Path, make_synthetic_run: Callable) -> None:
    make_synthetic_run(tmp_path / "run")
    proc, fd = _spawn_tty([str(tmp_path / "run")])
    try:
        text = _read_pty(fd, proc, lambda t: False, timeout=30)
        assert proc.wait(timeout=10) == 0
    finally:
        os.close(fd)
    assert "dpnet watch · synth (synth0001)" in text
    assert "task 3/3 Room-Dark-5x5 (room) · cycle 1" in text
    assert "100.0%  3,000/3,000 steps  ETA 0m00s" in text
    assert re.search(r"policy lag mean/max\s+1\.5 / 4", text) and re.search(r"actor restarts\s+1", text)
    assert re.search(r"total\s+0\.27", text) and re.search(r"grad norm\s+1\.5", text)
    assert re.search(r"Room-Random-5x5\s*│\s*room\s*│\s*\+0\.350\s*│\s*\+0\.400\s*│\s*-0\.100\s*│\s*\+0\.800", text)
    assert re.search(r"Corridor-R2\s*│\s*corridor\s*│\s*\+0\.550\s*│\s*\+0\.600\s*│\s*-0\.100", text)
    assert "finished" in text and "Traceback" not in text


class FakeLearner:
    """Publishes metric records on ``derive_endpoints(addr).metrics`` and answers STATUS on ``.control``."""

    def __init__(self, address: str, run_dir: Path) -> None:
        self.ctx = zmq.Context()
        eps = derive_endpoints(address)
        self.pub = make_socket(self.ctx, zmq.PUB, eps.metrics, bind=True)
        self.router = make_socket(self.ctx, zmq.ROUTER, eps.control, bind=True)
        self.run_dir, self.step, self.statuses = run_dir, 0, 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def record(self, i: int) -> dict[str, Any]:
        rec: dict[str, Any] = {"step": 100 * i, "perf/sps": 400.0 + i, "perf/avg_sps": 400.0, "perf/policy_lag_mean": 2.0,
                               "perf/policy_lag_max": 5.0, "actors/alive": 3, "actors/restarts": 0, "loss/total": 0.5,
                               "curriculum/task": "Corridor-R2", "curriculum/task_index": 1, "curriculum/cycle": 0,
                               "curriculum/progress": 100 * i / 3000, "train/Corridor-R2/return": 0.25}
        if i % 2 == 0:  # an evaluation every other record; the return drops 0.02 per evaluation
            rec.update({"eval/Room-Random-5x5/return": 0.9 - 0.01 * i, "eval/Room-Random-5x5/episodes": i})
        return rec

    def _run(self) -> None:
        i, next_pub = 1, 0.0
        while not self.stop.is_set():
            if self.router.poll(20, zmq.POLLIN):
                ident, msg = recv_routed(self.router)
                self.statuses += 1
                cur = {"run_id": "live01", "name": "synth-live", "env_steps": self.step, "total_steps": 3000,
                       "sps": 400.0, "curriculum/task": "Corridor-R2", "curriculum/progress": self.step / 3000,
                       "run_dir": str(self.run_dir)}
                send_routed(self.router, ident, Message(Kind.REPLY, sender="learner", meta={
                    "current": cur, "queued": [], "finished": [], "actors": [{"alive": True, "incarnation": 0}]}))
            if time.monotonic() >= next_pub and i < 30:
                self.step = 100 * i
                send(self.pub, Message(Kind.METRICS, sender="learner", seq=i, meta=self.record(i)))
                i, next_pub = i + 1, time.monotonic() + 0.15

    def __enter__(self) -> "FakeLearner":
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(5)
        self.pub.close(0)
        self.router.close(0)
        self.ctx.term()


def test_live_plain_mode_follows_the_metrics_socket(tmp_path: Path, make_synthetic_run: Callable) -> None:
    make_synthetic_run(tmp_path / "run")  # the live run's config.yaml names the tasks
    address = free_tcp_base()
    with FakeLearner(address, tmp_path / "run") as learner:
        proc = subprocess.run([sys.executable, "-m", "deploy.watch", address, "--max-records", "6",
                               "--status-every", "0.5", "--duration", "30"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == f"watching {address}"
    assert "run synth-live (live01): 3,000 steps, 3 tasks" in lines
    progress = [l for l in lines if l.startswith("step ")]
    assert len(progress) == 6
    steps = [int(l.split()[1].split("/")[0].replace(",", "")) for l in progress]
    assert steps == sorted(steps) and all(s % 100 == 0 and s > 0 for s in steps)
    assert all(l.endswith("train Corridor-R2 +0.250") and "| lag 2.0/5 | actors 3 alive, 0 restarts |" in l
               and "/3,000 (" in l and "task 2/3 Corridor-R2 (corridor)" in l for l in progress)
    evals = [l for l in lines if l.startswith("eval step ")]
    assert len(evals) == 3 and all("(-0.020)" in l for l in evals[1:]), evals
    assert lines[-1] == "watch: running after 6 records"
    assert learner.statuses >= 1


def test_live_dashboard_on_a_terminal_exits_cleanly_on_ctrl_c(tmp_path: Path, make_synthetic_run: Callable) -> None:
    make_synthetic_run(tmp_path / "run")
    address = free_tcp_base()
    with FakeLearner(address, tmp_path / "run"):
        proc, fd = _spawn_tty([address, "--status-every", "0.5"])
        try:
            text = _read_pty(fd, proc, lambda t: LIVE_ROW.search(t) is not None, timeout=30)
            proc.send_signal(signal.SIGINT)
            text += _read_pty(fd, proc, lambda t: False, timeout=10)
            try:
                code: Optional[int] = proc.wait(timeout=10)
            except subprocess.TimeoutExpired:  # show where it hangs: faulthandler dumps every thread on SIGABRT
                proc.send_signal(signal.SIGABRT)
                text += _read_pty(fd, proc, lambda t: False, timeout=5)
                code = None
        finally:
            if proc.poll() is None:
                proc.kill()
            os.close(fd)
    assert code == 0, text[-2000:]
    assert "dpnet watch · synth-live (live01)" in text
    assert LIVE_ROW.search(text)
    assert "stopped (Ctrl-C)" in text and "Traceback" not in text and "KeyboardInterrupt" not in text


def test_follow_reads_appended_records_and_stops_when_the_run_ends(tmp_path: Path, make_synthetic_run: Callable) -> None:
    make_synthetic_run(tmp_path / "run")
    run = tmp_path / "run"
    full = (run / "metrics.jsonl").read_text().splitlines(keepends=True)
    (run / "summary.json").unlink()
    (run / "evaluations.json").unlink()  # evaluations then come from eval/<task>/return in the records
    (run / "metrics.jsonl").write_text("".join(full[:3]) + full[3][:20])  # ends in a half-written line
    out = io.StringIO()
    t = threading.Thread(target=watch, args=(str(run),), kwargs={"out": out, "follow": True, "duration_s": 30})
    t.start()
    time.sleep(1.0)
    assert len([l for l in out.getvalue().splitlines() if l.startswith("step ")]) == 3
    extra = json.loads(full[4])
    extra.update({"eval/Corridor-R2/return": -0.25, "eval/Corridor-R2/episodes": 4, "dpnet/Corridor-R2/edd": 4.5})
    with open(run / "metrics.jsonl", "a") as f:
        f.write(full[3][20:] + json.dumps(extra) + "\n")
    time.sleep(1.0)
    (run / "summary.json").write_text(json.dumps({"name": "synth", "run_id": "r1", "state": "finished"}))
    t.join(10)
    assert not t.is_alive()
    lines = out.getvalue().splitlines()
    assert [l.split(" | ")[0] for l in lines if l.startswith("step ")] == [
        "step 250/3,000 (8.3%)", "step 500/3,000 (16.7%)", "step 750/3,000 (25.0%)", "step 1,000/3,000 (33.3%)",
        "step 1,250/3,000 (41.7%)"]
    assert "eval step 1,250 | Corridor-R2 -0.250 (—) | avg -0.250" in lines
    assert lines[-1] == "watch: finished after 5 records"


STAGED = """
name: staged
tasks:
  - {id: dpnet/Go1-Flat-v0, name: Flat, type: walking}
  - {id: dpnet/Go1-Gap-v0, name: Gap, type: parkour}
env:
  observation: proprio-scandots
model: {arch: mlp}
curriculum:
  stages:
    - {name: walk, steps: 1000, role: atomic, tasks: [{task: Flat}]}
    - {name: parkour, steps: 3000, role: compositional, tasks: [{task: Flat, share: 4}, {task: Gap, share: 6}]}
"""


def test_a_staged_curriculum_shows_its_stage_and_parallel_tasks(tmp_path: Path) -> None:
    (tmp_path / "config.yaml").write_text(STAGED)
    (tmp_path / "metrics.jsonl").write_text(json.dumps(
        {"step": 2000, "time": 1.0, "perf/avg_sps": 100.0, "curriculum/task": "Flat", "curriculum/task_index": 1,
         "curriculum/stage": "parkour", "curriculum/stage_index": 1, "curriculum/progress": 0.5,
         "curriculum/task_progress": 1 / 3, "train/Flat/return": 0.5, "train/Gap/return": -0.1}) + "\n")
    out = io.StringIO()
    assert watch(str(tmp_path), out=out) == 0
    line = out.getvalue().splitlines()[1]
    assert line.startswith("step 2,000/4,000 (50.0%) | stage 2/2 parkour (compositional) · tasks Flat, Gap | "
                           "ETA 0m20s"), line
    # the stage's tasks train together: the line gives their mean, not the first task's return
    assert line.endswith(" | train parkour mean +0.200 (2 of 2 tasks)"), line
