"""The two kinds of process that `dpnet run --backend ray` places on a Ray cluster.

Each is a plain class that :mod:`deploy.ray_backend` turns into a Ray actor; each runs the existing
``dpnet learner`` / ``dpnet actor`` command as a child process it supervises, so the data plane stays
dpnet's own ZeroMQ sockets and Ray only places, restarts and tears down processes.

* :class:`LearnerHost` (one CPU, or one GPU where the cluster has one) makes the run directory and its
  throw-away CURVE keys on its own node, binds the learner to that node's IP on a free port, and keeps
  the learner's stderr lines for the driver to print (the progress line).
* :class:`ActorHost` (one CPU each) writes the actor key pair it was given into a private directory
  (mode 0700, secrets 0600) and runs one actor under a stable name (``actor-3``). When that child dies
  with a non-zero code the host exits at once (``os._exit(1)``), so Ray restarts it (``max_restarts``)
  as a new process: the learner sees a new HELLO under the same name, i.e. a new incarnation.

Children get ``PR_SET_PDEATHSIG`` (SIGTERM: the learner checkpoints, an actor says GOODBYE), so a Ray
worker killed outright leaves no dpnet process behind.
"""
from __future__ import annotations

import glob
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from typing import Optional

ACTOR_KEY_FILES = ("learner.key", "actor.key", "actor.key_secret")  # what an actor host needs (never learner.key_secret)
MAX_LINES = 5000  # learner lines kept for the driver


def _package_env(threads: int, tmpdir: Optional[str] = None) -> dict[str, str]:
    """The supervisor's child environment, with this checkout on PYTHONPATH (``-m deploy.cli`` then
    works on a node where dpnet is importable by the worker but not installed as a package)."""
    from deploy.supervisor import child_env

    env = child_env(threads, tmpdir)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH", "")) if p)
    return env


def _child_setup() -> None:  # runs in the child between fork and exec
    from deploy.supervisor import _die_with_parent

    # a Ray worker blocks (and may ignore) signals; a child inherits both, and must take SIGINT/SIGTERM
    signal.pthread_sigmask(signal.SIG_SETMASK, [])
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_DFL)
    _die_with_parent()


def _popen(argv: list[str], env: dict[str, str], **kw) -> subprocess.Popen:
    return subprocess.Popen(argv, stdin=subprocess.DEVNULL, env=env, preexec_fn=_child_setup, **kw)


