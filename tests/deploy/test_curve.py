"""CURVE end to end (issue 12): a real `dpnet learner --keys` process, real CLI processes and real sockets.

One idle learner with keys serves the whole first test: clients without keys get nothing and are
counted, an actor key may ask STATUS but not SUBMIT or CANCEL, an admin key may do everything, and
unrolls pushed by unauthenticated peers never reach the run's accounting. The bind rule (a public
address needs ``--keys`` or ``--insecure``) and `dpnet run` with its throw-away keys are checked apart.
"""
from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Callable, Iterator

import numpy as np
import pytest
import zmq

from protocol.auth import ClientKeys, Security, generate_keys, load_client_keys
from protocol.control import request
from protocol.endpoints import derive_endpoints, free_tcp_base
from protocol.messages import Kind, Message
from protocol.sockets import make_socket, send

pytestmark = [pytest.mark.slow, pytest.mark.timeout(120)]

CONFIG = """
name: curve
tasks: [{id: MiniHack-Room-Random-5x5-v0}]
model: {arch: cnn, channels: [4], hidden: [16]}
curriculum: {steps_per_task: 1000000}
"""


def dpnet(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "deploy.cli", *args], capture_output=True, text=True, timeout=timeout)


def _wait_for(what: str, cond: Callable[[], Any], timeout_s: float = 60.0) -> Any:
    deadline = time.monotonic() + timeout_s
    while not (value := cond()):
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.2)
    return value


@pytest.fixture
def curve_learner(tmp_path: Path) -> Iterator[SimpleNamespace]:
    """An idle `dpnet learner --keys` on loopback; yields address, key directory and an admin STATUS."""
    keys = generate_keys(str(tmp_path / "keys")).path
    address = free_tcp_base()
    proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", "learner", "--bind", address, "--keys", keys,
                             "--runs-root", str(tmp_path / "runs"), "--log-file", str(tmp_path / "learner.log")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    admin = Security.client(load_client_keys(keys, "admin"))
    control = derive_endpoints(address).control

    def status() -> dict[str, Any]:
        reply = request(control, Message(Kind.STATUS), timeout_s=10, security=admin)
        assert reply.kind == Kind.REPLY, reply.meta
        return reply.meta

    def up() -> bool:
        assert proc.poll() is None, (tmp_path / "learner.log").read_text()
        try:
            request(control, Message(Kind.STATUS), timeout_s=1, security=admin)
            return True
        except Exception:  # noqa: BLE001 - not up yet
            return False

    try:
        _wait_for("the learner to answer an admin STATUS", up)
        yield SimpleNamespace(address=address, keys=keys, status=status, proc=proc, control=control)
    finally:
        proc.terminate()
        proc.wait(30)


def _actor_host_keys(keys: str, dest: Path) -> str:
    """What a deployment hands an actor host: learner.key, actor.key and actor.key_secret only."""
    dest.mkdir()
    for name in ("learner.key", "actor.key", "actor.key_secret"):
        shutil.copy2(os.path.join(keys, name), dest / name)
    return str(dest)


def _unroll(make_trajectory: Callable, run_id: str, sender: str) -> Message:
    """A well-formed TRAJECTORY naming ``run_id`` (its shapes need not fit: it is counted received either way)."""
    spec = SimpleNamespace(unroll_length=2, obs_shape=(3,), obs_dtype=np.uint8, head="categorical", num_actions=4)
    return make_trajectory(spec, 1, run_id=run_id, task="t", sender=sender).to_message()


