"""`dpnet run`: the local supervisor.

Starts the learner and N actor processes on loopback (CURVE-secured with the run's throw-away keys in
``RUN_DIR/keys`` unless ``--insecure``), all at once: while the learner imports and binds its sockets the
actors import torch and their environment families (``dpnet actor --preload``, :mod:`actors.preload`),
and each connects once the learner has written ``RUN_DIR/endpoints.json`` (``--await-file``). It
restarts an actor that dies (the learner gives the new process a new incarnation), and shuts everything
down cleanly on Ctrl-C / SIGTERM or when the learner finishes the budget. Children get
``PR_SET_PDEATHSIG`` so that even a killed supervisor leaves no orphans behind.
"""
from __future__ import annotations

import ctypes
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from typing import Iterable, Optional, Sequence

log = logging.getLogger(__name__)


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def _alive(pid: int) -> bool:
    """Whether a process with ``pid`` exists (and is not a zombie)."""
    try:
        with open(f"/proc/{pid}/stat", encoding="utf-8") as f:
            return f.read().rsplit(")", 1)[-1].split()[0] != "Z"
    except OSError:
        return False


def env_families(task_ids: Iterable[str]) -> list[str]:
    """The environment families (``actors.preload`` names) the actors of a run with these task ids import."""
    return sorted({"minihack" if i.startswith("MiniHack-") else "quadruped" for i in task_ids
                   if i.startswith(("MiniHack-", "dpnet/Go1-"))})


def child_env(threads: int, tmpdir: Optional[str] = None) -> dict[str, str]:
    """Environment for child processes: one BLAS/OpenMP thread each unless told otherwise, and a
    private TMPDIR (NLE makes a temporary directory per environment; a SIGKILLed process cannot
    remove its own, so the supervisor removes the whole private folder after the process is gone)."""
    env = dict(os.environ)
    if tmpdir:
        env["TMPDIR"] = tmpdir
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        env[var] = str(threads)
    env["PYTHONUNBUFFERED"] = "1"
    return env


@dataclass
class Child:
    """A supervised process."""

    name: str
    argv: list[str]
    log_path: Optional[str]
    threads: int = 1
    tmp_root: Optional[str] = None
    proc: Optional[subprocess.Popen] = None
    restarts: int = 0
    exits: list = field(default_factory=list)
    pids: list = field(default_factory=list)

    @property
    def tmpdir(self) -> Optional[str]:
        """The private temporary folder of the current process."""
        return os.path.join(self.tmp_root, f"{self.name}-{len(self.pids)}") if self.tmp_root else None

    def cleanup(self) -> None:
        """Remove the private temporary folder of the process that just ended."""
        if self.tmpdir and os.path.isdir(self.tmpdir):
            shutil.rmtree(self.tmpdir, ignore_errors=True)

    def start(self) -> None:
        out = open(self.log_path, "ab") if self.log_path else None
        try:
            self.pids.append(0)  # reserve the number of this start for its tmpdir
            tmp = self.tmpdir
            if tmp:
                os.makedirs(tmp, exist_ok=True)
            self.proc = subprocess.Popen(self.argv, stdout=out or None, stderr=subprocess.STDOUT if out else None,
                                         stdin=subprocess.DEVNULL, env=child_env(self.threads, tmp),
                                         preexec_fn=_die_with_parent)
            self.pids[-1] = self.proc.pid
        finally:
            if out:
                out.close()

    def poll(self) -> Optional[int]:
        return None if self.proc is None else self.proc.poll()


def ensure_run_keys(run_dir: str) -> str:
    """The run's throw-away CURVE keys, ``RUN_DIR/keys`` (generated on first use, reused on --resume).

    Raises:
        protocol.auth.AuthError: if the directory holds only some of the files, or cannot be written.
    """
    from protocol.auth import generate_keys, load_client_keys, load_server_keys

    path = os.path.join(run_dir, "keys")
    if not os.path.isfile(os.path.join(path, "learner.key_secret")):
        generate_keys(path)
    load_server_keys(path)  # fail here, naming the file, rather than in a child process
    load_client_keys(path, "actor")
    return path


