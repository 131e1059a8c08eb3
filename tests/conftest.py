"""Suite-wide settings and shared fixtures.

One torch thread per test process (tiny ops are far slower with 2 threads on a shared 2-core machine);
real processes started by tests set their own threads. ``real_run_dir``: one short real `dpnet run`
per session, reused by the metrics, watch, report and analyze tests."""
from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterator, Optional

import pytest
import torch
import yaml


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread():
    saved = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(saved)


def tiny_run_config(name: str, seed: int, steps_per_task: int, *, actors: int = 1, env: Optional[dict] = None,
                    learner: Optional[dict] = None, model: Optional[dict] = None) -> str:
    """YAML of a tiny one-task run: MiniHack Room-Random-5x5, glyph-crop, ``actors`` actors of 4 envs and
    10-step unrolls, batches of 4, a log line a second and a small cnn; ``env`` / ``learner`` / ``model``
    update those sections."""
    config = {
        "name": name, "seed": seed, "tasks": [{"id": "MiniHack-Room-Random-5x5-v0", "type": "room"}],
        "env": {"observation": "glyph-crop", **(env or {})},
        "actors": {"count": actors, "envs_per_actor": 4, "unroll_length": 10},
        "learner": {"batch_size": 4, "log_every_s": 1, **(learner or {})},
        "model": {"arch": "cnn", "channels": [8, 8], "hidden": [32], **(model or {})},
        "curriculum": {"steps_per_task": steps_per_task},
    }
    return yaml.safe_dump(config, sort_keys=False)


@pytest.fixture
def tiny_config() -> Callable[..., str]:
    """The tiny run config writer (see :func:`tiny_run_config`)."""
    return tiny_run_config


def run_to_end(config: str, run_dir: Path, timeout_s: float = 150) -> Path:
    """``dpnet run`` of ``config`` (written beside ``run_dir``) into ``run_dir``, in the foreground: it must exit 0
    and leave a summary.json."""
    cfg = run_dir.parent / f"{run_dir.name}.yaml"
    cfg.write_text(config)
    proc = subprocess.run([sys.executable, "-m", "deploy.cli", "run", str(cfg), "--run-dir", str(run_dir)],
                          check=False, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=timeout_s)
    assert proc.returncode == 0, proc.stdout[-4000:]
    assert (run_dir / "summary.json").exists(), proc.stdout[-3000:]
    return run_dir


@pytest.fixture
def dpnet_run_to_end() -> Callable[..., Path]:
    """The foreground run (see :func:`run_to_end`)."""
    return run_to_end


#: The budget of the shared real run (``real_run_dir``): 3-6 s of training on these hosts, so the actors'
#: heartbeats (once a second) land several times inside it and the CPU ledger has an actor side to measure.
REAL_RUN_STEPS = 30_000


def make_real_run(base: Path) -> Path:
    """Run the tiny config once under ``base/real-run`` (reused if it already finished there)."""
    run_dir = base / "real-run"
    if (run_dir / "summary.json").exists():
        return run_dir
    # metrics every 0.25 s: a window of several records between the heartbeats
    return run_to_end(tiny_run_config("tiny", 1, REAL_RUN_STEPS, learner={"log_every_s": 0.25}), run_dir)


@pytest.fixture(scope="session")
def real_run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The directory of one short real run, shared by every test module of the session."""
    return make_real_run(tmp_path_factory.getbasetemp())


@pytest.fixture(scope="session")
def real_run_steps() -> int:
    """The step budget of ``real_run_dir``'s run."""
    return REAL_RUN_STEPS


@pytest.fixture
def nle_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Point tempfile (where NLE makes its per-env ``nle*`` dirs) at a private directory and return it,
    so a test can check that closing its envs left none behind (``not any(nle_tmp.glob("nle*"))``)."""
    import tempfile

    root = tmp_path / "tmp"
    root.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(root))
    return root


def build_trajectory(spec, E: int = 2, *, run_id: str = "run", task: str = "t", sender: str = "s",
                     incarnation: int = 0, seq: int = 0, version: int = 0, seed: int = 0, trunc_at=(),
                     terminated_at=(), legal=None, episodes=(), core_state=None):
    """A well-formed :class:`~protocol.trajectory.Trajectory` of ``E`` columns fitting ``spec``.

    Observations count up from ``seed`` (so columns of different unrolls are told apart), actions are
    drawn from ``legal`` (categorical: default all actions; the mask marks exactly those), rewards are
    column index + ``seed``; ``trunc_at`` / ``terminated_at`` list ``(t, e)`` steps that end an episode.
    """
    import numpy as np

    from protocol.trajectory import Trajectory

    T, shape = spec.unroll_length, tuple(spec.obs_shape)
    rng = np.random.default_rng(seed)
    size = (T + 1) * E * int(np.prod(shape, dtype=np.int64))
    obs = ((seed + np.arange(size)) % 100).reshape(T + 1, E, *shape).astype(spec.obs_dtype)
    trunc, term = np.zeros((T, E), bool), np.zeros((T, E), bool)
    for t, e in trunc_at:
        trunc[t, e] = True
    for t, e in terminated_at:
        term[t, e] = True
    mask = None
    if spec.head == "categorical":
        legal = list(range(spec.num_actions)) if legal is None else list(legal)
        mask = np.zeros(spec.num_actions, bool)
        mask[legal] = True
        actions = rng.choice(legal, size=(T, E)).astype(np.int64)
        logp = np.full((T, E), -np.log(len(legal)), np.float32)
    else:
        actions = rng.standard_normal((T, E, spec.num_actions)).astype(np.float32)
        logp = rng.standard_normal((T, E)).astype(np.float32)
    return Trajectory(
        run_id=run_id, task=task, sender=sender, incarnation=incarnation, seq=seq, policy_version=version,
        obs=obs, actions=actions, behaviour_logp=logp,
        rewards=np.tile(np.arange(E, dtype=np.float32) + seed, (T, 1)), terminated=term, truncated=trunc,
        trunc_obs=np.full((len(trunc_at), *shape), seed % 100, spec.obs_dtype),
        trunc_index=np.asarray(list(trunc_at), np.int32).reshape(-1, 2), mask=mask, episodes=tuple(episodes),
        core_state=core_state)


@pytest.fixture
def make_trajectory():
    """The one builder of test unrolls: ``make_trajectory(spec, E, run_id=..., task=..., ...)`` (see
    :func:`build_trajectory`)."""
    return build_trajectory


@pytest.fixture
def ctx() -> Iterator[Any]:
    """A zmq context for the test's sockets, destroyed (linger 0) afterwards."""
    import zmq

    context = zmq.Context()
    yield context
    context.destroy(linger=0)


