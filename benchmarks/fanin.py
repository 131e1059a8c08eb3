"""How far one learner's data plane fans in and out, on loopback (issue 15 benchmark).

Nothing here runs on more than one host: every socket is on 127.0.0.1 of this (2-core) machine, the
learner shares the CPU with the load generator, and link speeds are carried on paper from measured byte
counts.

1. **Fan-in (ingestion ceiling).** One real learner process (``dpnet learner --config``, the paper's
   MiniHack run ``curricula/minihack-10-paper.yaml``: pixel84 3x84x84 uint8, 20-step unrolls of one
   environment, 11 actions, the 58M DPNet-CNN) and K synthetic actors (``--actors``; one sender thread,
   K PUSH sockets) that send a canned valid unroll encoded once with the real codec, each with its own
   name and sequence numbers (``benchmarks/fanin_actors.py``). **The learner does not train while it is
   measured:** the unrolls name a task of the run that its curriculum does not train now, so the learner
   receives, decodes, validates (``Trajectory.from_message`` against the run's spec) and accounts each
   one, then gives it the fate ``dropped_task`` instead of queueing its columns; no batch is cut and no
   update runs. The measured rate is the receive path's ceiling without the column queue and training
   (on this CPU an update of the 58M model takes seconds, and a trained unroll's fate waits for it).
   Rates come from the learner's own accounting (STATUS ``received`` and fates, read twice, ``--seconds``
   apart after ``--warmup``); MB/s is payload bytes on the wire (header and array frames; CURVE adds its
   framing). After each K the actors stop and the learner must have counted exactly the unrolls sent
   (checked per actor in its ``accounting.json`` at the end). CURVE off and on (keys from
   ``protocol.auth.generate_keys``, as ``dpnet keys generate``). CPU, in cores: the learner's libzmq I/O
   thread and its other threads (``/proc``), and the generator's (this process). Because the machine is
   shared, the learner's CPU time per unroll also gives a load-independent "CPU ceiling": 1 / the larger
   of the two threads' (the I/O thread and the GIL-bound Python threads each on a core of their own).
2. **Fan-out (parameter broadcast).** The learner's publish path (``Run.parameters_message`` on the PUB
   socket made as ``LearnerService`` makes it, ``benchmarks/fanin_broadcast.py``) sends the paper model's
   weights (58,167,202 parameters: the DPNet-CNN's actor and critic trunks, 29M each) to K subscribers
   (``--subscribers``) in one child process: minimal ZMTP subscribers that count and discard bytes (``raw``,
   plain TCP: K = 256 fits in memory) and, as a cross-check and for CURVE, actor-style SUB sockets
   (``zmq``, ``--zmq-subscribers``; each holds a whole 232 MB copy until the message is complete). Per
   publish: time from the publish call to the first and to the last subscriber having the full message,
   bytes per publish, aggregate bytes/s, and the publisher I/O thread's CPU time (its "CPU ceiling": the
   bytes/s it could push with a core to itself); median of ``--repeats``.
3. **Figures.** Seconds per update of broadcasting to K subscribers at 1/10/100 GbE (K x bytes / line rate
   x 1448/1538, TCP/IPv4 over 1500-byte Ethernet frames), how many actor hosts one GPU learner can feed,
   and the K beyond which the broadcast needs another shape (fp16, delta weights or a relay tier), with
   the CPU ceilings above standing for the learner host's receive path and publisher. A GPU
   learner's samples/s is NOT measured here: ``--gpu-samples-per-s`` is an assumption; an actor host's
   samples/s is ``--host-cores`` x the paper model's measured per-core actor rate (model_speed.json and
   throughput.json, or ``--actor-sps-per-core``).

Prints a progress line every few seconds, then a table and the figures; writes
benchmarks/results/fanin.json (``--quick``, a smoke run of about 30 s on a quiet machine whose figures mean
little: fanin-quick.json). Exits 1 if an unroll went uncounted or a subscriber missed a byte.

    python benchmarks/fanin.py [--actors 1 4 16 64] [--seconds 10] [--warmup 3] [--subscribers 16 64 256]
                               [--zmq-subscribers 16] [--repeats 3] [--gpu-samples-per-s 2000 5000 20000]
                               [--host-cores 32] [--quick]
"""
from __future__ import annotations

