"""Start-up of `dpnet run`: wall time and CPU from launch to the first trained step (issue 16).

Launches ``dpnet run CONFIG`` ``--launches`` times (default 3, ``curricula/minihack-room-quick.yaml``; a fresh
run directory each time), samples the CPU clocks of its processes every ``--tick-s`` from /proc
(:class:`benchmarks.ledger.ProcTree`), and stops the run (SIGINT, as Ctrl-C would) once the learner logs its
first update (``first update of run ...``, :mod:`learner.service`). Per launch it records:

- ``first_trained_s``: seconds from launch (just before the ``dpnet run`` process was started) to the first
  update, from the unix time that line carries;
- ``cpu_s``: CPU seconds per role (``supervisor``, ``learner``, ``actor``: the actors summed) and in all,
  from launch to that moment (linear between /proc samples);
- ``milestones``: seconds from launch to the learner's first lines of each kind (sockets bound, run started,
  each actor joined), from learner.log's millisecond timestamps.

``--tree LABEL=DIR`` (repeatable; default ``current=`` this tree) runs the ``dpnet`` of each tree with this
interpreter, e.g. the commit before a change ``git archive``d into a folder beside the change: the launches
alternate between the trees (A, B, A, B, ...), so that both see the same machine and load; a tree's learner
must log the first update the same way. Results: ``--out`` (default ``benchmarks/results/startup.json``), one
entry per label, with the load average before and after and the medians of its launches.

    python benchmarks/startup.py [--config FILE] [--launches 3] [--tree LABEL=DIR ...] [--out FILE]
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from typing import Any, Optional

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import RESULTS, ROOT, bench_dir, machine, read_json, run_main, stop_group  # noqa: E402
from benchmarks.ledger import ProcTree, dpnet_role  # noqa: E402

FIRST_UPDATE = re.compile(r"first update of run \S+: (\d+) env steps trained \(at unix time ([0-9.]+)\)")
LOG_TIME = re.compile(r"^(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d),(\d{3}) ")
#: learner.log milestones: name -> the start of the message that marks it (the first such line counts)
MILESTONES = {"learner_bound": "learner listening on", "run_started": "run ", "actor_joined": "actor "}
MILESTONE_LOGGERS = {"learner_bound": "learner.service", "run_started": "learner.service",
                     "actor_joined": "learner.transport.control_server"}


def first_update(log_text: str) -> Optional[tuple[int, float]]:
    """``(env steps trained, unix time)`` of the learner's first update line in ``log_text``, or None."""
    m = FIRST_UPDATE.search(log_text)
    return (int(m.group(1)), float(m.group(2))) if m else None


def first_update_time(run_dir: str) -> Optional[float]:
    """The unix time of the first update in ``RUN_DIR/logs/learner.log``, or None (no such line, or no log)."""
    try:
        with open(os.path.join(run_dir, "logs", "learner.log"), encoding="utf-8", errors="replace") as f:
            hit = first_update(f.read())
    except OSError:
        return None
    return hit[1] if hit else None


def log_unix_time(line: str) -> Optional[float]:
    """The unix time of a learner.log line (local ``asctime`` with milliseconds), or None."""
    m = LOG_TIME.match(line)
    if not m:
        return None
    stamp = datetime.datetime.strptime(m.group(1), "%Y-%m-%d %H:%M:%S")
    return time.mktime(stamp.timetuple()) + int(m.group(2)) / 1000.0


def milestones(log_text: str, launched: float) -> dict[str, list[float]]:
    """Seconds from ``launched`` to each milestone line of learner.log (:data:`MILESTONES`; several
    ``actor_joined``, one per join, the others once)."""
    out: dict[str, list[float]] = {}
    for line in log_text.splitlines():
        t = log_unix_time(line)
        if t is None:
            continue
        _head, _, msg = line.partition(": ")
        for name, start in MILESTONES.items():
            if f" {MILESTONE_LOGGERS[name]} " in line and msg.startswith(start):
                if name == "run_started" and " tasks, " not in msg:
                    continue
                if name == "actor_joined" or name not in out:
                    out.setdefault(name, []).append(round(t - launched, 3))
    return out


