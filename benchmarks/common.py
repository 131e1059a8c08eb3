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
              extra_args: tuple[str, ...] = (), progress: bool = True) -> dict[str, Any]:
    """Run ``dpnet run`` on ``config`` until it finishes, ``max_seconds`` pass, or ``stop_when(metrics)``.

    Returns ``{"run_dir", "wall_s", "metrics", "stopped_early"}``; wall time counts from the process start.
    """
    os.makedirs(run_dir, exist_ok=True)
    cfg_path = os.path.join(run_dir, "bench-config.yaml")
    with open(cfg_path, "w", encoding="utf-8") as f:
        yaml.safe_dump(config, f, sort_keys=False)
    t0 = time.time()
    proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", "run", cfg_path, "--run-dir", run_dir, *extra_args],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    stopped = False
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
        metrics = read_metrics(run_dir)
        if not stopped and ((stop_when is not None and metrics and stop_when(metrics))
                            or time.time() - t0 > max_seconds):
            proc.send_signal(signal.SIGINT)
            stopped = True
        time.sleep(0.5)
    return {"run_dir": run_dir, "wall_s": time.time() - t0, "metrics": read_metrics(run_dir), "stopped_early": stopped,
            "returncode": proc.returncode, "last_line": last_line, "launched": t0}


def save_results(name: str, data: dict[str, Any]) -> str:
    """Write ``benchmarks/results/<name>.json``."""
    os.makedirs(RESULTS, exist_ok=True)
    path = os.path.join(RESULTS, f"{name}.json")
    with open(path, "w", encoding="utf-8") as f:
        json.dump({"machine": machine(), **data}, f, indent=1)
    return path


PEER_MODEL = {"arch": "cnn"}  # Embedding(5977,16) -> 2 x conv3x3(32) -> FC 128 -> heads: the peers' 213k model
