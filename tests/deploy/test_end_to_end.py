"""End to end over real sockets: `dpnet run` with a learner and two actor processes on loopback.

One actor is SIGKILLed mid-run; the supervisor must restart it (new incarnation) and training must
go on to the end of the budget. Afterwards every unroll an actor sent is accounted for at the
learner, actors trained on newer parameter versions, and no process is left behind.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from learner.transport.accounting import FATES

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

CONFIG = {"name": "e2e", "seed": 3, "steps_per_task": 40000, "actors": 2,
          "learner": {"batch_size": 8, "max_policy_lag": 3, "log_every_s": 2, "checkpoint_every_s": 5}}


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie still answers kill(0): read its state
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def _wait_for(pred, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        val = pred()
        if val:
            return val
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def test_run_survives_sigkill_and_accounts_for_every_unroll(tmp_path: Path, tiny_config) -> None:
    cfg = tmp_path / "e2e.yaml"
    cfg.write_text(tiny_config(**CONFIG))
    run_dir = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", "run", str(cfg), "--run-dir", str(run_dir)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        sup = run_dir / "supervisor.json"
        _wait_for(lambda: (_read_json(sup) or {}).get("actors"), 60, "the supervisor to start actors")
        # wait until training is under way (a metrics record with some updates)
        metrics = run_dir / "metrics.jsonl"
        _wait_for(lambda: metrics.exists() and any(json.loads(l).get("perf/updates", 0) >= 20
                                                   for l in metrics.read_text().splitlines() if l.strip()),
                  120, "20 updates")
        victim = _read_json(sup)["actors"]["actor-0"]["pids"][-1]
        os.kill(victim, signal.SIGKILL)
        _wait_for(lambda: (_read_json(sup) or {})["actors"]["actor-0"]["restarts"] >= 1, 30, "a restart")
        out, _ = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, out[-3000:]

    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["state"] == "finished"
    assert summary["env_steps"] >= 40000
    assert (run_dir / "checkpoints" / "latest.pt").exists()
    assert "SPS" in out and "ETA" in out  # the periodic progress line

    acc = json.loads((run_dir / "accounting.json").read_text())
    senders = acc["senders"]
    assert acc["malformed"] == 0
    # the killed actor's first incarnation and its restart both reported unrolls
    assert "actor-0#0" in senders and "actor-0#1" in senders and "actor-1#0" in senders
    fates = FATES  # batched, discarded, dropped_lag, dropped_task, rejected, leftover
    for key, s in senders.items():
        assert s["received"] == sum(s[f] for f in fates), (key, s)
        assert s["rejected"] == 0, (key, s)
        assert s["missing"] == 0, (key, s)
    # actors that stopped cleanly said how many unrolls they sent: all arrived
    clean = {k: s for k, s in senders.items() if s["sent"] is not None}
    assert "actor-1#0" in clean and "actor-0#1" in clean
    for key, s in clean.items():
        assert s["sent"] == s["received"], (key, s)
    # actors acted with newer and newer parameters
    assert senders["actor-1#0"]["max_version"] > 10
    assert senders["actor-0#1"]["max_version"] > senders["actor-0#0"]["max_version"] >= 0

    info = _read_json(run_dir / "supervisor.json")
    pids = info["learner"]["pids"] + [p for a in info["actors"].values() for p in a["pids"]]
    assert not [p for p in pids if _alive(p)], "processes left behind"
    # every actor ran with a private TMPDIR for NLE's per-environment folders; all are removed, the
    # SIGKILLed one's too
    assert not (run_dir / "tmp").exists() or not any((run_dir / "tmp").iterdir())