def launch(config: str, repo: str, tick_s: float, timeout_s: float) -> dict[str, Any]:
    """One ``dpnet run`` until its first update (or ``timeout_s``): the figures of the module docstring."""
    run_dir = tempfile.mkdtemp(dir=bench_dir(), prefix="startup-")
    learner_log = os.path.join(run_dir, "logs", "learner.log")
    launched = time.time()
    with open(os.path.join(run_dir, "run.out"), "wb") as out:
        proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", "run", os.path.abspath(config), "--run-dir",
                                 run_dir], cwd=repo, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True)
    tree = ProcTree(proc.pid, dpnet_role)
    hit = None
    text = ""
    try:
        while proc.poll() is None and time.time() - launched < timeout_s:
            tree.sample()
            if os.path.exists(learner_log):
                with open(learner_log, encoding="utf-8", errors="replace") as f:
                    text = f.read()
                hit = first_update(text)
                if hit is not None:
                    break
            time.sleep(tick_s)
        tree.sample()
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(60)
            except subprocess.TimeoutExpired:
                pass
    finally:
        stop_group(proc, grace_s=10.0)
    if hit is None:
        return {"run_dir": run_dir, "first_trained_s": None, "returncode": proc.returncode}
    steps, t_first = hit
    roles = tree.by_role(launched, t_first)
    cpu = {r: round(v["cpu_s"], 3) for r, v in sorted(roles.items())}
    return {"run_dir": run_dir, "first_trained_s": round(t_first - launched, 3), "first_update_steps": steps,
            "cpu_s": {**cpu, "total": round(sum(cpu.values()), 3)},
            "processes": {r: int(v["processes"]) for r, v in sorted(roles.items())},
            "milestones": milestones(text, launched), "returncode": proc.returncode}


def median(values: list[float]) -> Optional[float]:
    """The median of ``values`` (None when empty)."""
    v = sorted(values)
    if not v:
        return None
    mid = len(v) // 2
    return v[mid] if len(v) % 2 else (v[mid - 1] + v[mid]) / 2


def summary(launches: list[dict[str, Any]]) -> dict[str, Any]:
    """Medians over the launches that reached a first update: wall seconds and CPU seconds per role."""
    ok = [r for r in launches if r.get("first_trained_s") is not None]
    roles = sorted({k for r in ok for k in r["cpu_s"]})
    return {"launches": len(launches), "reached": len(ok),
            "first_trained_s": median([r["first_trained_s"] for r in ok]),
            "first_trained_s_all": [r["first_trained_s"] for r in launches],
            "cpu_s": {k: median([r["cpu_s"].get(k, 0.0) for r in ok]) for k in roles}}


def main() -> int:
    """Launch, measure, print one line per launch and the medians, and write the results."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default=os.path.join(ROOT, "curricula", "minihack-room-quick.yaml"))
    p.add_argument("--launches", type=int, default=3)
    p.add_argument("--tree", action="append", default=None, metavar="LABEL=DIR",
                   help="a tree whose `dpnet` runs, and its key in --out (repeatable; default current=this tree)")
    p.add_argument("--tick-s", type=float, default=0.1, help="/proc sampling interval")
    p.add_argument("--timeout-s", type=float, default=180.0, help="give up on a launch after this long")
    p.add_argument("--pause-s", type=float, default=3.0, help="pause between launches")
    p.add_argument("--out", default=os.path.join(RESULTS, "startup.json"))
    args = p.parse_args()
    trees = dict(t.split("=", 1) for t in (args.tree or [f"current={ROOT}"]))
    load_before = os.getloadavg()
    launches: dict[str, list[dict[str, Any]]] = {label: [] for label in trees}
    for i in range(args.launches):
        for label, tree in trees.items():  # interleaved: every tree sees the same stretch of load
            if i or label != next(iter(trees)):
                time.sleep(args.pause_s)
            r = launch(args.config, os.path.abspath(tree), args.tick_s, args.timeout_s)
            r["load_avg"] = [round(x, 2) for x in os.getloadavg()]
            launches[label].append(r)
            cpu = ", ".join(f"{k} {v:.2f}" for k, v in r.get("cpu_s", {}).items())
            print(f"[{label}] launch {i + 1}: first trained step {r['first_trained_s']} s; CPU s {cpu}; "
                  f"milestones {r.get('milestones')}; load {r['load_avg']}", flush=True)
    data = read_json(args.out) or {}
    data["machine"] = machine()
    reached = True
    for label, tree in trees.items():
        res = {"label": label, "config": os.path.relpath(os.path.abspath(args.config), ROOT), "tree": tree,
               "load_avg_before": [round(x, 2) for x in load_before],
               "load_avg_after": [round(x, 2) for x in os.getloadavg()], "date": time.strftime("%Y-%m-%d %H:%M:%S"),
               "summary": summary(launches[label]), "runs": launches[label]}
        s = res["summary"]
        reached &= s["reached"] == s["launches"]
        print(f"[{label}] median first trained step {s['first_trained_s']} s over {s['reached']}/{s['launches']} "
              f"launches; median CPU s {s['cpu_s']}; load average {res['load_avg_before']} -> {res['load_avg_after']}")
        data[label] = res
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=1)
    print(f"wrote {args.out}")
    return 0 if reached else 1


if __name__ == "__main__":
    run_main(main)
