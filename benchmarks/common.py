"""Shared helpers for the benchmarks: run `dpnet run` as a user would and read its run directory."""
from __future__ import annotations

import json
import os
import platform
import signal
import subprocess
import sys
import time
from typing import Any, Callable, Optional

import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "benchmarks", "results")
PAPER_MINIHACK = os.path.join(ROOT, "curricula", "minihack-10-paper.yaml")
QUICK_MINIHACK = os.path.join(ROOT, "curricula", "minihack-10-quick.yaml")


def paper_ewc() -> dict[str, Any]:
    """Table S1's EWC settings, ``curriculum.regularizer`` of ``curricula/minihack-10-paper.yaml`` (lambda 100,
    100 Fisher samples, no normalisation, the penalty from the second task on): the regulariser of the MiniHack
    benchmarks' EWC arms, which the quick config (trained without EWC, its measured best) no longer holds."""
    with open(PAPER_MINIHACK, encoding="utf-8") as f:
        reg = yaml.safe_load(f)["curriculum"]["regularizer"]
    if reg.get("kind") != "ewc":
        raise ValueError(f"{PAPER_MINIHACK}: curriculum.regularizer is {reg.get('kind')!r}, not Table S1's EWC")
    return dict(reg)


def bench_dir() -> str:
    """Where benchmark run directories go ($DPNET_BENCH_DIR, default ~/.cache/dpnet-bench)."""
    path = os.environ.get("DPNET_BENCH_DIR", os.path.expanduser("~/.cache/dpnet-bench"))
    os.makedirs(path, exist_ok=True)
    return path


def machine() -> dict[str, Any]:
    """What the figures were measured on."""
    import torch

    return {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
            "torch": torch.__version__, "date": time.strftime("%Y-%m-%d")}


def read_metrics(run_dir: str) -> list[dict[str, Any]]:
    """The run's metrics.jsonl records (tolerates a half-written last line)."""
    path = os.path.join(run_dir, "metrics.jsonl")
    out = []
    if not os.path.exists(path):
        return out
    with open(path, encoding="utf-8") as f:
        for line in f:
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                pass
    return out


def run_dpnet(config: dict[str, Any], run_dir: str, max_seconds: float,
              stop_when: Optional[Callable[[list[dict[str, Any]]], bool]] = None,
              extra_args: tuple[str, ...] = (), progress: bool = True,
              on_poll: Optional[Callable[[subprocess.Popen], None]] = None,
              tree: Optional[str] = None) -> dict[str, Any]:
    """Run ``dpnet run`` on ``config`` until it finishes, ``max_seconds`` pass, or ``stop_when(metrics)``.

    ``tree``: run the ``dpnet`` of that source tree (its root folder; default this one), e.g. an earlier
    commit checked out beside this one for a before/after comparison.

    ``on_poll(proc)`` is called every half second while it runs, last just before it is stopped (e.g. to
    sample the CPU clocks of its processes). Returns ``{"run_dir", "wall_s", "metrics", "stopped_early",
    "launched", "stopped_at"}``; wall time counts from the process start, ``launched`` and ``stopped_at`` (when
    SIGINT was sent; None if it ended by itself) are unix times.
    """
    os.makedirs(run_dir, exist_ok=True)
    cfg_path = os.path.join(run_dir, "bench-config.yaml")
    with open(cfg_path, "w", encoding="utf-8") as f:
        yaml.safe_dump(config, f, sort_keys=False)
    t0 = time.time()
    proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", "run", cfg_path, "--run-dir", run_dir, *extra_args],
                            cwd=tree or ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    stopped, stopped_at = False, None
    last_line = ""
    os.set_blocking(proc.stdout.fileno(), False)
    while proc.poll() is None:
        try:
            chunk = proc.stdout.read()
        except (BlockingIOError, TypeError):
            chunk = None
        if chunk:
            for line in chunk.splitlines():
                if "SPS" in line:
                    last_line = line
                    if progress:
                        print(f"    {line.strip()}", flush=True)
        if on_poll is not None and not stopped:
            on_poll(proc)
        metrics = read_metrics(run_dir)
        if not stopped and ((stop_when is not None and metrics and stop_when(metrics))
                            or time.time() - t0 > max_seconds):
            proc.send_signal(signal.SIGINT)
            stopped, stopped_at = True, time.time()
        time.sleep(0.5)
    return {"run_dir": run_dir, "wall_s": time.time() - t0, "metrics": read_metrics(run_dir), "stopped_early": stopped,
            "returncode": proc.returncode, "last_line": last_line, "launched": t0, "stopped_at": stopped_at}