import argparse
import math
import os
import resource
import statistics
import sys
import tempfile
import time
from typing import Any

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import (RESULTS, Progress, bench_dir, interrupt_on_sigterm, read_json, run_main,  # noqa: E402
                               save_results)
from benchmarks.fanin_actors import (SyntheticActors, canned_unroll, drain, learner_config, run_spec,  # noqa: E402
                                     start_learner, thread_cpu)

LINKS = {"1GbE": 1e9, "10GbE": 1e10, "100GbE": 1e11}
TCP_EFFICIENCY = 1448 / 1538  # TCP payload per 1500-byte Ethernet frame (with timestamps), preamble and gap included


def _self_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _sample(lrn: Any) -> dict[str, Any]:
    t0 = time.monotonic()
    tot = lrn.protocol()
    return {"t": (t0 + time.monotonic()) / 2, "tot": tot, "lcpu": lrn.cpu(), "gcpu": _self_cpu(),
            "gio": thread_cpu(os.getpid())["zmq_io"]}


def fan_in(cfg: dict, ks: list[int], curve: bool, seconds: float, warmup: float, work: str, prog: Progress,
           step: list[int]) -> dict[str, Any]:
    """One learner (CURVE ``curve``), one measurement per K; returns its rows and the per-actor check."""
    from protocol.auth import generate_keys

    keys = generate_keys(os.path.join(work, "keys")).path if curve else None
    spec, masks = run_spec(cfg)
    mode = f"CURVE {'on' if curve else 'off'}"
    note = f"fan-in {mode}: starting the learner ({cfg['model']['arch']} model)"
    lrn = start_learner(cfg, os.path.join(work, "learner"), keys, on_wait=lambda: prog.update(step[0], note))
    rows, sent, out = [], {}, {"curve": curve}
    try:
        cur = lrn.status()["current"]
        task = next(label for label in masks if label != cur["curriculum/task"])  # a task not trained now
        unroll = canned_unroll(spec, masks[task], cur["run_id"], task)
        out.update(task=task, trained_task=cur["curriculum/task"])
        for k in ks:
            base = lrn.protocol()["received"]
            actors = SyntheticActors(lrn.endpoints.trajectories, unroll, k, name=f"k{k}", security=lrn.actor).start()
            tag = f"K={k} CURVE {'on' if curve else 'off'}"
            t0 = time.monotonic()
            while time.monotonic() - t0 < warmup:
                time.sleep(0.25)
                prog.update(step[0], f"fan-in {tag}: warm-up, {actors.total:,} sent")
            a = _sample(lrn)
            sent0 = actors.total
            while time.monotonic() - a["t"] < seconds:  # the learner is asked only at the window's ends
                time.sleep(0.25)
                rate = (actors.total - sent0) / max(1e-9, time.monotonic() - a["t"])
                prog.update(step[0], f"fan-in {tag}: sending {rate:,.0f} unrolls/s, {actors.total:,} sent")
            b = _sample(lrn)
            in_flight = actors.total - (b["tot"]["received"] - base)  # > K x 12: both high-water marks were full
            actors.stop()
            want = base + actors.total
            after = drain(lrn, want, on_wait=lambda got, want=want, tag=tag: prog.update(
                step[0], f"fan-in {tag}: waiting for the last {want - got:,} unrolls"))
            dt = b["t"] - a["t"]
            # accepted: received and valid (every fate but rejected); all of them should be dropped_task
            rate = (b["tot"]["received"] - a["tot"]["received"] - b["tot"]["rejected"] + a["tot"]["rejected"]) / dt
            fates = {f: b["tot"][f] - a["tot"][f] for f in ("dropped_task", "batched", "rejected", "dropped_lag")}
            cpu_us = {g: (b["lcpu"][g] - a["lcpu"][g]) / max(1e-9, rate * dt) * 1e6 for g in a["lcpu"]}
            rows.append({"actors": k, "curve": curve, "window_s": round(dt, 2), "accepted_per_s": round(rate, 1),
                         "learner_cpu_us_per_unroll": {g: round(v, 1) for g, v in cpu_us.items()},
                         # with a core each for the I/O thread and the (GIL-bound) Python threads:
                         "cpu_ceiling_per_s": round(1e6 / max(cpu_us["zmq_io"], cpu_us["other"], 1e-9), 1),
                         "mb_per_s": round(rate * actors.unroll_bytes / 1e6, 1), "fates_in_window": fates,
                         "malformed_total": after["malformed"], "unroll_bytes": actors.unroll_bytes,
                         "in_flight_at_end": in_flight, "sent": actors.total, "counted": after["received"] - base,
                         "exact": after["received"] - base == actors.total,
                         "learner_cores": {g: round((b["lcpu"][g] - a["lcpu"][g]) / dt, 2) for g in a["lcpu"]},
                         "generator_cores": {"total": round((b["gcpu"] - a["gcpu"]) / dt, 2),
                                             "zmq_io": round((b["gio"] - a["gio"]) / dt, 2)}})
            sent.update({f"k{k}-{i}#1": n for i, n in enumerate(actors.sent)})
            r = rows[-1]
            print(f"  fan-in {tag}: {r['accepted_per_s']:,.0f} unrolls/s accepted, {r['mb_per_s']:,.0f} MB/s, "
                  f"learner {r['learner_cores']['total']} cores, generator {r['generator_cores']['total']} cores; "
                  f"fates in the window {fates}; sent {r['sent']:,}, counted {r['counted']:,}", flush=True)
            step[0] += 1
    finally:
        prog.update(step[0], f"fan-in {mode}: stopping the learner (it writes accounting.json)", force=True)
        acc = lrn.stop()
    senders = (acc or {}).get("senders", {})
    out["per_actor_exact"] = bool(acc) and all(senders.get(key, {}).get("received") == n for key, n in sent.items())
    out["accounting"] = {key: {f: senders.get(key, {}).get(f) for f in ("received", "dropped_task", "rejected")}
                         for key in list(sent)[:4]}  # a sample; the check above covers every actor
    out["rows"] = rows
    return out