def test_roles_and_unauthenticated_clients(curve_learner: SimpleNamespace, tmp_path: Path,
                                           make_trajectory: Callable) -> None:
    lrn = curve_learner
    # no keys: no answer, the helpful hint, within the timeout; the learner counts the refused handshakes
    t0 = time.monotonic()
    out = dpnet("status", "--learner", lrn.address, "--timeout", "2")
    assert out.returncode != 0 and "does it require CURVE keys?" in out.stderr, out.stderr
    assert time.monotonic() - t0 < 30
    _wait_for("protocol/unauthenticated > 0", lambda: lrn.status()["protocol"]["unauthenticated"] > 0, 10)
    watch = dpnet("watch", lrn.address, "--plain", "--duration", "3", "--status-every", "1")
    assert watch.returncode == 0 and "does it require CURVE keys?" in watch.stdout, watch.stdout + watch.stderr

    # an actor key (only the actor pair, as on an actor host): STATUS yes, SUBMIT and CANCEL no
    actor = Security.client(load_client_keys(_actor_host_keys(lrn.keys, tmp_path / "actor-host"), "actor"))
    assert request(lrn.control, Message(Kind.STATUS), timeout_s=10, security=actor).kind == Kind.REPLY
    for kind, meta in ((Kind.SUBMIT, {"config": CONFIG, "source": "x.yaml"}), (Kind.CANCEL, {"run_id": "abc"})):
        reply = request(lrn.control, Message(kind, meta=meta), timeout_s=10, security=actor)
        assert reply.kind == Kind.ERROR and f"role 'actor' may not send {kind.name}" in reply.meta["error"]
    st = lrn.status()
    assert st["protocol"]["denied"] == 2 and st["queued"] == [] and st["current"] is None

    # the admin key does everything, through the CLI
    cfg = tmp_path / "curve.yaml"
    cfg.write_text(CONFIG)
    out = dpnet("submit", str(cfg), "--learner", lrn.address, "--keys", lrn.keys)
    assert out.returncode == 0, out.stderr
    run_id = out.stdout.strip()
    cur = _wait_for("the run to start", lambda: lrn.status()["current"])
    assert cur["run_id"] == run_id
    out = dpnet("status", "--learner", lrn.address, "--keys", lrn.keys)
    assert out.returncode == 0 and f"running  {run_id}  curve" in out.stdout, out.stderr
    watch = dpnet("watch", lrn.address, "--keys", lrn.keys, "--plain", "--duration", "3", "--status-every", "1")
    assert watch.returncode == 0 and f"run curve ({run_id})" in watch.stdout, watch.stdout + watch.stderr

    # unrolls naming the run: from a plain and a stranger's PUSH they never arrive; the actor key's does
    ctx = zmq.Context()
    try:
        eps = derive_endpoints(lrn.address)
        other = load_client_keys(generate_keys(str(tmp_path / "other")).path, "actor")
        stranger = ClientKeys("actor", other.public, other.secret, load_client_keys(lrn.keys, "actor").server_public)
        pushes = {"intruder-plain": make_socket(ctx, zmq.PUSH, eps.trajectories, bind=False),
                  "intruder-stranger": make_socket(ctx, zmq.PUSH, eps.trajectories, bind=False,
                                                   security=Security.client(stranger)),
                  "friend": make_socket(ctx, zmq.PUSH, eps.trajectories, bind=False, security=actor)}
        for sender, sock in pushes.items():
            try:  # the intruders' messages queue on their side: their handshake never completes
                send(sock, _unroll(make_trajectory, run_id, sender), flags=zmq.NOBLOCK if sender != "friend" else 0)
            except zmq.Again:
                pass
        _wait_for("the actor key's unroll", lambda: lrn.status()["protocol"]["received"] >= 1, 20)
        time.sleep(1.0)  # the intruders keep retrying meanwhile
        out = dpnet("cancel", run_id, "--learner", lrn.address, "--keys", lrn.keys)
        assert out.returncode == 0 and "running" in out.stdout, out.stderr
        for sock in pushes.values():
            sock.close(0)
    finally:
        ctx.destroy(linger=0)
    _wait_for("the cancelled run to finish", lambda: any(f["run_id"] == run_id for f in lrn.status()["finished"]))
    acc = json.loads((Path(cur["run_dir"]) / "accounting.json").read_text())
    assert list(acc["senders"]) == ["friend#0"] and acc["senders"]["friend#0"]["received"] == 1, acc
    assert acc["unrolls_other_run"] == 0 and acc["malformed"] == 0
    st = lrn.status()
    assert st["protocol"]["unauthenticated"] >= 2 and st["protocol"]["refused_unrolls"] == 0
    assert lrn.proc.poll() is None, "the learner must keep serving"


def test_public_bind_needs_keys_or_insecure(tmp_path: Path) -> None:
    port = int(free_tcp_base().rsplit(":", 1)[1])
    public = f"tcp://0.0.0.0:{port}"
    out = dpnet("learner", "--bind", public, "--runs-root", str(tmp_path / "runs"))
    assert out.returncode != 0 and f"refusing to bind {public} without authentication" in out.stderr, out.stderr
    assert "--keys DIR" in out.stderr and "--insecure" in out.stderr
    log = tmp_path / "learner.log"
    proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", "learner", "--bind", public, "--insecure",
                             "--runs-root", str(tmp_path / "runs"), "--log-file", str(log)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    try:
        control = derive_endpoints(f"tcp://127.0.0.1:{port}").control

        def up() -> bool:
            assert proc.poll() is None, log.read_text() if log.exists() else "the learner exited"
            try:
                return request(control, Message(Kind.STATUS), timeout_s=1).kind == Kind.REPLY
            except Exception:  # noqa: BLE001 - not up yet
                return False

        _wait_for("the --insecure learner to answer", up)
        assert "WITHOUT authentication or encryption (--insecure)" in log.read_text()
    finally:
        proc.terminate()
        proc.wait(30)


def test_run_uses_throw_away_keys_in_the_run_dir(real_run_dir: Path, real_run_steps: int) -> None:
    """The session's real `dpnet run` (tests/conftest.py) trained to the end with CURVE on."""
    keys = real_run_dir / "keys"
    names = sorted(p.name for p in keys.iterdir())
    assert names == sorted(f"{n}{ext}" for n in ("learner", "actor", "admin") for ext in (".key", ".key_secret"))
    for name in names:
        if name.endswith(".key_secret"):
            assert stat.S_IMODE((keys / name).stat().st_mode) == 0o600, name
    assert "CURVE on" in (real_run_dir / "logs" / "learner.log").read_text()
    summary = json.loads((real_run_dir / "summary.json").read_text())
    assert summary["state"] == "finished" and summary["env_steps"] >= real_run_steps
    acc = json.loads((real_run_dir / "accounting.json").read_text())
    assert sum(s["received"] for s in acc["senders"].values()) > 0
