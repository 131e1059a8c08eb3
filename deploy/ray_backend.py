"""`dpnet run --backend ray`: the learner and the actors as Ray actors (``pip install "dpnet[ray]"``).

Ray places processes and restarts them; the data plane stays dpnet's own (ZeroMQ, CURVE). The driver
(this module, in the ``dpnet run`` process):

1. joins the cluster at ``--ray-address`` as it is (``ray.init(address=...)``), or starts a local Ray
   with ``max(cores, actors + 1)`` CPUs; namespace ``dpnet``;
2. starts a :class:`~deploy.ray_hosts.LearnerHost`: one GPU when the cluster has one (and the device is
   not ``cpu``), else one CPU on the driver's node where it fits (soft affinity; ``--resume``: hard, the
   run directory is there). It makes the run directory and the run's CURVE keys on its node and binds
   the learner to ``tcp://<its node IP>:<free port>``;
3. starts a :class:`RunController`, the named actor ``dpnet-run-<id>`` that owns the actor hosts
   (one CPU each, spread over the nodes, ``max_restarts = actors.restart_limit``); it hands each the
   learner's address and the actor key pair as bytes; ``dpnet actors scale N`` calls its ``scale``;
4. prints the learner's output (the progress line), writes ``RUN_DIR/ray.json`` (every host's node and
   pids, restarts) every second, forwards Ctrl-C / SIGTERM to the learner as SIGINT (checkpoint,
   SHUTDOWN to the actors), and at the end stops every actor host and the learner host and kills the
   controller: no Ray actor is left. A local Ray is shut down with it. The controller is not detached,
   so even a driver killed outright takes its Ray actors with it (Ray ends a job's actors with the job).
"""
from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
import time
from typing import Optional

log = logging.getLogger("dpnet.ray")
NAMESPACE = "dpnet"
PREFIX = "dpnet-run-"
# The driver's poll of the learner (exit code, log lines, ray.json) costs a few Ray calls each time; once a
# second keeps that overhead small on a busy host (Ray's own processes took about 0.09 of a core during a
# measured run, part of it these calls).
POLL_S = 1.0


def _import_ray():
    try:
        import ray
    except ImportError:
        raise RuntimeError('--backend ray needs Ray: pip install "dpnet[ray]"') from None
    return ray


