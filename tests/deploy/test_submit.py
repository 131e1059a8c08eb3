"""`dpnet submit` / `status` / `cancel` against a real idle learner process on loopback."""
from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from protocol.endpoints import free_tcp_base

pytestmark = [pytest.mark.slow, pytest.mark.timeout(180)]

CONFIG = """
name: {name}
tasks: [{{id: MiniHack-Room-Random-5x5-v0}}]
model: {{arch: cnn, channels: [4], hidden: [16]}}
curriculum: {{steps_per_task: 1000000}}
"""


def dpnet(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "deploy.cli", *args], capture_output=True, text=True, timeout=timeout)


def status(address: str) -> dict:
    out = dpnet("status", "--learner", address, "--json")
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_submit_status_cancel(tmp_path: Path) -> None:
    address = free_tcp_base()
    learner = subprocess.Popen([sys.executable, "-m", "deploy.cli", "learner", "--bind", address,
                                "--runs-root", str(tmp_path / "runs")], stdout=subprocess.DEVNULL,
                               stderr=subprocess.STDOUT)
    try:
        # the learner starts idle; wait until it answers
        deadline = time.monotonic() + 60
        while dpnet("status", "--learner", address, "--timeout", "2").returncode != 0:
            assert time.monotonic() < deadline and learner.poll() is None, "learner did not come up"
        assert status(address)["current"] is None

        a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
        a.write_text(CONFIG.format(name="first"))
        b.write_text(CONFIG.format(name="second"))
        out_a, out_b = dpnet("submit", str(a), "--learner", address), dpnet("submit", str(b), "--learner", address)
        assert out_a.returncode == 0 and out_b.returncode == 0, out_a.stderr + out_b.stderr
        run_a, run_b = out_a.stdout.strip(), out_b.stdout.strip()
        assert re.fullmatch(r"[0-9a-f]{12}", run_a) and run_a != run_b

        deadline = time.monotonic() + 60
        while (status(address)["current"] or {}).get("run_id") != run_a:
            assert time.monotonic() < deadline, "the first run did not start"
            time.sleep(0.3)
        st = status(address)
        assert [q["run_id"] for q in st["queued"]] == [run_b]
        text = dpnet("status", "--learner", address).stdout
        assert f"running  {run_a}  first" in text and f"queued   {run_b}  second" in text

        # a bad file is refused client-side with the file, key path and problem
        bad = tmp_path / "bad.yaml"
        bad.write_text("tasks: [{id: MiniHack-Room-Random-5x5-v0}]\nlearner: {batchsize: 4}\n")
        out = dpnet("submit", str(bad), "--learner", address)
        assert out.returncode != 0 and "learner.batchsize: unknown key (did you mean 'batch_size'?)" in out.stderr

        out = dpnet("cancel", run_b, "--learner", address)
        assert out.returncode == 0 and "queued" in out.stdout
        out = dpnet("cancel", run_a, "--learner", address)
        assert out.returncode == 0 and "running" in out.stdout
        out = dpnet("cancel", "nosuchrun", "--learner", address)
        assert out.returncode != 0 and "no queued or running run" in out.stderr

        deadline = time.monotonic() + 60
        while not any(f["run_id"] == run_a for f in status(address)["finished"]):
            assert time.monotonic() < deadline, "the cancelled run did not finish"
            time.sleep(0.3)
        st = status(address)
        assert st["current"] is None and st["queued"] == []
        assert [f["state"] for f in st["finished"] if f["run_id"] == run_a] == ["cancelled"]
        assert learner.poll() is None, "the learner must keep serving"
    finally:
        learner.terminate()
        learner.wait(30)


def test_status_without_a_learner_says_so() -> None:
    out = dpnet("status", "--learner", free_tcp_base(), "--timeout", "1")
    assert out.returncode != 0 and "no answer from a learner" in out.stderr
