"""The fan-in half of ``benchmarks/fanin.py``: one real learner process and K synthetic actors.

:func:`start_learner` starts ``dpnet learner --bind ... --config ... --run-dir ...`` as a user would (CURVE
with ``--keys``) and waits until its run has started; :class:`LearnerProcess` asks it for STATUS (the
learner's own unroll accounting), reads its threads' CPU time from ``/proc`` and stops it (its
``accounting.json`` is read back then).

:class:`SyntheticActors` are K PUSH sockets (high-water mark 4, as an actor's) in one sender thread that
send a canned pixel84 unroll (:func:`canned_unroll`, a :class:`~protocol.trajectory.Trajectory` encoded
once with the real codec) as fast as the learner takes them: every send re-encodes only the header
(each actor's own name, incarnation and next sequence number) and resends the same array frames
(``zmq.Frame`` objects, zero-copy), so the generator costs little CPU beside the learner's.
"""
from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Optional

import numpy as np
import yaml
import zmq

from benchmarks.common import ROOT, learner_status, read_json, start_group, stop_group
from protocol.codec import encode
from protocol.endpoints import Endpoints, free_tcp_base
from protocol.sockets import make_socket
from protocol.trajectory import Trajectory, TrajectorySpec

PAPER_CONFIG = os.path.join(ROOT, "curricula", "minihack-10-paper.yaml")
#: The learner model of ``--quick`` and the test: a small CNN on the same pixel84 input (the ingestion path
#: does not depend on the model; only the spec -- unroll length, observation, actions -- does).
SMALL_MODEL = {"arch": "cnn", "channels": [8, 8], "stride": 2, "hidden": [32]}
ACTOR_HWM = 4  # actors/actor.py's PUSH high-water mark


def learner_config(small_model: bool = False, tasks: Optional[int] = None) -> dict[str, Any]:
    """The paper's MiniHack run (``curricula/minihack-10-paper.yaml``: pixel84, 20-step unrolls of one
    environment, 11 actions) with periodic checkpoints off (they would write 232 MB while measuring);
    ``small_model``: :data:`SMALL_MODEL` instead of the 58M DPNet-CNN; ``tasks``: keep only the first N."""
    with open(PAPER_CONFIG, encoding="utf-8") as f:
        cfg = yaml.safe_load(f)
    cfg["learner"].update(checkpoint_every_s=1e7, log_every_s=5.0, threads=1)
    if small_model:
        cfg["model"] = dict(SMALL_MODEL)
    if tasks is not None:
        cfg["tasks"] = cfg["tasks"][:tasks]
    return cfg


def run_spec(cfg: dict[str, Any]) -> tuple[TrajectorySpec, dict[str, np.ndarray]]:
    """The run's trajectory spec and each task label's legal-action mask, as the learner derives them."""
    from actors.envs.tasks import describe_task_set
    from curricula.loader import parse_config
    from learner.run.state import task_specs

    rc = parse_config(yaml.safe_dump(cfg, sort_keys=False), "fanin")
    info = describe_task_set(task_specs(rc), rc.env.observation)
    spec = TrajectorySpec(rc.actors.unroll_length, tuple(info.obs_space.shape), np.dtype(info.obs_space.dtype),
                          "categorical", int(info.action_space.n), core_shapes={})
    return spec, dict(info.masks)


def canned_unroll(spec: TrajectorySpec, mask: np.ndarray, run_id: str, task: str, envs: int = 1,
                  seed: int = 0) -> Trajectory:
    """A valid unroll of ``spec`` for ``task`` of run ``run_id``: random pixels, legal actions, no episode end."""
    rng = np.random.default_rng(seed)
    T, E = spec.unroll_length, envs
    legal = np.flatnonzero(mask)
    obs = rng.integers(0, 256, size=(T + 1, E, *spec.obs_shape), dtype=np.uint8).astype(spec.obs_dtype)
    return Trajectory(run_id=run_id, task=task, sender="fanin", incarnation=1, seq=0, policy_version=0, obs=obs,
                      actions=rng.choice(legal, size=(T, E)).astype(np.int64),
                      behaviour_logp=np.full((T, E), -np.log(len(legal)), np.float32),
                      rewards=np.zeros((T, E), np.float32), terminated=np.zeros((T, E), bool),
                      truncated=np.zeros((T, E), bool), trunc_obs=np.zeros((0, *spec.obs_shape), spec.obs_dtype),
                      trunc_index=np.zeros((0, 2), np.int32), mask=np.asarray(mask, bool))