def _wait_for(what: str, cond: Callable[[], Any], timeout_s: float = 60.0, poll_s: float = 0.02) -> Any:
    """Poll ``cond`` every ``poll_s`` until it is truthy and return that value; fail after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not (value := cond()):
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(poll_s)
    return value


@pytest.fixture
def wait_for() -> Callable[..., Any]:
    """``wait_for(what, cond, timeout_s=60, poll_s=0.02)`` (see :func:`_wait_for`)."""
    return _wait_for


class ServedLearner:
    """A real LearnerService on loopback serving in a thread of the test process (``service_kwargs`` go to
    LearnerService), a zmq context for the test's sockets, ``push`` a PUSH socket to its trajectory port
    (with ``push_hwm``), and ``run_id`` of ``config`` when one was submitted before it started serving;
    ``stop()`` checks that ``serve()`` returned ``expected_exit``."""

    def __init__(self, root: Path, *, push_hwm: Optional[int] = None, config: Any = None,
                 status_timeout_s: float = 10.0, expected_exit: int = 0, **service_kwargs: Any) -> None:
        import zmq

        from learner.service import LearnerService
        from protocol.endpoints import free_tcp_base
        from protocol.sockets import make_socket

        self.address = free_tcp_base()
        self.svc = LearnerService(self.address, run_root=str(root), device="cpu", **service_kwargs)
        self.cfg = config
        self.run_id = self.svc.submit(config) if config is not None else None
        self.status_timeout_s = status_timeout_s
        self.thread = threading.Thread(target=self._serve, name="learner-under-test", daemon=True)
        self.ctx = zmq.Context()
        self.push = (make_socket(self.ctx, zmq.PUSH, self.svc.endpoints.trajectories, bind=False, hwm=push_hwm)
                     if push_hwm else None)
        self.error: Optional[BaseException] = None
        self.exit_code: Optional[int] = None
        self.expected_exit = expected_exit
        self._stopped = False
        self._reported = False  # stop() already raised serve()'s exception once
        self.thread.start()

    def _serve(self) -> None:
        try:
            self.exit_code = self.svc.serve()
        except BaseException as exc:  # re-raised in the test's thread by stop()
            self.error = exc

    def status(self) -> dict[str, Any]:
        from protocol.control import request
        from protocol.messages import Kind, Message

        reply = request(self.svc.endpoints.control, Message(Kind.STATUS, sender="cli-test"),
                        timeout_s=self.status_timeout_s, ctx=self.ctx)
        assert reply.kind is Kind.REPLY, reply
        return reply.meta

    def current(self) -> Optional[dict[str, Any]]:
        return self.status()["current"]

    def stop(self) -> None:
        """Stop the service and join its thread; re-raise whatever ended ``serve()`` abnormally (once)."""
        if not self._stopped:
            self._stopped = True
            if self.push is not None:
                self.push.close(0)
            self.svc.stop()
            self.thread.join(timeout=60)
            self.ctx.destroy(linger=0)
            assert not self.thread.is_alive(), "serve() did not return after stop()"
        if self.error is not None:
            err, self.error, self._reported = self.error, None, True
            raise err
        assert self._reported or self.exit_code == self.expected_exit


@pytest.fixture
def serve_learner(tmp_path: Path) -> Iterator[Callable[..., ServedLearner]]:
    """``serve_learner(root=tmp_path, **kwargs)`` starts a :class:`ServedLearner`; every one started is stopped
    (and its ``serve()`` error re-raised) at teardown."""
    started: list[ServedLearner] = []

    def start(root: Optional[Path] = None, **kwargs: Any) -> ServedLearner:
        started.append(ServedLearner(root or tmp_path, **kwargs))
        return started[-1]

    yield start
    for lrn in started:
        lrn.stop()
