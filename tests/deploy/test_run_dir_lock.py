"""One owner per run directory: a second supervisor or learner on a live run directory is refused before it
writes anything, with the owner's pid in the message; the lock dies with its process (SIGKILL included)."""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from learner.run.dirlock import RunDirBusy, RunDirLock

pytestmark = pytest.mark.timeout(240)


def test_a_second_owner_is_refused_with_the_owners_pid_and_a_released_lock_is_free(tmp_path: Path) -> None:
    first = RunDirLock(str(tmp_path), "supervisor").acquire()
    with pytest.raises(RunDirBusy) as exc:
        RunDirLock(str(tmp_path), "supervisor").acquire()
    text = str(exc.value)
    assert str(tmp_path) in text and "another supervisor" in text
    assert f"pid {__import__('os').getpid()}" in text
    with RunDirLock(str(tmp_path), "learner"):  # another role is another file: the supervisor's learner
        pass
    first.release()
    with RunDirLock(str(tmp_path), "supervisor"):
        pass


def test_a_missing_run_directory_is_an_os_error_not_a_new_directory(tmp_path: Path) -> None:
    with pytest.raises(OSError):
        RunDirLock(str(tmp_path / "nope"), "supervisor").acquire()
    assert not (tmp_path / "nope").exists()


def test_a_killed_owner_leaves_no_stale_lock(tmp_path: Path) -> None:
    code = ("import sys, time; from learner.run.dirlock import RunDirLock; "
            f"lock = RunDirLock({str(tmp_path)!r}, 'supervisor').acquire(); print('held', flush=True); time.sleep(60)")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "held"
        with pytest.raises(RunDirBusy, match=f"pid {proc.pid}"):
            RunDirLock(str(tmp_path), "supervisor").acquire()
    finally:
        proc.kill()
        proc.wait()
    with RunDirLock(str(tmp_path), "supervisor"):  # the kernel dropped the dead process's lock
        pass


def _cli(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "deploy.cli", *args], stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True, timeout=timeout, check=False)


def test_a_second_run_learner_or_resume_on_a_live_run_directory_is_refused_and_writes_nothing(
        tmp_path: Path, tiny_config, dpnet_popen) -> None:
    run_dir = tmp_path / "run"
    live_cfg, other_cfg = tmp_path / "live.yaml", tmp_path / "other.yaml"
    live_cfg.write_text(tiny_config("live", 1, 200_000))
    other_cfg.write_text(tiny_config("other", 2, 1_000))
    proc = dpnet_popen(str(live_cfg), "--run-dir", str(run_dir))
    try:
        deadline = time.monotonic() + 120
        while not (run_dir / "metrics.jsonl").exists():  # the live run trains
            assert proc.poll() is None, proc.stdout.read()[-3000:]
            assert time.monotonic() < deadline, "the live run did not start training in 120 s"
            time.sleep(0.3)
        config_before = (run_dir / "config.yaml").read_text()
        endpoints_before = (run_dir / "endpoints.json").read_text()
        for args in (("run", str(other_cfg), "--run-dir", str(run_dir)), ("run", "--resume", str(run_dir)),
                     ("run", str(other_cfg), "--run-dir", str(run_dir), "--backend", "ray"),
                     ("learner", "--bind", "tcp://127.0.0.1:0", "--insecure", "--config", str(other_cfg),
                      "--run-dir", str(run_dir))):
            out = _cli(*args)
            role = args[0] if args[0] == "learner" else "supervisor"
            assert out.returncode == 2, (args, out.stdout[-2000:])
            assert f"run directory {run_dir} is in use by another {role} (pid " in out.stdout, out.stdout[-2000:]
        assert (run_dir / "config.yaml").read_text() == config_before  # nothing of the live run overwritten
        assert (run_dir / "endpoints.json").read_text() == endpoints_before
        assert proc.poll() is None  # and the live run is still training
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(90)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    with RunDirLock(str(run_dir), "supervisor"), RunDirLock(str(run_dir), "learner"):  # free once it exited
        pass


def test_a_ray_run_into_a_new_run_directory_checks_its_config_before_making_the_directory(tmp_path: Path) -> None:
    # with --backend ray the driver makes a new --run-dir itself (to own it before the Ray learner writes in
    # it), so a bad config must be refused first: no empty run directory is left behind
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\ntasks: [{id: MiniHack-Room-Random-5x5-v0}]\nlearner: {batch_sise: 8}\n")
    out = _cli("run", str(bad), "--run-dir", str(tmp_path / "new"), "--backend", "ray")
    assert out.returncode == 2, out.stdout[-2000:]
    assert "batch_sise" in out.stdout, out.stdout[-2000:]
    assert not (tmp_path / "new").exists()