def thread_cpu(pid: int) -> dict[str, float]:
    """CPU seconds of process ``pid``'s threads so far: ``zmq_io`` (libzmq's I/O threads, ``ZMQbg/IO/*``),
    ``other`` (Python threads, torch, the ZAP handler) and ``total``; from each thread's ``schedstat``
    (nanoseconds), else its ``stat`` (clock ticks)."""
    tick = os.sysconf("SC_CLK_TCK")
    out = {"zmq_io": 0.0, "other": 0.0}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return {**out, "total": 0.0}
    for tid in tids:
        base = f"/proc/{pid}/task/{tid}"
        try:
            with open(f"{base}/stat", encoding="utf-8") as f:
                text = f.read()
            comm, rest = text[text.index("(") + 1:text.rindex(")")], text.rsplit(")", 1)[1].split()
            try:
                with open(f"{base}/schedstat", encoding="utf-8") as f:
                    secs = int(f.read().split()[0]) / 1e9
            except (OSError, ValueError, IndexError):
                secs = (int(rest[11]) + int(rest[12])) / tick  # fields 14 and 15: utime, stime
        except (OSError, ValueError):
            continue  # the thread ended meanwhile
        out["zmq_io" if comm.startswith("ZMQbg/IO") else "other"] += secs
    out["total"] = out["zmq_io"] + out["other"]
    return out


@dataclass
class LearnerProcess:
    """A ``dpnet learner`` process started by :func:`start_learner`."""

    proc: subprocess.Popen
    endpoints: Endpoints
    run_dir: str
    keys: Optional[str]
    admin: Any = None  # Security.client(admin keys) with CURVE
    actor: Any = None  # Security.client(actor keys) with CURVE

    def status(self, timeout_s: float = 10.0) -> dict[str, Any]:
        """The learner's STATUS reply (raises RuntimeError when it does not answer)."""
        meta, _secs, err = learner_status(self.endpoints.control, timeout_s, security=self.admin)
        if meta is None:
            raise RuntimeError(f"learner STATUS failed: {err}")
        return meta

    def protocol(self) -> dict[str, int]:
        """The learner's unroll accounting totals (``received``, ``dropped_task``, ``batched``, ...)."""
        return self.status()["protocol"]

    def cpu(self) -> dict[str, float]:
        """CPU seconds of the learner's threads so far (see :func:`thread_cpu`)."""
        return thread_cpu(self.proc.pid)

    def stop(self, grace_s: float = 120.0) -> Optional[dict[str, Any]]:
        """SIGTERM (the learner closes its run and writes ``accounting.json``), wait; return that accounting."""
        stop_group(self.proc, grace_s)
        return read_json(os.path.join(self.run_dir, "accounting.json"))


def start_learner(cfg: dict[str, Any], work_dir: str, keys: Optional[str] = None, timeout_s: float = 300.0,
                  threads: int = 1, on_wait: Optional[Callable[[], None]] = None) -> LearnerProcess:
    """Start ``dpnet learner`` on a free loopback address with run config ``cfg`` (CURVE with ``keys``,
    a directory from ``dpnet keys generate``) and wait until its run has started (calling ``on_wait()``
    every half second meanwhile)."""
    from protocol.auth import Security, load_client_keys
    from protocol.endpoints import derive_endpoints

    os.makedirs(work_dir, exist_ok=True)
    cfg_path, run_dir = os.path.join(work_dir, "config.yaml"), os.path.join(work_dir, "run")
    with open(cfg_path, "w", encoding="utf-8") as f:
        yaml.safe_dump(cfg, f, sort_keys=False)
    address = free_tcp_base()
    argv = [sys.executable, "-m", "deploy.cli", "learner", "--bind", address, "--config", cfg_path, "--run-dir",
            run_dir, "--device", "cpu", "--threads", str(threads), "--log-file", os.path.join(work_dir, "learner.log")]
    if keys:
        argv += ["--keys", keys]
    lrn = LearnerProcess(start_group(argv, os.path.join(work_dir, "learner.out")), derive_endpoints(address),
                         run_dir, keys)
    if keys:
        lrn.admin = Security.client(load_client_keys(keys, "admin"))
        lrn.actor = Security.client(load_client_keys(keys, "actor"))
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline:
            if lrn.proc.poll() is not None:
                raise RuntimeError(f"the learner exited with {lrn.proc.returncode}; see {work_dir}/learner.out")
            meta, _s, _err = learner_status(lrn.endpoints.control, 2.0, security=lrn.admin)
            if meta and meta.get("current"):
                return lrn
            if on_wait is not None:
                on_wait()
            time.sleep(0.5)
        raise RuntimeError(f"the learner's run did not start within {timeout_s:.0f} s; see {work_dir}")
    except BaseException:
        lrn.stop(10.0)
        raise