class RunController:
    """Owns the actor hosts of one run (a Ray actor named ``dpnet-run-<id>``)."""

    def __init__(self, run_id: str, address: str, key_files: dict, envs: Optional[int], threads: int,
                 max_restarts: int) -> None:
        self.run_id, self.address, self.key_files = run_id, address, key_files
        self.envs, self.threads, self.max_restarts = envs, threads, max_restarts
        self.hosts: dict = {}  # name -> handle
        self.records: dict = {}  # name -> {"pids", "child_pids", "node_ids", "state"}
        self.target = 0
        self._lock = threading.RLock()

    def learner_address(self) -> str:
        return self.address

    def scale(self, n: int) -> dict:
        """Run ``n`` actors: start ``actor-i`` for the missing i < n, stop those with i >= n."""
        import ray

        from deploy.ray_hosts import ActorHost

        if n < 0:
            raise ValueError("the number of actors must be >= 0")
        with self._lock:
            self.target = n
            want = {f"actor-{i}" for i in range(n)}
            gone = [name for name in self.hosts if name not in want]
            host_cls = ray.remote(ActorHost)
            new = sorted(want - set(self.hosts), key=lambda s: int(s.split("-")[1]))
            for name in new:
                self.hosts[name] = host_cls.options(num_cpus=1, max_restarts=self.max_restarts,
                                                    scheduling_strategy="SPREAD").remote(
                    self.run_id, name, self.address, self.key_files, self.envs, self.threads)
                self.records.setdefault(name, {"pids": [], "child_pids": [], "node_ids": []})["state"] = "starting"
            handles = {name: self.hosts.pop(name) for name in gone}
        self._stop(handles)
        out = {"actors": n, "started": new, "stopped": sorted(gone)}
        cpus = ray.cluster_resources().get("CPU", 0)
        if new and cpus < n + 1:
            out["warning"] = (f"the cluster has {cpus:g} CPUs for the learner and {n} actors (one CPU each): "
                              "the rest wait until CPUs free up or nodes join")
        return out

    def _stop(self, handles: dict, timeout_s: float = 15.0) -> None:
        import ray

        with self._lock:  # a host never seen running may still wait for a CPU: just kill it
            seen = [h for name, h in handles.items() if self.records.get(name, {}).get("pids")]
        refs = [h.stop.remote() for h in seen]
        if refs:
            ray.wait(refs, num_returns=len(refs), timeout=timeout_s)
        for name, h in handles.items():
            ray.kill(h, no_restart=True)
            with self._lock:
                if name in self.records:
                    self.records[name]["state"] = "stopped"

    def refresh(self, timeout_s: float = 1.0) -> dict:
        """Ask every host where it runs; a new host pid is a restart. Returns the records."""
        import ray

        with self._lock:
            hosts = dict(self.hosts)
        refs = {h.info.remote(): name for name, h in hosts.items()}
        ready, _ = ray.wait(list(refs), num_returns=len(refs), timeout=timeout_s) if refs else ([], [])
        for ref in ready:
            name = refs[ref]
            try:
                info = ray.get(ref)
            except Exception:  # restarting (or out of restarts): the next refresh sees the new host
                with self._lock:
                    self.records[name]["state"] = "restarting"
                continue
            with self._lock:
                r = self.records[name]
                if not r["pids"] or r["pids"][-1] != info["pid"]:
                    r["pids"].append(info["pid"])
                    r["child_pids"].append(info["child_pid"])
                    r["node_ids"].append(info["node_id"])
                r["child_pids"][-1] = info["child_pid"]
                r["state"] = "running" if info["rc"] is None else f"exited {info['rc']}"
                r["restarts"] = len(r["pids"]) - 1
        with self._lock:
            return {"target": self.target, "actors": {k: dict(v) for k, v in self.records.items()}}

    def wait_exited(self, timeout_s: float) -> bool:
        """Wait until every actor has exited on its own (the learner said SHUTDOWN)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            recs = self.refresh()["actors"]
            if all(r["state"] != "running" for name, r in recs.items() if name in self.hosts):
                return True
            time.sleep(0.3)
        return False

    def stop(self) -> None:
        """Stop every actor host (SIGTERM to its actor, then the host itself)."""
        with self._lock:
            handles, self.hosts = dict(self.hosts), {}
        self._stop(handles)


def _learner_options(ray, device: str, pin: bool) -> dict:
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    gpus = ray.cluster_resources().get("GPU", 0)
    if gpus >= 1 and device != "cpu":
        return {"num_cpus": 1, "num_gpus": 1}
    if device.startswith("cuda"):
        log.warning("learner device %s, but the Ray cluster has no GPU", device)
    here = ray.get_runtime_context().get_node_id()
    return {"num_cpus": 1, "scheduling_strategy": NodeAffinitySchedulingStrategy(here, soft=not pin)}


def _init_ray(ray, address: Optional[str], n: int) -> None:
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)  # a local Ray's daemons inherit it: Ctrl-C is ours
    try:
        if address:
            ray.init(address=address, namespace=NAMESPACE, log_to_driver=False)
        else:
            ray.init(num_cpus=max(os.cpu_count() or 1, n + 1), namespace=NAMESPACE, include_dashboard=False,
                     log_to_driver=False)
    finally:
        signal.signal(signal.SIGINT, old)


class _Stop:
    def __init__(self) -> None:
        self.requested = 0

    def __call__(self, signum: int, _frame: object) -> None:
        self.requested += 1
        if self.requested == 1:
            log.info("received %s: stopping the run (checkpoint, then exit)", signal.Signals(signum).name)
        else:
            raise KeyboardInterrupt  # a second one: tear down now


def run_on_ray(args: argparse.Namespace, cfg, config_text: Optional[str], run_dir: Optional[str], run_id: str) -> int:
    """The driver of ``dpnet run --backend ray`` (see the module docstring); returns the learner's exit code."""
    ray = _import_ray()
    n = cfg.actors.count if args.actors is None else args.actors
    t0 = time.monotonic()
    stop = _Stop()
    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    learner = controller = None
    code = 1
    try:
        _init_ray(ray, args.ray_address, n)
        cpus = ray.cluster_resources().get("CPU", 0)
        if cpus < n + 1:
            log.warning("the Ray cluster has %g CPUs; the learner and %d actors ask for %d", cpus, n, n + 1)
        device = args.device or cfg.learner.device
        opts = _learner_options(ray, device, pin=bool(args.resume))
        from deploy.ray_hosts import LearnerHost

        learner = ray.remote(LearnerHost).options(max_restarts=0, **opts).remote()
        runs_root = os.path.abspath(args.runs_root)
        info = ray.get(learner.start.remote(config_text, run_dir and os.path.abspath(run_dir), runs_root, cfg.name,
                                            run_id, device, cfg.learner.threads, bool(args.resume), not args.insecure))
        run_dir = info["run_dir"]
        if not info["bound"]:
            _drain(ray, learner, 0)
            log.error("the learner did not start (exit %s)", ray.get(learner.poll.remote()))
            return 1
        name = PREFIX + run_id
        controller = ray.remote(RunController).options(
            name=name, num_cpus=0, max_concurrency=8, scheduling_strategy=opts.get("scheduling_strategy")).remote(
            run_id, info["address"], info["keys"], args.envs, cfg.actors.threads, cfg.actors.restart_limit)
        ray.get(controller.scale.remote(n))
        log.info("on Ray: run directory %s on node %s; learner at %s (%s); %d actors; controller %s "
                 "(dpnet actors scale N --run %s); started in %.1f s", run_dir, info["ip"], info["address"],
                 "GPU" if opts.get("num_gpus") else "CPU", n, name, run_id, time.monotonic() - t0)
        record = {"backend": "ray", "ray_address": args.ray_address, "controller": name, "namespace": NAMESPACE,
                  "startup_s": round(time.monotonic() - t0, 3),
                  "learner": {k: info[k] for k in ("node_id", "ip", "pid", "child_pid", "address")}}
        cursor, forwarded, last = 0, 0.0, 0.0
        while True:
            code = ray.get(learner.poll.remote())
            cursor = _drain(ray, learner, cursor)
            if code is not None:
                break
            if stop.requested and not forwarded:
                learner.interrupt.remote()
                forwarded = time.monotonic()
            if forwarded and time.monotonic() - forwarded > 120:
                log.error("the learner did not stop within 120 s of the interrupt: stopping it")
                ray.get(learner.stop.remote(5.0))
            if time.monotonic() - last >= 1.0:
                last = time.monotonic()
                learner.write_json.remote("ray.json", {**record, **ray.get(controller.refresh.remote())})
            time.sleep(POLL_S)
        ray.get(controller.wait_exited.remote(10.0))
        learner.write_json.remote("ray.json", {**record, **ray.get(controller.refresh.remote()), "learner_exit": code})
        _drain(ray, learner, cursor)
        from deploy.cli import log_end

        log_end(run_dir, int(code))
        return int(code)
    except KeyboardInterrupt:
        log.warning("interrupted again: tearing down now")
        return 130
    finally:
        _teardown(ray, learner, controller)
        for s, h in old.items():
            signal.signal(s, h)


