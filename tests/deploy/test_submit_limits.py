"""Hostile submissions to a real learner process on loopback are refused before they are queued, and the
learner keeps answering; a run that fails makes `dpnet run` fail."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zmq

from protocol.control import request
from protocol.endpoints import derive_endpoints, free_tcp_base
from protocol.errors import TransportError
from protocol.messages import Kind, Message
from protocol.sockets import make_socket, send

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]

REPO = Path(__file__).resolve().parents[2]
ONE_TASK = "tasks: [{id: MiniHack-Room-Random-5x5-v0}]\nmodel: {arch: cnn, channels: [4], hidden: [16]}\n"
BOMB = ("name: bomb\n" + ONE_TASK + "env:\n  env_kwargs:\n    a0: &a0 [x, x, x, x, x, x, x, x, x, x]\n"
        + "".join(f"    a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]\n" for i in range(1, 12)))


def dpnet(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "deploy.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)


def _status(address: str) -> dict:
    out = dpnet("status", "--learner", address, "--json", "--timeout", "10")
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def _submit_raw(address: str, meta: dict) -> Message:
    """A SUBMIT frame built here, not by `dpnet submit` (which would refuse most of these itself)."""
    return request(derive_endpoints(address).control, Message(Kind.SUBMIT, meta=meta), timeout_s=10)


@pytest.fixture
def learner(tmp_path: Path):
    address = free_tcp_base()
    proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", "learner", "--bind", address, "--device", "cpu",
                             "--runs-root", str(tmp_path / "runs")], cwd=REPO,
                            stdout=open(tmp_path / "learner.log", "wb"), stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 90
        while dpnet("status", "--learner", address, "--timeout", "2").returncode != 0:
            assert time.monotonic() < deadline and proc.poll() is None, "learner did not come up"
        yield address, proc
    finally:
        proc.terminate()
        proc.wait(30)


def test_hostile_submissions_are_refused_and_the_learner_keeps_answering(learner, tmp_path: Path) -> None:
    address, proc = learner
    ctx = zmq.Context()
    actor = make_socket(ctx, zmq.DEALER, derive_endpoints(address).control, bind=False)
    try:
        # an actor is connected, so an accepted run would send it a task assignment at once
        send(actor, Message(Kind.HELLO, sender="fake-actor", meta={"role": "actor"}))
        assert actor.poll(10_000), "no WELCOME"
        cases = [
            ({"config": ONE_TASK + "actors: {envs_per_actor: 1e20}\n", "source": "huge.yaml"},
             "huge.yaml: actors.envs_per_actor: expected a value in [1, 4096], got 100000000000000000000"),
            ({"config": ONE_TASK + "seed: 18446744073709551615\n", "source": "seed.yaml"},
             "seed.yaml: seed: expected a value in [0, 4_294_967_295], got 18446744073709551615"),
            ({"config": ONE_TASK + "env: {env_kwargs: {x: 100000000000000000000}}\n", "source": "kw.yaml"},
             "kw.yaml: env.env_kwargs.x: integer 100000000000000000000 is outside the 64-bit range"),
            ({"config": ONE_TASK + "name: ../../somewhere\n", "source": "dots.yaml"},
             "dots.yaml: name: expected a run name of letters, digits"),
            ({"config": ONE_TASK + f"name: {tmp_path / 'abs'}\n", "source": "abs.yaml"},
             "abs.yaml: name: expected a run name of letters, digits"),
            ({"config": BOMB, "source": "bomb.yaml"},
             "bomb.yaml: <top level>: refused: aliases expand the document beyond 1,000,000 nodes"),
            ({"config": ONE_TASK + "env:\n  env_kwargs: &a {x: *a}\n", "source": "loop.yaml"},
             "loop.yaml: <top level>: refused: an alias refers to a node that contains it"),
            ({"config": "tasks: \x01\x02\x03\x7f", "source": "bin.yaml"}, "bin.yaml: <top level>: not a text YAML file"),
            ({"config": ONE_TASK.replace("hidden", "hiden"), "source": "model.yaml"},
             "model.yaml: model.hiden: unknown key (did you mean 'hidden'?)"),
            ({"config": 18446744073709551615, "source": -9223372036854775808}, "SUBMIT needs the YAML text"),
            ({"config": ONE_TASK + "seed: -1\n", "source": 18446744073709551615},
             "18446744073709551615: seed: expected a value in [0, 4_294_967_295], got -1"),
        ]
        for meta, want in cases:
            reply = _submit_raw(address, meta)
            assert reply.kind == Kind.ERROR and want in reply.meta["error"], (meta.get("source"), reply.meta)
            assert proc.poll() is None
            st = _status(address)  # the control thread still answers
            assert st["current"] is None and st["queued"] == [] and st["finished"] == []

        # a frame over the transport's limits is dropped or refused, never fatal
        try:
            reply = _submit_raw(address, {"config": "x" * ((1 << 20) + 1), "source": "big.yaml"})
            assert reply.kind == Kind.ERROR
        except TransportError:
            pass
        assert proc.poll() is None and _status(address)["queued"] == []

        # a sound submission still runs, in a directory inside the runs root; the actor gets its assignment
        reply = _submit_raw(address, {"config": "name: fine.run_1\n" + ONE_TASK, "source": "fine.yaml"})
        assert reply.kind == Kind.REPLY, reply.meta
        run_id = reply.meta["run_id"]
        deadline = time.monotonic() + 90
        while (_status(address)["current"] or {}).get("run_id") != run_id:
            assert time.monotonic() < deadline and proc.poll() is None, "the run did not start"
            time.sleep(0.3)
        run_dir = _status(address)["current"]["run_dir"]
        root = os.path.realpath(tmp_path / "runs")
        assert os.path.dirname(os.path.realpath(run_dir)) == root
        assert os.path.basename(run_dir).startswith("fine.run_1-")
        assert dpnet("cancel", run_id, "--learner", address).returncode == 0
        deadline = time.monotonic() + 60
        while not _status(address)["finished"]:
            assert time.monotonic() < deadline, "the cancelled run did not finish"
            time.sleep(0.3)
        assert sorted(os.listdir(root)) == [os.path.basename(run_dir)]
        assert proc.poll() is None
    finally:
        actor.close(0)
        ctx.term()


def test_a_failed_run_fails_dpnet_run(tmp_path: Path) -> None:
    """The model passes the schema but cannot be built for MiniHack's glyphs: the learner's run fails, and
    the learner's exit code (so `dpnet run`'s) says so."""
    cfg = tmp_path / "unbuildable.yaml"
    cfg.write_text("name: unbuildable\ntasks: [{id: MiniHack-Room-Random-5x5-v0}]\nmodel: {arch: dpnet-mlp}\n"
                   "learner: {device: cpu}\n")
    run_dir = tmp_path / "run"
    out = dpnet("run", str(cfg), "--actors", "0", "--run-dir", str(run_dir), "--device", "cpu", timeout=180)
    assert out.returncode == 1, out.stdout + out.stderr
    log = (run_dir / "logs" / "learner.log").read_text()
    assert "could not start" in log and "dpnet-mlp needs a flat observation vector" in log


def test_learner_exit_code_with_exit_when_done(tmp_path: Path) -> None:
    """`dpnet learner --config --exit-when-done`: 1 when the run failed (here: nothing to resume from)."""
    cfg = tmp_path / "ok.yaml"
    cfg.write_text("name: ok\n" + ONE_TASK)
    run_dir = tmp_path / "empty-run"
    out = dpnet("learner", "--bind", free_tcp_base(), "--config", str(cfg), "--run-dir", str(run_dir), "--resume",
                "--exit-when-done", "--device", "cpu", "--runs-root", str(tmp_path / "runs"), timeout=180)
    assert out.returncode == 1, out.stdout + out.stderr
