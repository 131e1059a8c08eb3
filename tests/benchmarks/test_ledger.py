"""The CPU-time ledger of benchmarks/ledger.py: the fields a real run writes, their accounting, /proc sampling.

``real_run_dir`` (tests/conftest.py) is one short real `dpnet run` (1 actor x 4 envs), made once per session.
"""
from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from benchmarks.common import read_metrics
from benchmarks.ledger import ProcTree, bars, dpnet_ledger, dpnet_role, draw, ledger_records, per_1k, proc_section
from protocol.cputime import ACTOR_COMPONENTS, LEARNER_COMPONENTS


def test_a_tiny_runs_metrics_carry_the_ledger(real_run_dir: Path) -> None:
    recs = ledger_records(read_metrics(str(real_run_dir)), actors=1)
    assert len(recs) >= 2
    last = recs[-1]
    for c in (*LEARNER_COMPONENTS, "process"):
        assert last[f"cpu/learner/{c}_s"] >= 0
    for c in (*ACTOR_COMPONENTS, "process"):
        assert last[f"cpu/actors/{c}_s"] >= 0
    assert last["cpu/actors/count"] == 1 and last["cpu/actors/steps"] > 0
    for key in ("cpu/actors/env_step_s", "cpu/actors/env_reset_s", "cpu/actors/inference_s",
                "cpu/learner/receive_s", "cpu/learner/forward_s", "cpu/learner/backward_s",
                "cpu/learner/optimizer_s", "cpu/learner/publish_s"):
        assert last[key] > 0, key
    for a, b in zip(recs, recs[1:]):  # cumulative: never decreasing
        assert all(b[k] >= a[k] for k in a if k.startswith("cpu/learner/"))


def test_the_ledger_accounts_no_more_than_the_processes_cpu(real_run_dir: Path) -> None:
    metrics = read_metrics(str(real_run_dir))
    led = dpnet_ledger(metrics, actors=1)
    assert led is not None
    recs = ledger_records(metrics, actors=1)
    a = recs[0]
    b = [r for r in recs if r["cpu/actors/steps"] > a["cpu/actors/steps"]][-1]  # the last newer heartbeat
    assert led["window"]["trained_steps"] == b["step"] - a["step"] > 0
    assert led["window"]["actor_steps"] == b["cpu/actors/steps"] - a["cpu/actors/steps"] > 0
    for side, prefix, comps in (("actor", "cpu/actors/", ACTOR_COMPONENTS), ("learner", "cpu/learner/", LEARNER_COMPONENTS)):
        s = led[side]
        assert all(s["cpu_s"][c] >= 0 for c in comps)
        covered = sum(s["cpu_s"][c] for c in comps)
        # each component is thread CPU time of that process, charged when its interval ends: the sum can
        # exceed the process clock's difference only by what was in flight at the first record (ms)
        assert covered <= s["cpu_s"]["process"] + 0.01
        assert s["cpu_s"]["other"] == pytest.approx(max(0.0, s["cpu_s"]["process"] - covered))
        for c in (*comps, "other", "process"):  # per 1,000 of this side's own steps
            assert s["per_1k_steps"][c] == pytest.approx(per_1k(s["cpu_s"][c], s["steps"]))
        assert s["cpu_s"]["process"] == pytest.approx(float(b[f"{prefix}process_s"]) - float(a[f"{prefix}process_s"]))
    assert per_1k(2.0, 4000) == 0.5 and per_1k(1.0, 0) == 0.0


def test_bars_of_a_ledger_and_the_figure(real_run_dir: Path, tmp_path: Path) -> None:
    led = dpnet_ledger(read_metrics(str(real_run_dir)), actors=1)
    seg = bars(led, "dpnet")
    assert seg["actor: env_step"] == led["actor"]["per_1k_steps"]["env_step"]
    expected = sum(led[side]["per_1k_steps"][c] for side, comps in (("actor", ACTOR_COMPONENTS),
                                                                    ("learner", LEARNER_COMPONENTS))
                   for c in (*comps, "other"))
    assert sum(seg.values()) == pytest.approx(expected)  # every component once, and what no timer covers
    png = draw({"dpnet": ("dpnet", led)}, str(tmp_path / "ledger.png"))
    assert Path(png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_proc_tree_measures_a_real_process_tree() -> None:
    burner = ("import subprocess, sys, time\n"
              "child = subprocess.Popen([sys.executable, '-c', 'import time\\nt = time.process_time()\\n"
              "while time.process_time() - t < 0.3: pass\\ntime.sleep(0.3)'])\n"
              "child.wait()\n")
    proc = subprocess.Popen([sys.executable, "-c", burner])
    tree = ProcTree(proc.pid, lambda pid, cmd: "parent" if pid == proc.pid else "child")
    t0 = time.time()
    while proc.poll() is None:
        tree.sample()
        time.sleep(0.02)
    t1 = time.time()
    roles = tree.by_role(t0, t1)
    assert roles["child"]["processes"] == 1 and roles["child"]["cpu_s"] >= 0.2  # its last sample: after burning
    assert all(0 <= r["cpu_s"] <= (t1 - t0) * 2 for r in roles.values())
    sec = proc_section(tree, t0, t1, 1000)
    assert sec["per_1k_steps"]["child"] == pytest.approx(sec["cpu_s"]["child"])


def test_cpu_between_interpolates_and_keeps_a_gone_process_last_value() -> None:
    tree = ProcTree(1, lambda pid, cmd: "x")
    tree.samples = [(0.0, {7: {"cpu_s": 0.0, "threads": {"python": 0.0}}}),
                    (10.0, {7: {"cpu_s": 5.0, "threads": {"python": 4.0, "zmq_io": 1.0}}, 8: {"cpu_s": 2.0, "threads": {}}}),
                    (20.0, {8: {"cpu_s": 4.0, "threads": {}}})]  # 7 is gone after t=10
    got = tree.cpu_between(2.0, 15.0)
    assert got[7]["cpu_s"] == pytest.approx(5.0 - 1.0)
    assert got[7]["threads"]["zmq_io"] == pytest.approx(1.0 - 0.2)  # 0 at t=0 (not yet running), 1 at t=10
    assert got[8]["cpu_s"] == pytest.approx(3.0 - 0.0)  # before first seen: 0


def test_dpnet_roles_from_command_lines() -> None:
    py = "/usr/bin/python3 -m deploy.cli"
    assert dpnet_role(1, f"{py} learner --bind tcp://x") == "learner"
    assert dpnet_role(1, f"{py} actor --connect tcp://x --name actor-0") == "actor"
    assert dpnet_role(1, f"{py} run cfg.yaml --run-dir d") == "supervisor"
    assert dpnet_role(1, "/usr/bin/python3 something") == "other"
