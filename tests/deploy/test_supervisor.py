"""The supervisor's own bookkeeping: stale private temporary folders of a killed supervisor are removed, and
its children's thread environment."""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from deploy.supervisor import Supervisor, child_env


def test_stale_temp_folders_of_an_earlier_supervisor_are_removed_live_ones_kept(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    dead = subprocess.Popen(["true"])
    dead.wait()
    live = subprocess.Popen(["sleep", "30"])
    try:
        # what a SIGKILLed supervisor leaves: supervisor.json and the folders of its actors' starts
        (run_dir / "tmp").mkdir(parents=True)
        for entry in ("actor-0-1", "actor-0-2", "actor-1-1", "actor-9-1", "junk"):
            (run_dir / "tmp" / entry).mkdir()
            (run_dir / "tmp" / entry / "nle-xyz").write_text("x")
        (run_dir / "supervisor.json").write_text(json.dumps(
            {"learner": {"pids": [dead.pid]},
             "actors": {"actor-0": {"pids": [dead.pid, live.pid]}, "actor-1": {"pids": [dead.pid]}}}))
        sup = Supervisor("tcp://127.0.0.1:1", str(tmp_path / "c.yaml"), str(run_dir), num_actors=2, restart_limit=0)
        removed = sup.clean_stale_tmp()
        assert sorted(removed) == ["actor-0-1", "actor-1-1", "actor-9-1", "junk"]
        assert sorted(p.name for p in (run_dir / "tmp").iterdir()) == ["actor-0-2"]  # its process still runs
    finally:
        live.kill()
        live.wait()
    assert sup.clean_stale_tmp() == ["actor-0-2"]  # once that process is gone, its folder goes too


def test_no_temp_folder_and_no_record_is_fine(tmp_path: Path) -> None:
    sup = Supervisor("tcp://127.0.0.1:1", str(tmp_path / "c.yaml"), str(tmp_path / "run"), num_actors=1,
                     restart_limit=0)
    assert sup.clean_stale_tmp() == []


def test_child_env_sets_the_thread_counts_and_leaves_openmp_waiting_to_libgomp(monkeypatch: pytest.MonkeyPatch) -> None:
    # libgomp's own spin-then-sleep is kept: benchmarks/pipeline_speed.py measured OMP_WAIT_POLICY=PASSIVE
    # slower on a two-thread locomotion learner (11,694 against 12,526 SPS)
    for var in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT"):
        monkeypatch.delenv(var, raising=False)
    env = child_env(2, "/tmp/x")
    assert (env["OMP_NUM_THREADS"], env["MKL_NUM_THREADS"], env["OPENBLAS_NUM_THREADS"]) == ("2", "2", "2")
    assert env["TMPDIR"] == "/tmp/x" and "OMP_WAIT_POLICY" not in env and "GOMP_SPINCOUNT" not in env
    monkeypatch.setenv("OMP_WAIT_POLICY", "PASSIVE")  # a user's own setting travels
    assert child_env(1)["OMP_WAIT_POLICY"] == "PASSIVE"