@dataclass
class SyntheticActors:
    """K actors named ``{name}-{i}`` (incarnation 1) sending ``unroll`` to ``endpoint`` from one thread.

    ``per_actor``: stop after that many unrolls each (None: until :meth:`stop`). ``security``: CURVE
    client keys (the actor role). :attr:`sent` counts per actor; :attr:`unroll_bytes` is the payload of one
    unroll on the wire (header and array frames, as :func:`protocol.codec.encode` makes them).
    """

    endpoint: str
    unroll: Trajectory
    k: int
    name: str = "fanin"
    security: Any = None
    per_actor: Optional[int] = None
    sent: list[int] = field(default_factory=list)
    error: Optional[BaseException] = None

    def __post_init__(self) -> None:
        frames = encode(self.unroll.to_message())
        self.unroll_bytes = sum(memoryview(f).nbytes for f in frames)
        self._frames = [zmq.Frame(f) for f in frames[1:]]  # the array frames, sent again and again (zero-copy)
        self._msgs = [replace(self.unroll, sender=f"{self.name}-{i}", actor_id=i).to_message() for i in range(self.k)]
        self.sent = [0] * self.k
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"{self.name}-sender", daemon=True)
        self.native_id: Optional[int] = None

    @property
    def total(self) -> int:
        """Unrolls sent so far, all actors."""
        return sum(self.sent)

    def start(self) -> "SyntheticActors":
        """Connect the K sockets and start sending."""
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 30.0) -> None:
        """Stop sending (the sockets close with a linger: what they queued is still delivered); re-raise
        the sender thread's error."""
        self._stop.set()
        self.join(timeout_s)

    def join(self, timeout_s: float = 60.0) -> None:
        """Wait for a ``per_actor`` run to finish; re-raise the sender thread's error."""
        self._thread.join(timeout_s)
        if self.error is not None:
            raise self.error

    def _run(self) -> None:
        self.native_id = threading.get_native_id()
        ctx = zmq.Context()
        socks = [make_socket(ctx, zmq.PUSH, self.endpoint, bind=False, hwm=ACTOR_HWM, linger_ms=5000,
                             security=self.security) for _ in range(self.k)]
        index = {s: i for i, s in enumerate(socks)}
        poller = zmq.Poller()
        for s in socks:
            poller.register(s, zmq.POLLOUT)
        live = self.k
        try:
            while live and not self._stop.is_set():
                for sock, _ev in poller.poll(100):
                    i = index[sock]
                    msg = self._msgs[i]
                    msg.seq = self.sent[i]
                    try:
                        sock.send_multipart([encode(msg)[0], *self._frames], flags=zmq.NOBLOCK, copy=False)
                    except zmq.Again:
                        continue
                    self.sent[i] += 1
                    if self.per_actor is not None and self.sent[i] >= self.per_actor:
                        poller.unregister(sock)
                        live -= 1
        except Exception as exc:  # re-raised by join()
            self.error = exc
        finally:
            for s in socks:
                s.close()  # with the linger: queued unrolls still go out
            ctx.term()


def drain(lrn: LearnerProcess, expected: int, timeout_s: float = 60.0,
          on_wait: Optional[Callable[[int], None]] = None) -> dict[str, int]:
    """Wait until the learner has received ``expected`` unrolls of its run (or ``timeout_s``); its totals.
    ``on_wait(received)`` is called while waiting."""
    deadline = time.monotonic() + timeout_s
    while True:
        tot = lrn.protocol()
        if tot["received"] >= expected or time.monotonic() > deadline:
            return tot
        if on_wait is not None:
            on_wait(tot["received"])
        time.sleep(0.2)