def fan_out(cfg: dict, plan: list[tuple[str, int, bool]], repeats: int, work: str, prog: Progress,
            step: list[int]) -> dict[str, Any]:
    """Publish the run's parameters to each (kind, K, CURVE) of ``plan``, ``repeats`` times each."""
    from benchmarks.fanin_broadcast import (Publisher, SubscriberProcess, broadcast, learner_run, payload_bytes,
                                            wait_ready)
    from protocol.auth import generate_keys
    from protocol.endpoints import derive_endpoints, free_tcp_base

    print(f"  fan-out: building the {cfg['model']['arch']} model's run to publish its weights", flush=True)
    run = learner_run(cfg)
    msg = run.parameters_message()
    nbytes = payload_bytes(msg)
    n_params = sum(int(a.size) for a in msg.arrays.values())
    keys = generate_keys(os.path.join(work, "pub-keys")).path if any(c for _k, _n, c in plan) else None
    rows = []
    for kind, k, curve in plan:
        tag = f"{kind} K={k} CURVE {'on' if curve else 'off'}"
        endpoint = derive_endpoints(free_tcp_base()).parameters
        pub = Publisher(endpoint, keys if curve else None)
        subs = SubscriberProcess(endpoint, k, kind, nbytes // 2, keys if curve else None)
        try:
            prog.update(step[0], f"fan-out {tag}: connecting", force=True)
            ready_s = wait_ready(pub, subs)
            c0, s0 = thread_cpu(os.getpid()), thread_cpu(subs.proc.pid)
            rounds = []
            for r in range(repeats):
                note = f"fan-out {tag}: publish {r + 1}/{repeats}, {{}}/{k} subscribers have it"
                rounds.append(broadcast(pub, subs, run.parameters_message, on_wait=lambda done, note=note: prog.update(
                    step[0], note.format(done))))
                time.sleep(0.3)
            c1, s1 = thread_cpu(os.getpid()), thread_cpu(subs.proc.pid)
        finally:
            subs.stop()
            pub.close()
        lasts = [x["last_s"] for x in rounds if x["last_s"] is not None]
        last = statistics.median(lasts) if lasts else None
        firsts = [x["first_s"] for x in rounds if x["first_s"] is not None]
        rows.append({"kind": kind, "subscribers": k, "curve": curve, "connect_s": round(ready_s, 2),
                     "first_s": round(statistics.median(firsts), 3) if firsts else None,
                     "last_s": round(last, 3) if last else None, "rounds": rounds,
                     "full_bytes_every_subscriber": all(x["complete"] == k and x["bytes_each"] == [nbytes]
                                                        for x in rounds),
                     "aggregate_gb_per_s": round(k * nbytes / last / 1e9, 2) if last else None,
                     "publisher_cpu_s_per_publish": {g: round((c1[g] - c0[g]) / repeats, 2) for g in c0},
                     # what the publisher's one I/O thread could push with a core to itself
                     "io_cpu_ceiling_gb_per_s": round(k * nbytes * repeats / max(1e-9, c1["zmq_io"] - c0["zmq_io"])
                                                      / 1e9, 2),
                     "subscriber_cpu_s_per_publish": round((s1["total"] - s0["total"]) / repeats, 2)})
        print(f"  fan-out {tag}: last subscriber after {rows[-1]['last_s']} s "
              f"({rows[-1]['aggregate_gb_per_s']} GB/s), full bytes: {rows[-1]['full_bytes_every_subscriber']}",
              flush=True)
        step[0] += 1
    return {"parameters": n_params, "bytes_per_publish": nbytes, "rows": rows}


def actor_sps_per_core() -> tuple[float, str]:
    """The paper model's actor rate per CPU core (1 env: env step + batch-1 forward) from earlier results."""
    ms, tp = read_json(os.path.join(RESULTS, "model_speed.json")), read_json(os.path.join(RESULTS, "throughput.json"))
    try:
        fwd = next(r["forward"] for r in ms["rows"] if r["config"] == "minihack-paper-cnn" and r["variant"] == "dpnet"
                   and r["batch"] == 1)
        env = tp["presets"]["pixel84"]["env_only_sps_per_core"]
        return 1.0 / (1.0 / fwd + 1.0 / env), "model_speed.json (paper DPNet-CNN forward, batch 1) + throughput.json"
    except (TypeError, KeyError, StopIteration):
        return 27.5, "default (no model_speed.json/throughput.json)"


def figures(cfg: dict, fin: list[dict], fout: dict, gpu_sps: list[float], host_cores: int,
            per_core: float) -> dict[str, Any]:
    """Links, hosts fed and the K limits, from the measured rates and byte counts (see the module docstring)."""
    T, E = cfg["actors"]["unroll_length"], cfg["actors"]["envs_per_actor"]
    batch, lag_max = cfg["learner"]["batch_size"], cfg["learner"].get("max_policy_lag", 50)
    pub_every = cfg["learner"].get("publish_every", 1)
    nbytes = fout["bytes_per_publish"]
    links = {n: bits / 8 * TCP_EFFICIENCY for n, bits in LINKS.items()}
    cpu = {}  # what the publisher's one I/O thread can push with a core to itself (its CPU time per byte here)
    for name, pick in (("I/O thread plain", lambda r: not r["curve"]), ("I/O thread CURVE", lambda r: r["curve"])):
        got = [r["io_cpu_ceiling_gb_per_s"] * 1e9 for r in fout["rows"] if pick(r)]
        if got:
            cpu[name] = max(got)
    rates = {**links, **cpu}
    out: dict[str, Any] = {"tcp_efficiency": TCP_EFFICIENCY, "bytes_per_publish": nbytes, "rates_bytes_per_s": rates,
                           "seconds_per_broadcast": {str(k): {n: round(k * nbytes / bps, 3) for n, bps in rates.items()}
                                                     for k in (1, 16, 64, 256)}}
    unroll_bytes = next((f["rows"][0]["unroll_bytes"] for f in fin if f["rows"]), None)
    ingest = {("on" if f["curve"] else "off"): max(r["cpu_ceiling_per_s"] for r in f["rows"]) * T * E
              for f in fin if f["rows"]}
    host_sps = host_cores * per_core
    out["hosts"] = []
    for s in gpu_sps:
        period = batch * T / s  # seconds per update
        row: dict[str, Any] = {"gpu_samples_per_s": s, "update_period_s": round(period, 4), "fed": {}, "k_fits": {}}
        for lag in sorted({1, lag_max}):  # a broadcast may take `lag` publish periods
            budget = lag * pub_every * period
            row["k_fits"][f"lag {lag}"] = {dt: {n: int(budget * bps / (nbytes / div)) for n, bps in rates.items()}
                                          for dt, div in (("fp32", 1), ("fp16", 2))}
        budget = lag_max * pub_every * period
        for curve, cap in ingest.items():
            row["fed"][curve] = {}
            io = cpu.get(f"I/O thread {'CURVE' if curve == 'on' else 'plain'}", float("inf"))
            for link, bps in links.items():
                inbound = bps / (unroll_bytes / (T * E)) if unroll_bytes else float("inf")
                fed = min(s, cap, inbound)
                hosts = fed / host_sps
                subs = round(hosts * host_cores)
                fit = {dt: int(budget * min(bps, io) / (nbytes / div)) for dt, div in (("fp32", 1), ("fp16", 2))}
                shape = ("fp32 PUB/SUB" if subs <= fit["fp32"] else "fp16 or delta weights" if subs <= fit["fp16"]
                         else "a relay per host" if math.ceil(hosts) <= fit["fp32"]
                         else "a relay per host and fp16/deltas")
                row["fed"][curve][link] = {"hosts": round(hosts, 1), "limited_by": "gpu" if fed == s else "ingest"
                                           if fed == cap else "inbound link", "subscribers": subs,
                                           "k_fits_fp32": fit["fp32"], "broadcast": shape}
        out["hosts"].append(row)
    out["assumptions"] = {"gpu_samples_per_s": "ASSUMED, not measured", "host_cores": host_cores,
                          "actor_samples_per_s_per_core": round(per_core, 1), "samples_per_unroll": T * E,
                          "update": f"{batch} x {T} samples, publish_every {pub_every}, max_policy_lag {lag_max}",
                          "subscribers": "one SUB per actor process (one process of one env per core): "
                                         "K = hosts x cores; behind one relay per host K = hosts",
                          "k_fits": "largest K whose broadcast (K x bytes / rate) takes at most `lag` updates; "
                                    "hosts' k_fits_fp32 and broadcast: at max_policy_lag, the rate being the "
                                    "link's or the publisher I/O thread's CPU ceiling, whichever is lower",
                          "ingest": "the fan-in CPU ceiling (best K): the learner's receive path with its cores "
                                    "to itself, not the wall-clock rate of this shared 2-core machine"}
    return out


def print_report(data: dict) -> None:
    """The tables of :func:`main`'s results."""
    print("\nloopback only (one 2-core machine, no multi-host hardware); the learner does not train: the unrolls'"
          " task is not trained now (fate dropped_task); in flight: sent - received at the window's end;\n"
          "CPU ceiling: 1 / the larger CPU time per unroll of the learner's I/O thread and of its other threads")
    print(f"{'fan-in K':>9}{'CURVE':>7}{'accepted/s':>11}{'MB/s':>8}{'learner cores io/other':>24}"
          f"{'gen cores':>10}{'in flight':>10}{'exact':>7}{'CPU ceiling/s':>15}")
    for f in data.get("fan_in", []):
        for r in f["rows"]:
            lc = r["learner_cores"]
            print(f"{r['actors']:>9}{'on' if r['curve'] else 'off':>7}{r['accepted_per_s']:>11,.0f}"
                  f"{r['mb_per_s']:>8,.0f}{lc['zmq_io']:>12.2f} / {lc['other']:<9.2f}"
                  f"{r['generator_cores']['total']:>10.2f}{r['in_flight_at_end']:>10,}{r['exact']!s:>7}"
                  f"{r['cpu_ceiling_per_s']:>15,.0f}")
        print(f"  CURVE {'on' if f['curve'] else 'off'}: every actor's unrolls counted exactly: {f['per_actor_exact']}")
    fo = data.get("fan_out")
    if fo:
        print(f"\nfan-out: {fo['parameters']:,} parameters, {fo['bytes_per_publish'] / 1e6:,.1f} MB per publish")
        print(f"{'kind':>6}{'K':>5}{'CURVE':>7}{'first s':>9}{'last s':>9}{'GB/s':>7}{'pub io s':>9}{'full bytes':>11}"
              f"{'io CPU ceiling GB/s':>21}")
        for r in fo["rows"]:
            print(f"{r['kind']:>6}{r['subscribers']:>5}{'on' if r['curve'] else 'off':>7}{r['first_s'] or 0:>9.3f}"
                  f"{r['last_s'] or 0:>9.3f}{r['aggregate_gb_per_s'] or 0:>7.2f}"
                  f"{r['publisher_cpu_s_per_publish']['zmq_io']:>9.2f}{r['full_bytes_every_subscriber']!s:>11}"
                  f"{r['io_cpu_ceiling_gb_per_s']:>21.2f}")
    fig = data.get("figures")
    if not fig:
        return
    print("\nseconds per broadcast (K x bytes / rate; I/O thread: the publisher's one libzmq I/O thread with a core"
          " to itself, from its CPU time here):")
    for k, row in fig["seconds_per_broadcast"].items():
        print(f"  K={k:>3}: " + ", ".join(f"{n} {v:,.2f}" for n, v in row.items()))
    a = fig["assumptions"]
    print(f"\nactor hosts one GPU learner can feed (a host: {a['host_cores']} cores x "
          f"{a['actor_samples_per_s_per_core']} samples/s; GPU samples/s ASSUMED; {a['update']});\n"
          "  K = subscribers, and the broadcast shape that K needs to take at most max_policy_lag updates:")
    for row in fig["hosts"]:
        print(f"  GPU {row['gpu_samples_per_s']:,.0f} samples/s (an update every {row['update_period_s']} s):")
        for curve, by_link in row["fed"].items():
            print(f"    CURVE {curve}: " + "; ".join(f"{link} {v['hosts']} hosts ({v['limited_by']}), "
                                                  f"K={v['subscribers']} (fits {v['k_fits_fp32']}) -> "
                                                  f"{v['broadcast']}"
                                                  for link, v in by_link.items()))
        for lag, by_dtype in row["k_fits"].items():
            print(f"    K that fits, {lag}: " + "; ".join(f"{dt} " + ", ".join(f"{n} {v}" for n, v in ks.items())
                                                      for dt, ks in by_dtype.items()))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--actors", type=int, nargs="+", default=[1, 4, 16, 64], help="synthetic actor counts K")
    ap.add_argument("--seconds", type=float, default=10.0, help="measurement window per K")
    ap.add_argument("--warmup", type=float, default=3.0, help="seconds of sending before each window")
    ap.add_argument("--subscribers", type=int, nargs="+", default=[16, 64, 256], help="raw subscriber counts K")
    ap.add_argument("--zmq-subscribers", type=int, default=16, help="actor-style SUB sockets (plain and CURVE)")
    ap.add_argument("--repeats", type=int, default=3, help="publishes per subscriber count (median reported)")
    ap.add_argument("--gpu-samples-per-s", type=float, nargs="+", default=[2000, 5000, 20000],
                    help="ASSUMED training rates of a GPU learner (not measured here)")
    ap.add_argument("--host-cores", type=int, default=32, help="cores (actor processes) per actor host")
    ap.add_argument("--actor-sps-per-core", type=float, default=None, help="default: from earlier results")
    ap.add_argument("--skip-fanin", action="store_true")
    ap.add_argument("--skip-fanout", action="store_true")
    ap.add_argument("--quick", action="store_true", help="~30 s smoke run: K 1 and 4, 2 s windows, small learner "
                                                          "model, 16 raw and 4 zmq subscribers, one publish each")
    ap.add_argument("--name", default=None, help="results file name (default fanin, fanin-quick with --quick)")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    if args.quick:
        args.actors, args.seconds, args.warmup = [1, 4], 2.0, 1.0
        args.subscribers, args.zmq_subscribers, args.repeats = [16], 4, 1
    interrupt_on_sigterm()
    cfg = learner_config(small_model=args.quick)
    with open("/proc/loadavg", encoding="utf-8") as f:
        data: dict[str, Any] = {"loopback_only": True, "learner_trains": False, "load_before": f.read().split()[:3],
                                "settings": {k: v for k, v in vars(args).items()}, "learner_model": cfg["model"]}
    plan_out = [("raw", k, False) for k in args.subscribers]
    if args.zmq_subscribers:
        plan_out += [("zmq", args.zmq_subscribers, False), ("zmq", args.zmq_subscribers, True)]
    steps = (0 if args.skip_fanin else 2 * len(args.actors)) + (0 if args.skip_fanout else len(plan_out))
    prog, step = Progress("fanin", steps, every_s=3.0), [0]
    work = tempfile.mkdtemp(prefix="fanin-", dir=bench_dir())
    if not args.skip_fanin:
        data["fan_in"] = [fan_in(cfg, args.actors, curve, args.seconds, args.warmup, os.path.join(work, f"in-{curve}"),
                                 prog, step) for curve in (False, True)]
    if not args.skip_fanout:
        data["fan_out"] = fan_out(learner_config(), plan_out, args.repeats, work, prog, step)  # always the 58M model
        per_core, source = (args.actor_sps_per_core, "--actor-sps-per-core") if args.actor_sps_per_core else \
            actor_sps_per_core()
        data["figures"] = figures(cfg, data.get("fan_in", []), data["fan_out"], args.gpu_samples_per_s,
                                  args.host_cores, per_core)
        data["figures"]["assumptions"]["actor_rate_source"] = source
    with open("/proc/loadavg", encoding="utf-8") as f:
        data["load_after"] = f.read().split()[:3]
    path = save_results(args.name or ("fanin-quick" if args.quick else "fanin"), data)
    print_report(data)
    print(f"\nload average before {data['load_before']}, after {data['load_after']}; wrote {path}")
    ok = all(f["per_actor_exact"] and all(r["exact"] for r in f["rows"]) for f in data.get("fan_in", [])) and all(
        r["full_bytes_every_subscriber"] for r in data.get("fan_out", {}).get("rows", []))
    return 0 if ok else 1


if __name__ == "__main__":
    run_main(main)
