"""dpnet beside Sample Factory 2.1.1 (APPO), back to back on the same model, task and window (issue 16).

Runs the peer (`benchmarks/peer_sample_factory.py`, under its own interpreter ``--sf-python``) and `dpnet
run` one after the other on MiniHack-Room-Random-5x5-v0 with the 213,209-parameter glyph-crop model
(dpnet's ``{arch: cnn}``), ``--actors`` rollout processes x ``--envs`` environments each, seed 1. For each
it prints and records:

- **SPS from launch**: trained env steps at ``--seconds`` after the process was started, divided by
  ``--seconds`` (start-up included: what the issue's 1.2x target is measured on); **steady SPS**: from the
  first report with training under way to the end of the window; the ratio dpnet / peer of both;
- env steps and wall seconds (from launch) until the mean return of the last 100 training episodes first
  reached ``--target`` (0.95), if it did within the window;
- the CPU-time ledger over the steady window (`benchmarks/ledger.py`): for dpnet its own per-component
  timers and /proc per process, for the peer /proc per process role, in CPU seconds per 1,000 env steps;
  drawn as stacked bars in ``benchmarks/results/ledger.png``.

``--mode target`` trains each until ``--target`` or ``--target-cap-s`` instead and reports steps and wall
time to the target (ledger: ``ledger-target.png``). Results: ``benchmarks/results/peers.json``, one entry
per mode; a system left out with ``--systems`` keeps its last row there if the settings match (each row has
its date). ``--quick``: ``peers-quick.json`` and ``ledger*-quick.png``, 40-second windows (a 60-second
target cap) for smoke tests. Each result also holds CPU seconds per process role from launch to the
first trained step (``startup``) and over the whole run (``whole_run``), from /proc.

    python benchmarks/peers.py --sf-python PEER_VENV/bin/python [--seconds 180] [--mode window|target]
        [--envs 16] [--actors 2] [--systems peer dpnet] [--quick]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from typing import Any, Optional

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import (RESULTS, ROOT, bench_dir, read_json, run_dpnet, run_main, save_results,  # noqa: E402
                               scaled_config, stop_group)
from benchmarks.ledger import ProcTree, dpnet_ledger, dpnet_role, draw, peer_role, proc_section  # noqa: E402
from benchmarks.startup import first_update_time  # noqa: E402

TASK = "MiniHack-Room-Random-5x5-v0"
PEER_SCRIPT = os.path.join(ROOT, "benchmarks", "peer_sample_factory.py")
PEER_PREFIX = "[peer] "
BASE_CONFIG = os.path.join(ROOT, "curricula", "minihack-room-quick.yaml")


# -- the peer -------------------------------------------------------------------------------------------
def parse_peer_output(text: str) -> dict[str, Any]:
    """The peer's ``[peer]`` lines (see peer_sample_factory.py) gathered: ``{"pids", "model", "ticks",
    "targets", "result"}`` (missing ones None / empty); other lines and malformed JSON are ignored."""
    out: dict[str, Any] = {"pids": None, "model": None, "ticks": [], "targets": [], "result": None}
    for line in text.splitlines():
        start = line.find(PEER_PREFIX)
        if start < 0:
            continue
        try:
            msg = json.loads(line[start + len(PEER_PREFIX):])
        except ValueError:
            continue
        kind = msg.pop("kind", None) if isinstance(msg, dict) else None
        if kind in ("tick", "target"):
            out[kind + "s"].append(msg)
        elif kind in ("pids", "model", "result"):
            out[kind] = msg
    return out


def steady_window(points: list[dict[str, Any]]) -> Optional[tuple[dict[str, Any], dict[str, Any]]]:
    """First point with trained steps and the last point (``t``, ``steps``): the steady window, or None."""
    live = [p for p in points if p["steps"] > 0]
    return (live[0], points[-1]) if live and points[-1]["t"] > live[0]["t"] else None


def peer_summary(parsed: dict[str, Any], target: float) -> dict[str, Any]:
    """SPS from launch (trained steps when it stopped / seconds since launch then) and steady SPS, start-up,
    and the first crossing of ``target``, from the parsed output."""
    res = parsed["result"] or {}
    stop = res.get("stop") or (parsed["ticks"][-1] if parsed["ticks"] else {"t": 0.0, "steps": 0})
    span = steady_window(parsed["ticks"])
    hit = (res.get("reached") or {}).get(str(float(target)))
    if hit is None:
        hit = next((t for t in parsed["targets"] if float(t["threshold"]) == float(target)), None)
    return {"steps": int(stop["steps"]), "seconds": float(stop["t"]), "stopped_by": stop.get("why"),
            "sps_from_launch": stop["steps"] / max(1e-9, float(stop["t"])),
            "sps_steady": ((span[1]["steps"] - span[0]["steps"]) / (span[1]["t"] - span[0]["t"])) if span else 0.0,
            "steady_window": [span[0]["t"], span[1]["t"]] if span else None,
            "startup_s": res.get("started_s"), "first_trained_s": span[0]["t"] if span else None,
            "target": target, "target_steps": hit and hit["steps"], "target_wall_s": hit and hit["t"],
            "final_mean_return": stop.get("mean_return"), "params": (parsed["model"] or {}).get("params")}


def run_peer(sf_python: str, envs: int, workers: int, seed: int, window_s: float, target: float,
             stop_at_target: bool, out_dir: str, tick_s: float) -> dict[str, Any]:
    """Train the peer for ``window_s`` from launch (or to ``target``), sampling its processes' CPU clocks."""
    launched = time.time()
    argv = [sf_python, PEER_SCRIPT, "--env=minihack_glyph_crop", "--experiment=peer", f"--train_dir={out_dir}",
            f"--num_workers={workers}", f"--num_envs_per_worker={envs}", "--device=cpu", "--use_rnn=False",
            "--normalize_input=False", f"--seed={seed}", f"--window_s={window_s}", f"--launched_at={launched}",
            f"--tick_s={tick_s}", f"--report_returns={target}"] + ([f"--target_return={target}"] if stop_at_target else [])
    log_path = os.path.join(out_dir, "peer.log")
    os.makedirs(out_dir, exist_ok=True)
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(argv, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    tree = ProcTree(proc.pid, lambda _pid, _cmd: "other")
    parsed: dict[str, Any] = {"pids": None}
    try:
        while proc.poll() is None and time.time() - launched < window_s + 120:
            tree.sample()
            if parsed["pids"] is None:
                with open(log_path, encoding="utf-8", errors="replace") as f:
                    parsed = parse_peer_output(f.read())
                if parsed["pids"] is not None:
                    tree.classify = peer_role(parsed["pids"]["workers"], parsed["pids"]["main"])
            time.sleep(0.5)
    finally:
        stop_group(proc, grace_s=30.0)
    with open(log_path, encoding="utf-8", errors="replace") as f:
        parsed = parse_peer_output(f.read())
    if parsed["pids"] is not None:
        tree.classify = peer_role(parsed["pids"]["workers"], parsed["pids"]["main"])
    out = peer_summary(parsed, target)
    out.update(log=log_path, returncode=proc.returncode, peer_lines={k: parsed[k] for k in ("pids", "model", "result")})
    span = steady_window(parsed["ticks"])
    if span is not None:
        out["ledger"] = {"proc": proc_section(tree, launched + span[0]["t"], launched + span[1]["t"],
                                              span[1]["steps"] - span[0]["steps"])}
    out["whole_run"] = proc_section(tree, launched, launched + out["seconds"], out["steps"])
    if out["first_trained_s"] is not None:
        out["startup"] = proc_section(tree, launched, launched + out["first_trained_s"], 0)
    out["launched"] = launched
    return out


# -- dpnet ----------------------------------------------------------------------------------------------
def dpnet_config(envs: int, actors: int, seed: int, log_every_s: float) -> dict[str, Any]:
    """The shipped default (minihack-room-quick.yaml: the same task and model) with the peer's counts."""
    cfg = scaled_config(BASE_CONFIG, None, {"actors.count": actors, "actors.envs_per_actor": envs,
                                            "learner.log_every_s": log_every_s,
                                            "curriculum.steps_per_task": 50_000_000})
    cfg.update(name="peers-dpnet", seed=seed)
    return cfg


def steps_at(metrics: list[dict[str, Any]], t: float) -> float:
    """Trained env steps at unix time ``t``: linear between the periodic metrics records around it; after the
    last one, at its rate (``perf/sps``), up to the closing record's count. (The closing record, the last,
    is written seconds after the stop, when training has already ended: not a point to interpolate to.)"""
    if not metrics:
        return 0.0
    closing, points = metrics[-1], sorted(((r["time"], r["step"], r.get("perf/sps", 0.0)) for r in metrics[:-1]))
    if not points:
        return float(closing["step"])
    if t <= points[-1][0]:
        return float(np.interp(t, [p[0] for p in points], [p[1] for p in points]))
    last_t, last_step, rate = points[-1]
    return float(min(closing["step"], last_step + rate * (t - last_t)))


def return_label(metrics: list[dict[str, Any]]) -> Optional[str]:
    """The task label of the ``train/<label>/return`` metric (the run has one task)."""
    for r in metrics:
        for k in r:
            if k.startswith("train/") and k.endswith("/return"):
                return k[len("train/"):-len("/return")]
    return None


def run_dpnet_side(envs: int, actors: int, seed: int, window_s: float, target: float, stop_at_target: bool,
                   log_every_s: float) -> dict[str, Any]:
    """`dpnet run` for ``window_s`` from launch (or to ``target``), sampling its processes' CPU clocks."""
    from benchmarks.learn import first_crossing

    run_dir = tempfile.mkdtemp(dir=bench_dir(), prefix="dpnet-peers-")
    trees: list[ProcTree] = []

    def poll(proc: subprocess.Popen) -> None:
        if not trees:
            trees.append(ProcTree(proc.pid, dpnet_role))
        trees[0].sample()

    def reached(m: list[dict[str, Any]]) -> bool:
        label = return_label(m)
        return label is not None and first_crossing(m, label, target) is not None

    res = run_dpnet(dpnet_config(envs, actors, seed, log_every_s), run_dir, window_s, on_poll=poll,
                    stop_when=reached if stop_at_target else None)
    m, t0 = res["metrics"], res["launched"]
    label = return_label(m)
    hit = first_crossing(m, label, target, t0=t0) if label else None
    end = min(t0 + window_s, res["stopped_at"] or t0 + res["wall_s"])
    steps = steps_at(m, end)
    led = dpnet_ledger(m, actors, trees[0] if trees else None)
    periodic = [r for r in m if r.get("perf/sps", 0) > 0 and r["step"] > 0]
    steady = ((periodic[-1]["step"] - periodic[0]["step"]) / (periodic[-1]["time"] - periodic[0]["time"])
              if len(periodic) > 1 else 0.0)
    # the first update: the learner's log line (to the millisecond), else the first record with trained steps
    # (which comes up to learner.log_every_s later)
    first_rec = next((r for r in m if r["step"] > 0), None)
    first = first_update_time(run_dir) or (first_rec["time"] if first_rec else None)
    out = {"steps": int(steps), "seconds": end - t0, "sps_from_launch": steps / max(1e-9, end - t0),
           "sps_steady": steady, "first_trained_s": first and first - t0,
           "steady_window": [periodic[0]["time"] - t0, periodic[-1]["time"] - t0] if len(periodic) > 1 else None,
           "target": target, "target_steps": hit and hit[0], "target_wall_s": hit and hit[1],
           "target_resolution_s": log_every_s, "final_mean_return": m[-1].get(f"train/{label}/return") if m else None,
           "run_dir": run_dir, "returncode": res["returncode"], "ledger": led}
    if trees:
        out["whole_run"] = proc_section(trees[0], t0, end, steps)
        if first is not None:
            out["startup"] = proc_section(trees[0], t0, first, 0)
    out["launched"] = t0
    return out


# -- the comparison -------------------------------------------------------------------------------------
def ratio(a: Optional[float], b: Optional[float]) -> Optional[float]:
    """a / b, or None when either is missing or b is 0."""
    return a / b if a is not None and b else None


def print_table(mode: str, rows: dict[str, dict[str, Any]]) -> None:
    """The comparison as a Markdown table, then the ratios."""
    fmt = lambda v, f: "—" if v is None else format(v, f)  # noqa: E731
    print(f"\n[{mode}] | system | SPS from launch | steady SPS | first trained step (s) | steps to target | "
          "wall to target (s) |\n|---|---|---|---|---|---|")
    for name, r in rows.items():
        print(f"| {name} | {fmt(r['sps_from_launch'], ',.0f')} | {fmt(r['sps_steady'], ',.0f')} | "
              f"{fmt(r.get('first_trained_s'), '.1f')} | {fmt(r['target_steps'], ',')} | {fmt(r['target_wall_s'], '.1f')} |")
    if {"dpnet", "sample_factory"} <= set(rows):
        d, p = rows["dpnet"], rows["sample_factory"]
        print(f"dpnet / Sample Factory: SPS from launch {fmt(ratio(d['sps_from_launch'], p['sps_from_launch']), '.2f')}x,"
              f" steady {fmt(ratio(d['sps_steady'], p['sps_steady']), '.2f')}x")


def print_ledger(rows: dict[str, dict[str, Any]]) -> None:
    """CPU seconds per 1,000 env steps over each system's steady window, and its start-up's CPU seconds."""
    for name, r in rows.items():
        led = r.get("ledger") or {}
        parts = []
        for side in ("actor", "learner"):
            if side in led:
                per = led[side]["per_1k_steps"]
                parts.append(f"{side} " + ", ".join(f"{k} {v:.3f}" for k, v in per.items()))
        if "proc" in led:
            per, cores = led["proc"]["per_1k_steps"], led["proc"].get("cores", {})
            parts.append("/proc " + ", ".join(f"{k} {v:.3f}" + (f" ({cores[k]:.2f} cores)" if k in cores else "")
                                              for k, v in sorted(per.items())))
        if "startup" in r:
            parts.append("start-up CPU s " + ", ".join(f"{k} {v:.1f}" for k, v in sorted(r["startup"]["cpu_s"].items())))
        if parts:
            print(f"ledger {name} (CPU s per 1,000 steps):\n  " + "\n  ".join(parts))


def main() -> int:
    """Run the systems asked for, print the comparison, write the results and the ledger figure."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sf-python", help="the interpreter of the virtual environment with Sample Factory 2.1.1")
    p.add_argument("--mode", choices=["window", "target"], default="window")
    p.add_argument("--seconds", type=float, default=180.0, help="window, from launch (mode window)")
    p.add_argument("--target", type=float, default=0.95, help="mean return over the last 100 episodes")
    p.add_argument("--target-cap-s", type=float, default=600.0, help="time cap of mode target")
    p.add_argument("--envs", type=int, default=16, help="environments per actor / rollout worker")
    p.add_argument("--actors", type=int, default=2, help="actors / rollout workers")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--systems", nargs="+", choices=["peer", "dpnet"], default=["peer", "dpnet"],
                   help="which to run, in this order")
    p.add_argument("--quick", action="store_true", help="smoke test: 40 s windows, target cap 60 s, *-quick outputs")
    args = p.parse_args()
    if "peer" in args.systems and not args.sf_python:
        p.error("--sf-python is needed to run the peer (or leave it out with --systems dpnet)")
    window = 40.0 if args.quick else args.seconds
    cap = 60.0 if args.quick else args.target_cap_s
    length = window if args.mode == "window" else cap
    to_target = args.mode == "target"
    name = "peers-quick" if args.quick else "peers"
    rows: dict[str, dict[str, Any]] = {}
    for system in args.systems:
        print(f"[{args.mode}] {system}: {'to ' + str(args.target) + ' or ' if to_target else ''}{length:.0f} s "
              f"from launch, {args.actors} x {args.envs} envs", flush=True)
        today = time.strftime("%Y-%m-%d %H:%M")
        if system == "peer":
            out_dir = tempfile.mkdtemp(dir=bench_dir(), prefix="sf-peers-")
            rows["sample_factory"] = run_peer(args.sf_python, args.envs, args.actors, args.seed, length, args.target,
                                              to_target, out_dir, 1.0 if to_target else 2.0)
        else:
            rows["dpnet"] = run_dpnet_side(args.envs, args.actors, args.seed, length, args.target, to_target,
                                           1.0 if to_target else 2.0)
        row = rows["sample_factory" if system == "peer" else "dpnet"]
        row["date"] = today
        print(f"  -> {row['steps']:,} steps, {row['sps_from_launch']:,.0f} SPS from launch", flush=True)
    results = read_json(os.path.join(RESULTS, f"{name}.json")) or {}
    results.pop("machine", None)
    settings = {**vars(args), "window_s": length, "task": TASK, "model": {"arch": "cnn"}}
    before = results.get(args.mode) or {}
    same = ("envs", "actors", "seed", "window_s", "target")
    if all(before.get("settings", {}).get(k) == settings[k] for k in same):
        for system, row in before.get("systems", {}).items():
            rows.setdefault(system, row)  # a system not run now keeps its last figures (each row has its date)
    print_table(args.mode, rows)
    print_ledger(rows)
    entry = {"settings": settings, "systems": rows,
             "ratio_sps_from_launch": ratio(rows.get("dpnet", {}).get("sps_from_launch"),
                                            rows.get("sample_factory", {}).get("sps_from_launch")),
             "ratio_sps_steady": ratio(rows.get("dpnet", {}).get("sps_steady"),
                                       rows.get("sample_factory", {}).get("sps_steady"))}
    results[args.mode] = entry
    print(f"written to {save_results(name, results)}")
    bars = {}
    if rows.get("dpnet", {}).get("ledger"):
        bars["dpnet (own timers)"] = ("dpnet", rows["dpnet"]["ledger"])
        if "proc" in rows["dpnet"]["ledger"]:
            bars["dpnet (/proc)"] = ("dpnet-proc", rows["dpnet"]["ledger"])
    if rows.get("sample_factory", {}).get("ledger"):
        bars["Sample Factory (/proc)"] = ("peer", rows["sample_factory"]["ledger"])
    if bars:
        png = os.path.join(RESULTS, f"ledger{'-target' if to_target else ''}{'-quick' if args.quick else ''}.png")
        print(f"ledger drawn in {draw(bars, png, f'CPU per 1,000 env steps, steady window ({args.mode} mode)')}")
    return 0


if __name__ == "__main__":
    run_main(main)
