"""`dpnet run --backend ray` against the local supervisor (issue 15 benchmark).

1. The same run (the default config, ``curricula/minihack-room-quick.yaml``: 2 actors x 16 envs) for
   ``--seconds`` through the supervisor and through ``--backend ray`` (a local Ray started by the
   driver): steady SPS of each (env steps between the first metrics record with steps and the last,
   over their time span), their ratio, and the start-up time: launch to the first trained step, and
   for Ray the driver's own figure (``ray.init`` + learner + actors placed, ``RUN_DIR/ray.json``).
2. SPS with 1, 2 and 4 actor processes under Ray on a local cluster of a head (1 CPU: the learner)
   and two worker nodes (2 CPUs each: the actors), in a loopback-only network namespace (root and
   ``unshare -n``), ``--scale-seconds`` each.

Prints a table and writes benchmarks/results/ray_speed.json.

    python benchmarks/ray_speed.py [--seconds 180] [--scale-seconds 60] [--actors 1 2 4] [--repeats 1]
        [--skip-compare | --skip-cluster] [--out ray_speed]
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import ROOT, bench_dir, read_json, run_dpnet, save_results, scaled_config  # noqa: E402

CONFIG = os.path.join(ROOT, "curricula", "minihack-room-quick.yaml")


def _measure(res: dict) -> dict:
    """Steady SPS and start-up of one :func:`run_dpnet` result."""
    recs = [m for m in res["metrics"] if m.get("step", 0) > 0 and "time" in m]
    out = {"returncode": res["returncode"], "wall_s": round(res["wall_s"], 1), "env_steps": 0, "sps": None,
           "first_step_s": None}
    if len(recs) >= 2:
        a, b = recs[0], recs[-1]
        out.update(env_steps=b["step"], sps=round((b["step"] - a["step"]) / max(1e-9, b["time"] - a["time"]), 1),
                   first_step_s=round(a["time"] - res["launched"], 1))
    ray_json = read_json(os.path.join(res["run_dir"], "ray.json"))
    if ray_json:
        out["ray_startup_s"] = ray_json.get("startup_s")
        out["actor_nodes"] = sorted({a["node_ids"][0][:8] for a in ray_json.get("actors", {}).values()
                                     if a.get("node_ids")})
    return out


def _run(tag: str, seconds: float, extra: tuple[str, ...], actors: int | None = None) -> dict:
    cfg = scaled_config(CONFIG, None, {"learner.log_every_s": 5})
    if actors is not None:
        cfg["actors"]["count"] = actors
    run_dir = os.path.join(bench_dir(), "ray_speed", f"{tag}-{time.strftime('%H%M%S')}")
    print(f"  {tag}: {seconds:.0f} s ...", flush=True)
    res = run_dpnet(cfg, run_dir, seconds, extra_args=extra, progress=False)
    out = _measure(res)
    print(f"  {tag}: {out}", flush=True)
    return out


def _median(xs: list) -> float | None:
    xs = sorted(x for x in xs if x is not None)
    if not xs:
        return None
    mid = len(xs) // 2
    return xs[mid] if len(xs) % 2 else round((xs[mid - 1] + xs[mid]) / 2, 2)


def cluster_part(seconds: float, counts: list[int]) -> dict:
    """Inside the network namespace: the head + two workers cluster, one run per actor count."""
    import ray  # noqa: F401  (fail early without Ray)
    from ray.cluster_utils import Cluster

    t0 = time.monotonic()
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    workers = [cluster.add_node(num_cpus=2) for _ in range(2)]
    cluster.wait_for_nodes()
    out = {"cluster_start_s": round(time.monotonic() - t0, 1), "workers": [w.node_id[:8] for w in workers], "runs": {}}
    try:
        for n in counts:
            out["runs"][str(n)] = _run(f"cluster-{n}", seconds, ("--backend", "ray", "--ray-address", cluster.address), n)
    finally:
        cluster.shutdown()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=180.0, help="length of the supervisor and local-Ray runs")
    ap.add_argument("--scale-seconds", type=float, default=60.0, help="length of each cluster run")
    ap.add_argument("--actors", type=int, nargs="+", default=[1, 2, 4], help="actor counts on the cluster")
    ap.add_argument("--repeats", type=int, default=1, help="supervisor/Ray pairs, alternating (medians reported)")
    ap.add_argument("--skip-compare", action="store_true", help="only the cluster part")
    ap.add_argument("--skip-cluster", action="store_true", help="only the supervisor / local-Ray pairs")
    ap.add_argument("--out", default="ray_speed", help="results file name under benchmarks/results (no .json)")
    ap.add_argument("--cluster-part", default=None, help=argparse.SUPPRESS)  # inside unshare: write JSON here
    args = ap.parse_args()
    if args.cluster_part:
        with open(args.cluster_part, "w", encoding="utf-8") as f:
            json.dump(cluster_part(args.scale_seconds, args.actors), f)
        return 0

    with open("/proc/loadavg", encoding="utf-8") as f:
        load = f.read().split()[:3]
    data: dict = {"config": os.path.relpath(CONFIG, ROOT), "seconds": args.seconds,
                  "scale_seconds": args.scale_seconds, "load_before": load}
    if not args.skip_compare:
        print("supervisor vs --backend ray (local Ray), alternating:", flush=True)
        pairs = [(_run("supervisor", args.seconds, ()), _run("ray-local", args.seconds, ("--backend", "ray")))
                 for _ in range(args.repeats)]
        data["pairs"] = [{"supervisor": a, "ray_local": b} for a, b in pairs]
        sups, rays = [a["sps"] for a, _ in pairs if a["sps"]], [b["sps"] for _, b in pairs if b["sps"]]
        data["supervisor"] = {"sps": _median(sups), "first_step_s": _median([a["first_step_s"] for a, _ in pairs
                                                                            if a["first_step_s"]])}
        data["ray_local"] = {"sps": _median(rays), "first_step_s": _median([b["first_step_s"] for _, b in pairs
                                                                           if b["first_step_s"]]),
                             "ray_startup_s": _median([b.get("ray_startup_s") for _, b in pairs if b.get("ray_startup_s")])}
        if sups and rays:
            data["sps_ratio_ray_over_supervisor"] = round(_median(rays) / _median(sups), 3)
    if args.skip_cluster:
        data["cluster"] = {"skipped": "--skip-cluster"}
    elif os.geteuid() == 0 and shutil.which("unshare"):
        print("local cluster (head 1 CPU + two workers x 2 CPUs, loopback namespace):", flush=True)
        part = os.path.join(bench_dir(), "ray_speed", "cluster.json")
        os.makedirs(os.path.dirname(part), exist_ok=True)
        cmd = (f"ip link set lo up && exec {sys.executable} {os.path.abspath(__file__)} --cluster-part {part} "
               f"--scale-seconds {args.scale_seconds} --actors {' '.join(map(str, args.actors))}")
        p = subprocess.run(["unshare", "-n", "sh", "-c", cmd], cwd=ROOT)
        data["cluster"] = read_json(part) if p.returncode == 0 else {"error": f"exit {p.returncode}"}
    else:
        data["cluster"] = {"skipped": "needs root and unshare -n"}
    with open("/proc/loadavg", encoding="utf-8") as f:
        data["load_after"] = f.read().split()[:3]
    path = save_results(args.out, data)

    print(f"\n{'run':<24}{'SPS':>9}{'first step s':>14}{'Ray start-up s':>16}")
    rows = [(f"{k} #{i + 1}", r) for i, p in enumerate(data.get("pairs", [])) for k, r in
            (("supervisor", p["supervisor"]), ("ray (local)", p["ray_local"]))]
    rows += [("supervisor median", data.get("supervisor")), ("ray (local) median", data.get("ray_local"))]
    rows += [(f"ray cluster, {n} actors", r) for n, r in data.get("cluster", {}).get("runs", {}).items()]
    for name, r in rows:
        if r:
            print(f"{name:<24}{r['sps'] or 0:>9.0f}{r['first_step_s'] or 0:>14.1f}{r.get('ray_startup_s') or 0:>16.1f}")
    if "sps_ratio_ray_over_supervisor" in data:
        print(f"SPS ratio ray / supervisor: {data['sps_ratio_ray_over_supervisor']}")
    print(f"load average before {load}, after {data['load_after']}; wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
