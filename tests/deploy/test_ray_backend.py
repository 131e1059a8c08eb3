"""`dpnet run --backend ray` on a local three-node Ray cluster (a head and two workers, loopback only).

Ray advertises the machine's interface address by default; the scenario therefore runs in a network
namespace with only loopback up (``unshare -n``, needs root), where every node is 127.0.0.1. The test
re-runs this file as a script there (:func:`scenario`), which writes what it saw to a JSON file, and
checks that here:

1. a short run trains to completion with the learner on the head and actors on both workers; one
   actor's dpnet process is SIGKILLed (its host exits, Ray restarts it) and another actor's Ray worker
   is SIGKILLed (its actor gets SIGTERM, Ray restarts the host): both come back as new incarnations,
   and per incarnation ``received == sum of fates`` in accounting.json; ``dpnet actors scale 3`` then
   ``2`` adds and removes an actor of the running run;
2. a second run gets SIGINT at its driver: it checkpoints, exits 0 and leaves no Ray actor and no
   dpnet or Ray actor process behind.

Needs ``pip install -e ".[test,ray]"`` (CI installs it); skipped without Ray or without root/unshare.
About 65 s on two busy cores (a three-node cluster starts in about 10 s there).
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.timeout(420)]

ROOT = Path(__file__).resolve().parents[2]
CONFIG = {"name": "onray", "seed": 5, "actors": 2,
          "learner": {"batch_size": 8, "max_policy_lag": 3, "log_every_s": 2, "checkpoint_every_s": 5}}
# the budget of each run; the test writes TMP/NAME.yaml for the scenario. The first run must outlast the restarts
# and the scale-up and -down (about 12 s in on a fast host, where 40,000 steps once ended first)
STEPS = {"run": 120_000, "stop": 10_000_000}
HOST_CLASSES = ("ray::ActorHost", "ray::LearnerHost", "ray::RunController")


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def _wait_for(pred, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        val = pred()
        if val:
            return val
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


def _updates(run_dir: Path) -> int:
    try:
        lines = (run_dir / "metrics.jsonl").read_text().splitlines()
    except FileNotFoundError:
        return 0
    return max([json.loads(l).get("perf/updates", 0) for l in lines if l.strip()] or [0])


def _processes(*needles: str) -> list[str]:
    out = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                cmd = f.read().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if any(n in cmd for n in needles) and str(os.getpid()) != pid:
            out.append(f"{pid} {cmd[:160]}")
    return out


def _dpnet(tmp: Path, name: str, address: str) -> tuple[subprocess.Popen, Path]:
    cfg = tmp / f"{name}.yaml"
    run_dir = tmp / name
    log = open(tmp / f"{name}.out", "w")
    p = subprocess.Popen([sys.executable, "-m", "deploy.cli", "run", str(cfg), "--backend", "ray", "--ray-address",
                          address, "--run-dir", str(run_dir)], stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
    return p, run_dir


def _scale(n: int, address: str) -> str:
    p = subprocess.run([sys.executable, "-m", "deploy.cli", "actors", "scale", str(n), "--ray-address", address],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert p.returncode == 0, p.stdout + p.stderr[-2000:]
    return p.stdout


def scenario(tmp: Path) -> None:
    """The body, in the network namespace: writes ``tmp/facts.json``."""
    import ray
    from ray.cluster_utils import Cluster

    facts: dict = {}
    drivers: list[subprocess.Popen] = []
    t0 = time.monotonic()
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    workers = [cluster.add_node(num_cpus=2) for _ in range(2)]
    cluster.wait_for_nodes()
    facts.update(cluster_s=time.monotonic() - t0, head=cluster.head_node.node_id,
                 workers=[w.node_id for w in workers])
    try:
        # 1. a run to the end, with two restarts and a scale-up and -down
        t1 = time.monotonic()
        p, run_dir = _dpnet(tmp, "run", cluster.address)
        drivers.append(p)
        rec = run_dir / "ray.json"
        _wait_for(lambda: all(a["pids"] and a["state"] == "running"
                              for a in ((_read_json(rec) or {}).get("actors") or {"-": {"pids": []}}).values()),
                  120, "two running actors")
        facts["startup_s"] = (_read_json(rec) or {}).get("startup_s")
        _wait_for(lambda: _updates(run_dir) >= 10, 120, "10 updates")
        first = _read_json(rec)
        facts["first"] = first
        os.kill(first["actors"]["actor-0"]["child_pids"][-1], signal.SIGKILL)  # the dpnet actor process
        os.kill(first["actors"]["actor-1"]["pids"][-1], signal.SIGKILL)  # the Ray worker hosting actor-1
        _wait_for(lambda: all((_read_json(rec) or first)["actors"][a].get("restarts", 0) >= 1
                              and (_read_json(rec) or first)["actors"][a]["state"] == "running"
                              for a in ("actor-0", "actor-1")), 90, "both actors restarted by Ray")
        facts["scale_up"] = _scale(3, cluster.address)
        _wait_for(lambda: ((_read_json(rec) or {}).get("actors", {}).get("actor-2") or {}).get("state") == "running",
                  60, "actor-2 running")
        _wait_for(lambda: "actor actor-2 joined" in (tmp / "run.out").read_text(), 60, "actor-2 to join")
        time.sleep(3)  # it sends some unrolls
        facts["scale_down"] = _scale(2, cluster.address)
        facts["rc"] = p.wait(timeout=240)
        facts["run_s"] = time.monotonic() - t1
        facts["ray_json"] = _read_json(rec)
        facts["summary"] = _read_json(run_dir / "summary.json")
        facts["accounting"] = _read_json(run_dir / "accounting.json")
        facts["out"] = (tmp / "run.out").read_text()[-6000:]
        facts["left_after_run"] = _processes(*HOST_CLASSES, str(run_dir), "--connect " + first["learner"]["address"])

        # 2. Ctrl-C at the driver
        p, run_dir = _dpnet(tmp, "stop", cluster.address)
        drivers.append(p)
        _wait_for(lambda: _updates(run_dir) >= 5, 120, "5 updates of the second run")
        p.send_signal(signal.SIGINT)
        facts["stop_rc"] = p.wait(timeout=120)
        facts["stop_summary"] = _read_json(run_dir / "summary.json")
        facts["stop_checkpoint"] = (run_dir / "checkpoints" / "latest.pt").exists()
        facts["stop_out"] = (tmp / "stop.out").read_text()[-3000:]
        time.sleep(1.0)
        address = (_read_json(run_dir / "ray.json") or {}).get("learner", {}).get("address", "?")
        facts["left_after_stop"] = _processes(*HOST_CLASSES, str(run_dir), "--connect " + address)
        ray.init(address=cluster.address, log_to_driver=False)
        from ray._private.state import actors as actor_table  # the GCS actor table

        facts["ray_actors_alive"] = [a.get("ActorClassName", "?") for a in actor_table().values()
                                     if a.get("State") != "DEAD"]
        facts["named"] = ray.util.list_named_actors(all_namespaces=True)
        ray.shutdown()
    finally:
        for d in drivers:
            if d.poll() is None:
                d.kill()
                d.wait()
        (tmp / "facts.json").write_text(json.dumps(facts, indent=1, default=str))
        cluster.shutdown()


def test_flags_parse_without_ray() -> None:
    from deploy.cli import build_parser

    args = build_parser().parse_args(["run", "x.yaml", "--backend", "ray", "--ray-address", "10.0.0.1:6379"])
    assert (args.backend, args.ray_address) == ("ray", "10.0.0.1:6379")
    assert build_parser().parse_args(["run"]).backend == "local"
    args = build_parser().parse_args(["actors", "scale", "3", "--run", "ab12cd"])
    assert (args.actors_command, args.n, args.run, args.ray_address) == ("scale", 3, "ab12cd", "auto")


def test_learner_lines_are_handed_out_once_each() -> None:
    from deploy import ray_hosts
    from deploy.ray_hosts import LearnerHost

    host = LearnerHost()
    host.lines = ray_hosts.deque(maxlen=3)
    assert host.lines_since(0) == (0, [])
    for i in range(2):
        host.lines.append(f"l{i}")
        host.count += 1
    cursor, got = host.lines_since(0)
    assert (cursor, got) == (2, ["l0", "l1"]) and host.lines_since(cursor) == (2, [])
    for i in range(2, 7):  # more than are kept: the oldest are gone, the newest come once
        host.lines.append(f"l{i}")
        host.count += 1
    assert host.lines_since(cursor) == (7, ["l4", "l5", "l6"])


def _can_unshare() -> bool:
    if os.geteuid() != 0 or not shutil.which("unshare") or not shutil.which("ip"):
        return False
    return subprocess.run(["unshare", "-n", "true"], capture_output=True).returncode == 0


@pytest.mark.skipif(not _can_unshare(), reason="needs root and unshare -n (a loopback-only network namespace)")
def test_run_on_a_local_ray_cluster(tmp_path: Path, tiny_config) -> None:
    pytest.importorskip("ray")
    from learner.transport.accounting import FATES

    for name, steps in STEPS.items():
        (tmp_path / f"{name}.yaml").write_text(tiny_config(steps_per_task=steps, **CONFIG))

    cmd = f"ip link set lo up && exec {sys.executable} {Path(__file__).resolve()} {tmp_path}"
    p = subprocess.run(["unshare", "-n", "sh", "-c", cmd], capture_output=True, text=True, timeout=400, cwd=ROOT)
    facts = _read_json(tmp_path / "facts.json") or {}
    assert p.returncode == 0, (p.stdout[-3000:], p.stderr[-5000:], {k: facts.get(k) for k in ("out", "stop_out")})

    # 1. trained to the end, learner on the head, actors on both workers
    assert facts["rc"] == 0, facts["out"]
    assert facts["summary"]["state"] == "finished" and facts["summary"]["env_steps"] >= STEPS["run"]
    assert "SPS" in facts["out"] and "ETA" in facts["out"]  # the learner's progress line, streamed
    first, final = facts["first"], facts["ray_json"]
    assert first["learner"]["node_id"] == facts["head"]
    assert {a["node_ids"][0] for a in first["actors"].values()} == set(facts["workers"])
    for a in ("actor-0", "actor-1"):
        assert final["actors"][a]["restarts"] >= 1, final["actors"][a]
        assert len(set(final["actors"][a]["pids"])) >= 2  # a new Ray worker process
    assert final["actors"]["actor-2"]["state"] == "stopped"  # scaled up, then down
    assert '"started": ["actor-2"]' in facts["scale_up"] and '"stopped": ["actor-2"]' in facts["scale_down"]
    senders = facts["accounting"]["senders"]
    for key in ("actor-0#1", "actor-1#1", "actor-2#0"):  # the restarted incarnations count on their own
        assert key in senders, sorted(senders)
    # a first incarnation killed 10 updates in may not have sent an unroll yet on a loaded machine (CI saw
    # actor-1#0 missing once): at least one of them did, under its own key, apart from its successor
    assert {"actor-0#0", "actor-1#0"} & set(senders), sorted(senders)
    for key, s in senders.items():
        assert s["received"] == sum(s[f] for f in FATES), (key, s)
        assert s["rejected"] == 0, (key, s)
    assert facts["accounting"]["malformed"] == 0
    assert facts["left_after_run"] == []

    # 2. Ctrl-C: a clean stop, nothing left on the cluster
    assert facts["stop_rc"] == 0, facts["stop_out"]
    assert facts["stop_summary"]["state"] == "stopped" and facts["stop_checkpoint"]
    assert facts["left_after_stop"] == []
    assert facts["ray_actors_alive"] == [] and facts["named"] == []
    print(f"cluster {facts['cluster_s']:.1f} s, Ray start-up {facts['startup_s']} s, run {facts['run_s']:.1f} s")


if __name__ == "__main__":
    scenario(Path(sys.argv[1]))