def save_results(name: str, data: dict[str, Any]) -> str:
    """Write ``benchmarks/results/<name>.json``."""
    os.makedirs(RESULTS, exist_ok=True)
    path = os.path.join(RESULTS, f"{name}.json")
    with open(path, "w", encoding="utf-8") as f:
        json.dump({"machine": machine(), **data}, f, indent=1)
    return path


PEER_MODEL = {"arch": "cnn"}  # Embedding(5977,16) -> 2 x conv3x3(32) -> FC 128 -> heads: the peers' 213k model


# -- helpers of the robustness benchmarks (chaos.py, fuzz.py) ---------------------------------------


class Progress:
    """A periodic progress line: ``label done/total (pct) | rate/s | ETA`` at most every ``every_s`` seconds."""

    def __init__(self, label: str, total: float, every_s: float = 10.0, unit: str = "") -> None:
        self.label, self.total, self.every_s, self.unit = label, float(total), every_s, unit
        self.t0 = self._last = time.monotonic()

    def update(self, done: float, extra: str = "", force: bool = False) -> None:
        """Print a line if ``every_s`` passed since the last one (or ``force``)."""
        now = time.monotonic()
        if not force and now - self._last < self.every_s:
            return
        self._last = now
        rate = done / max(1e-9, now - self.t0)
        eta = max(0.0, self.total - done) / rate if rate > 0 else float("inf")
        eta_txt = f"{int(eta) // 60}m{int(eta) % 60:02d}s" if eta != float("inf") else "?"
        pct = 100.0 * done / self.total if self.total else 100.0
        print(f"  [{self.label}] {done:,.0f}/{self.total:,.0f}{self.unit} ({pct:4.1f}%) | {rate:,.1f}{self.unit}/s"
              f" | ETA {eta_txt}{' | ' + extra if extra else ''}", flush=True)