def cmd_run_ray(args: argparse.Namespace) -> int:
    """`dpnet run --backend ray`: check the config here, then :func:`run_on_ray`."""
    import secrets

    from curricula.loader import dump_config
    from curricula.validate import ConfigError
    from deploy.cli import _fail, _load_checked
    from deploy.resume_check import resume_refusal
    from deploy.logs import setup_logging

    setup_logging("ray-driver", None)
    try:
        if args.resume:  # the run directory must be readable here; the learner is pinned to this node
            cfg, text, run_dir = _load_checked(os.path.join(args.resume, "config.yaml")), None, args.resume
        else:
            cfg = _load_checked(args.config)
            text, run_dir = dump_config(cfg), args.run_dir
    except (ConfigError, OSError) as exc:
        return _fail(str(exc))
    refusal = resume_refusal(run_dir, cfg) if args.resume else ""
    if refusal:
        return _fail(refusal)
    if args.address:
        log.warning("--address is ignored with --backend ray: the learner binds its node's IP on a free port")
    return run_on_ray(args, cfg, text, run_dir, secrets.token_hex(3))


def _drain(ray, learner, cursor: int) -> int:
    cursor, lines = ray.get(learner.lines_since.remote(cursor))
    for line in lines:
        print(line, file=sys.stderr, flush=True)
    return cursor