class Supervisor:
    """Starts, watches and stops the learner and actors of one local run."""

    def __init__(self, address: str, config_path: str, run_dir: str, num_actors: int, restart_limit: int,
                 device: str = "auto", learner_threads: int = 1, actor_threads: int = 1,
                 envs: Optional[int] = None, resume: bool = False, keys: Optional[str] = None,
                 preload: Sequence[str] = ()) -> None:
        # preload: the environment families the actors import while the learner starts (actors.preload)
        self.address, self.run_dir = address, run_dir
        self.restart_limit = restart_limit
        py = [sys.executable, "-m", "deploy.cli"]
        logs = os.path.join(run_dir, "logs")
        os.makedirs(logs, exist_ok=True)
        largv = py + ["learner", "--bind", address, "--config", config_path, "--run-dir", run_dir,
                      "--exit-when-done", "--device", device, "--threads", str(learner_threads),
                      "--log-file", os.path.join(logs, "learner.log")]
        if resume:
            largv.append("--resume")
        largv += ["--keys", keys] if keys else ["--insecure"]  # keys: CURVE on every connection
        self.learner = Child("learner", largv, None, learner_threads)
        self.actors = []
        for i in range(num_actors):
            argv = py + ["actor", "--connect", address, "--name", f"actor-{i}", "--threads", str(actor_threads),
                         "--preload", ",".join(preload), "--await-file", os.path.join(run_dir, "endpoints.json")]
            if envs:
                argv += ["--envs", str(envs)]
            if keys:
                argv += ["--keys", keys]
            self.actors.append(Child(f"actor-{i}", argv, os.path.join(logs, f"actor-{i}.log"), actor_threads,
                                     tmp_root=os.path.join(run_dir, "tmp")))
        self._stopping = False

    def _signal(self, signum: int, _frame: object) -> None:
        if not self._stopping:
            log.info("received %s: stopping the run (checkpoint, then exit)", signal.Signals(signum).name)
        self._stopping = True

    def _record(self) -> None:
        data = {"learner": {"pids": self.learner.pids},
                "actors": {c.name: {"restarts": c.restarts, "exits": c.exits, "pids": c.pids} for c in self.actors}}
        tmp = os.path.join(self.run_dir, "supervisor.json.tmp")
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(data, f, indent=1)
        os.replace(tmp, os.path.join(self.run_dir, "supervisor.json"))

    def clean_stale_tmp(self) -> list[str]:
        """Remove the private temporary folders that earlier supervisors of this run left behind.

        A supervisor that was itself killed (SIGKILL) cannot remove its actors' folders
        (``RUN_DIR/tmp/<actor>-<start>``). A folder is stale when ``supervisor.json`` does not record a
        live process for that start of that actor; returns the folders removed.
        """
        tmp = os.path.join(self.run_dir, "tmp")
        if not os.path.isdir(tmp):
            return []
        try:
            with open(os.path.join(self.run_dir, "supervisor.json"), encoding="utf-8") as f:
                recorded = {name: list(a.get("pids", [])) for name, a in json.load(f).get("actors", {}).items()}
        except (OSError, ValueError, AttributeError):
            recorded = {}
        removed = []
        for entry in sorted(os.listdir(tmp)):
            name, _, start = entry.rpartition("-")
            pids = recorded.get(name, [])
            pid = pids[int(start) - 1] if start.isdigit() and 0 < int(start) <= len(pids) else 0
            if not (pid and _alive(int(pid))):
                shutil.rmtree(os.path.join(tmp, entry), ignore_errors=True)
                removed.append(entry)
        if removed:
            log.info("removed %d stale temporary folder(s) of this run: %s", len(removed), ", ".join(removed))
        return removed

    def run(self) -> int:
        """Supervise until the learner exits; returns the learner's exit code."""
        old = {s: signal.signal(s, self._signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            self.clean_stale_tmp()
            marker = os.path.join(self.run_dir, "endpoints.json")
            if os.path.exists(marker):
                os.remove(marker)  # a resumed run's directory still has the previous learner's
            self.learner.start()
            for c in self.actors:  # at once: each prepares, then waits for endpoints.json to connect
                c.start()
            self._record()
            forwarded = False
            while True:
                code = self.learner.poll()
                if code is not None:
                    break
                if self._stopping and not forwarded:
                    self.learner.proc.send_signal(signal.SIGINT)
                    forwarded = True
                for c in self.actors:
                    rc = c.poll()
                    if rc is None or self._stopping:
                        continue
                    if rc == 0:
                        continue  # a clean exit (the learner said SHUTDOWN)
                    c.exits.append(rc)
                    c.cleanup()
                    if c.restarts >= self.restart_limit:
                        continue
                    c.restarts += 1
                    log.warning("%s died (exit %s); restarting it (restart %d)", c.name, rc, c.restarts)
                    c.start()
                    self._record()
                time.sleep(0.2)
            # actors still waiting for an endpoints file the learner never wrote will not exit by themselves
            self._stop_actors(10.0 if os.path.exists(marker) else 0.0)
            self._record()
            return int(code)
        finally:
            self._stop_all()
            for s, h in old.items():
                signal.signal(s, h)

    def _stop_actors(self, timeout_s: float = 10.0) -> None:
        deadline = time.monotonic() + timeout_s
        for c in self.actors:
            while c.poll() is None and time.monotonic() < deadline:
                time.sleep(0.1)
        self._stop_all()

    def _stop_all(self) -> None:
        procs = [c.proc for c in [self.learner, *self.actors] if c.proc is not None and c.proc.poll() is None]
        for p in procs:
            p.terminate()
        deadline = time.monotonic() + 10
        for p in procs:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for c in self.actors:
            c.cleanup()
        tmp = os.path.join(self.run_dir, "tmp")
        if os.path.isdir(tmp) and not os.listdir(tmp):
            os.rmdir(tmp)