def _interrupt(signum: int, _frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def interrupt_on_sigterm() -> None:
    """Turn SIGTERM into KeyboardInterrupt, so that a `kill` of a benchmark script also stops what it started
    (its ``finally`` blocks run)."""
    signal.signal(signal.SIGTERM, _interrupt)


def run_main(main: Callable[[], int]) -> None:
    """Exit with ``main()``'s code; on KeyboardInterrupt (Ctrl-C, or SIGTERM after :func:`interrupt_on_sigterm`)
    say so and exit 130, the ``finally`` blocks having stopped what the script started."""
    try:
        sys.exit(main())
    except KeyboardInterrupt:
        print("interrupted: everything this script started has been stopped", file=sys.stderr)
        sys.exit(130)


def read_json(path: str) -> Optional[Any]:
    """The JSON content of ``path``, or None if it is missing or (half-)written."""
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat", encoding="utf-8") as f:
            return f.read().rsplit(")", 1)[-1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def parent_pid(pid: int) -> Optional[int]:
    """The parent of ``pid`` (None if it is gone): guards against signalling a recycled pid."""
    try:
        with open(f"/proc/{pid}/stat", encoding="utf-8") as f:
            return int(f.read().rsplit(")", 1)[-1].split()[1])
    except (OSError, IndexError, ValueError):
        return None


def rss_kb(pid: int) -> Optional[int]:
    """VmRSS of ``pid`` in KiB (None if it is gone)."""
    try:
        with open(f"/proc/{pid}/status", encoding="utf-8") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return None


def start_group(argv: list[str], log_path: str) -> subprocess.Popen:
    """Start ``argv`` in ROOT as the leader of a new session/process group, output appended to ``log_path``.

    Everything it starts (learner, actors) shares the group, so :func:`stop_group` reaches all of it.
    """
    os.makedirs(os.path.dirname(os.path.abspath(log_path)), exist_ok=True)
    with open(log_path, "ab") as out:
        return subprocess.Popen(argv, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True)


def signal_group(pgid: int, sig: int) -> bool:
    """Send ``sig`` to process group ``pgid``; False if the group is gone."""
    try:
        os.killpg(pgid, sig)
        return True
    except (ProcessLookupError, PermissionError):
        return False


def stop_group(proc: subprocess.Popen, grace_s: float = 10.0) -> None:
    """Stop the process group led by ``proc``: SIGCONT (a stopped member cannot exit), SIGTERM, then
    SIGKILL whatever is left after ``grace_s``. Safe to call twice."""
    pgid = proc.pid
    signal_group(pgid, signal.SIGCONT)
    if proc.poll() is None:
        signal_group(pgid, signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except (ProcessLookupError, PermissionError):
            break
        proc.poll()
        time.sleep(0.1)
    signal_group(pgid, signal.SIGKILL)
    try:
        proc.wait(5)
    except subprocess.TimeoutExpired:
        pass


def scaled_config(path: str, steps: Optional[int], overrides: Optional[dict[str, Any]] = None) -> dict[str, Any]:
    """The YAML config at ``path`` as a dict, with its total budget scaled to ``steps`` (None: unchanged).

    Sequential curricula: ``curriculum.steps_per_task`` is scaled by ``steps / (steps_per_task x tasks x
    cycles)``; staged ones: every stage's ``steps`` by ``steps / (their sum)``. The step counts tied to them
    (``evaluation.every_steps``, ``regularizer.min_task_steps``) scale alike, so that evaluations still
    fall on the same boundaries. ``overrides`` maps ``"section.key"`` to a value set afterwards (e.g.
    ``learner.checkpoint_every_s``).
    """
    with open(path, encoding="utf-8") as f:
        cfg = yaml.safe_load(f)
    cur = cfg.setdefault("curriculum", {})
    if steps is not None:
        if cur.get("stages"):
            factor = steps / sum(int(st["steps"]) for st in cur["stages"])
            for st in cur["stages"]:
                st["steps"] = max(1, int(round(int(st["steps"]) * factor)))
        else:
            per_task = int(cur.get("steps_per_task", 1_000_000))
            factor = steps / (per_task * len(cfg.get("tasks", [])) * int(cur.get("cycles", 1)))
            cur["steps_per_task"] = max(1, int(round(per_task * factor)))
        ev = cur.get("evaluation")
        if isinstance(ev, dict) and ev.get("every_steps"):
            ev["every_steps"] = max(1, int(round(int(ev["every_steps"]) * factor)))
        reg = cur.get("regularizer")
        if isinstance(reg, dict) and reg.get("min_task_steps"):
            reg["min_task_steps"] = int(round(int(reg["min_task_steps"]) * factor))
    for key, value in (overrides or {}).items():
        section, _, name = key.partition(".")
        cfg.setdefault(section, {})[name] = value
    return cfg


def learner_status(control: str, timeout_s: float = 10.0, security: Any = None) -> tuple[Optional[dict[str, Any]], float, str]:
    """Ask the learner at ``control`` for STATUS as ``dpnet status`` does.

    Returns ``(meta or None, seconds until the answer, error text or "")``.
    """
    from protocol.control import request
    from protocol.errors import ProtocolError, TransportError
    from protocol.messages import Kind, Message

    t0 = time.monotonic()
    try:
        reply = request(control, Message(Kind.STATUS, meta={}), timeout_s=timeout_s, security=security)
    except (TransportError, ProtocolError, ValueError) as exc:
        return None, time.monotonic() - t0, str(exc)
    if reply.kind != Kind.REPLY:
        return None, time.monotonic() - t0, f"answer of kind {reply.kind.name}: {reply.meta.get('error')}"
    return reply.meta, time.monotonic() - t0, ""