def _stop_child(proc: Optional[subprocess.Popen], sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> Optional[int]:
    """Signal ``proc``, wait up to ``timeout_s``, then kill it; returns its exit code."""
    if proc is None:
        return None
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def _where() -> dict:
    import ray

    return {"node_id": ray.get_runtime_context().get_node_id(), "ip": ray.util.get_node_ip_address(),
            "pid": os.getpid()}


class LearnerHost:
    """The learner process of one run, on the node Ray placed this host on."""

    def __init__(self) -> None:
        self.proc: Optional[subprocess.Popen] = None
        self.run_dir = ""
        self.lines: deque = deque(maxlen=MAX_LINES)
        self.count = 0  # lines read so far (the cursor of the newest)
        self._lock = threading.Lock()

    def where(self) -> dict:
        """Node id, node IP and pid of this host."""
        return _where()

    def start(self, config_text: Optional[str], run_dir: Optional[str], runs_root: str, name: str, run_id: str,
              device: str, threads: int, resume: bool, secure: bool, wait_s: float = 120.0) -> dict:
        """Make (or, with ``resume``, reuse) the run directory here, start the learner, wait until it has
        bound; returns ``run_dir``, ``address``, the actor key files (``keys``: name -> bytes, empty when
        not ``secure``) and where this host is."""
        from deploy.supervisor import ensure_run_keys
        from learner.service import make_run_dir
        from protocol.endpoints import free_tcp_base

        if resume:
            if not os.path.isfile(os.path.join(run_dir, "config.yaml")):
                raise ValueError(f"--resume {run_dir}: no config.yaml on the learner's node")
        else:
            run_dir = run_dir or make_run_dir(runs_root, name, run_id)
            os.makedirs(run_dir, exist_ok=True)
            with open(os.path.join(run_dir, "config.yaml"), "w", encoding="utf-8") as f:
                f.write(config_text)
        self.run_dir = run_dir
        logs = os.path.join(run_dir, "logs")
        os.makedirs(logs, exist_ok=True)
        keys = ensure_run_keys(run_dir) if secure else None
        here = _where()
        address = free_tcp_base(here["ip"])
        marker = os.path.join(run_dir, "endpoints.json")
        if os.path.exists(marker):
            os.remove(marker)  # a resumed run's directory still has the previous learner's
        argv = [sys.executable, "-m", "deploy.cli", "learner", "--bind", address, "--config",
                os.path.join(run_dir, "config.yaml"), "--run-dir", run_dir, "--exit-when-done", "--device", device,
                "--threads", str(threads), "--log-file", os.path.join(logs, "learner.log")]
        argv += ["--resume"] if resume else []
        argv += ["--keys", keys] if keys else ["--insecure"]
        self.proc = _popen(argv, _package_env(threads), stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        threading.Thread(target=self._read, daemon=True).start()
        deadline = time.monotonic() + wait_s
        while not os.path.exists(marker) and self.proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        key_files = {}
        if keys:
            for n in ACTOR_KEY_FILES:
                with open(os.path.join(keys, n), "rb") as f:
                    key_files[n] = f.read()
        return {"run_dir": run_dir, "address": address, "keys": key_files, "bound": os.path.exists(marker),
                "child_pid": self.proc.pid, **here}

    def _read(self) -> None:
        for raw in self.proc.stdout:
            with self._lock:
                self.lines.append(raw.decode("utf-8", "replace").rstrip("\n"))
                self.count += 1

    def lines_since(self, cursor: int) -> tuple[int, list[str]]:
        """The learner's output lines after ``cursor`` (those still kept) and the new cursor."""
        with self._lock:
            new = min(self.count - cursor, len(self.lines))
            return self.count, list(self.lines)[len(self.lines) - new:] if new > 0 else []

    def poll(self) -> Optional[int]:
        """The learner's exit code, or None while it runs."""
        return None if self.proc is None else self.proc.poll()

    def interrupt(self) -> None:
        """SIGINT to the learner: it checkpoints, tells the actors SHUTDOWN and exits."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)

    def stop(self, timeout_s: float = 30.0) -> Optional[int]:
        """Stop the learner (SIGTERM, then SIGKILL after ``timeout_s``); returns its exit code."""
        return _stop_child(self.proc, signal.SIGTERM, timeout_s)

    def write_json(self, rel: str, data: dict) -> None:
        """Write ``RUN_DIR/rel`` atomically (the driver's record of the Ray actors)."""
        path = os.path.join(self.run_dir, rel)
        with open(path + ".tmp", "w", encoding="utf-8") as f:
            json.dump(data, f, indent=1)
        os.replace(path + ".tmp", path)

    def read_file(self, rel: str) -> Optional[bytes]:
        """``RUN_DIR/rel`` (e.g. ``summary.json``), or None if it is not there."""
        try:
            with open(os.path.join(self.run_dir, rel), "rb") as f:
                return f.read()
        except OSError:
            return None


def _remove_stale(root: str) -> None:
    """Remove the private directories (``root/dpnet-<run>-<actor>-*``) of earlier actor hosts on this
    node whose process is gone: a host killed outright cannot remove its own, and it holds a secret key."""
    from deploy.supervisor import _alive

    for d in glob.glob(os.path.join(root, "dpnet-*-actor-*")):
        if not os.path.isfile(os.path.join(d, "host.pid")):
            continue
        try:
            with open(os.path.join(d, "host.pid"), encoding="utf-8") as f:
                pid = int(f.read().strip() or 0)
        except (OSError, ValueError):
            pid = 0
        if not (pid and _alive(pid)):
            shutil.rmtree(d, ignore_errors=True)


class ActorHost:
    """One actor process (stable ``name``) for the learner at ``address``; see the module docstring."""

    def __init__(self, run_id: str, name: str, address: str, key_files: dict, envs: Optional[int] = None,
                 threads: int = 1) -> None:
        _remove_stale(tempfile.gettempdir())
        self.dir = tempfile.mkdtemp(prefix=f"dpnet-{run_id}-{name}-")  # mode 0700
        with open(os.path.join(self.dir, "host.pid.tmp"), "w", encoding="utf-8") as f:
            f.write(str(os.getpid()))
        os.replace(os.path.join(self.dir, "host.pid.tmp"), os.path.join(self.dir, "host.pid"))
        argv = [sys.executable, "-m", "deploy.cli", "actor", "--connect", address, "--name", name,
                "--threads", str(threads)]
        if envs:
            argv += ["--envs", str(envs)]
        if key_files:
            keys = os.path.join(self.dir, "keys")
            os.makedirs(keys, mode=0o700)
            for n, data in key_files.items():
                fd = os.open(os.path.join(keys, os.path.basename(n)), os.O_WRONLY | os.O_CREAT | os.O_EXCL,
                             0o600 if n.endswith("_secret") else 0o644)
                with os.fdopen(fd, "wb") as f:
                    f.write(data)
            argv += ["--keys", keys]
        tmp = os.path.join(self.dir, "tmp")  # NLE's per-env temporary directories
        os.makedirs(tmp)
        self.name, self.started = name, time.time()
        self.stopping = False
        self.proc = _popen(argv, _package_env(threads, tmp))  # output: this Ray worker's log (`ray logs`)
        threading.Thread(target=self._watch, daemon=True).start()

    def _watch(self) -> None:
        rc = self.proc.wait()
        if rc != 0 and not self.stopping:
            # the actor died: die too, so that Ray starts a new host (and so a new incarnation)
            sys.stderr.write(f"dpnet actor {self.name} exited with {rc}; exiting so that Ray restarts it\n")
            sys.stderr.flush()
            shutil.rmtree(self.dir, ignore_errors=True)
            os._exit(1)

    def info(self) -> dict:
        """Name, node, host pid, the actor's pid and exit code (None while it runs)."""
        import ray

        return {"name": self.name, "child_pid": self.proc.pid, "rc": self.proc.poll(), "started": self.started,
                "reconstructed": ray.get_runtime_context().was_current_actor_reconstructed, **_where()}

    def stop(self, timeout_s: float = 10.0) -> Optional[int]:
        """Stop the actor (SIGTERM: GOODBYE, environments closed) and remove the private directory."""
        self.stopping = True
        rc = _stop_child(self.proc, signal.SIGTERM, timeout_s)
        shutil.rmtree(self.dir, ignore_errors=True)
        return rc