def _teardown(ray, learner, controller) -> None:
    """Stop the actor hosts and the learner host, kill the controller; shut a local Ray down."""
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)  # finish tearing down
    try:
        if not ray.is_initialized():
            return
        for handle, method, timeout in ((controller, "stop", 30), (learner, "stop", 40)):
            if handle is None:
                continue
            try:
                ray.get(getattr(handle, method).remote(), timeout=timeout)
            except Exception as exc:  # dead already, or stuck: killed below
                log.warning("%s.%s: %s", type(handle).__name__, method, exc)
            ray.kill(handle, no_restart=True)
        ray.shutdown()
    finally:
        signal.signal(signal.SIGINT, old)


def _find_controller(ray, run: Optional[str], learner: Optional[str]):
    names = [a["name"] for a in ray.util.list_named_actors(all_namespaces=True)
             if a.get("namespace") == NAMESPACE and a["name"].startswith(PREFIX)]
    if run:
        names = [x for x in names if x == PREFIX + run]
    handles = [ray.get_actor(x, namespace=NAMESPACE) for x in names]
    if learner:
        handles = [h for h in handles if ray.get(h.learner_address.remote()) == learner]
    if len(handles) != 1:
        which = ", ".join(x[len(PREFIX):] for x in names) or "none"
        raise RuntimeError(f"expected one dpnet run on this Ray cluster, found {len(handles)} "
                           f"(runs: {which}); pick one with --run ID or --learner ADDR")
    return handles[0]


def cmd_actors(args: argparse.Namespace) -> int:
    """`dpnet actors scale N` / `dpnet actors list`: the actors of a run on Ray."""
    import json

    ray = _import_ray()
    ray.init(address=args.ray_address, namespace=NAMESPACE, log_to_driver=False)
    try:
        ctl = _find_controller(ray, args.run, args.learner)
        if args.actors_command == "scale":
            print(json.dumps(ray.get(ctl.scale.remote(args.n))))
        else:
            print(json.dumps(ray.get(ctl.refresh.remote()), indent=1))
        return 0
    finally:
        ray.shutdown()


def add_parser(sub) -> argparse.ArgumentParser:
    """``dpnet actors {scale N, list}``."""
    from curricula.limits import MAX_COUNT
    from deploy.subcommand import int_in

    p = sub.add_parser("actors", help="change or list the actors of a run on Ray (dpnet run --backend ray)")
    asub = p.add_subparsers(dest="actors_command", required=True)
    for name, helptext in (("scale", "run N actors (start or stop actors of the running run)"),
                           ("list", "where each actor runs, its pids and restarts")):
        s = asub.add_parser(name, help=helptext)
        if name == "scale":
            s.add_argument("n", type=int_in(0, MAX_COUNT), metavar="N")
        s.add_argument("--ray-address", default="auto", help="the Ray cluster (default: %(default)s)")
        s.add_argument("--run", default=None, metavar="ID", help="the run id (dpnet-run-ID; default: the only run)")
        s.add_argument("--learner", default=None, metavar="ADDR", help="or: the run whose learner is at ADDR")
        s.set_defaults(fn=cmd_actors)
    return p
