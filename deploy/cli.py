"""The ``dpnet`` command line.

    dpnet run CONFIG.yaml            learner + actors + curriculum on this machine (loopback)
    dpnet learner --bind ADDR        the learner service (idle until a curriculum is submitted)
    dpnet actor --connect ADDR       one actor process
    dpnet submit CONFIG --learner ADDR / dpnet status --learner ADDR / dpnet cancel RUN_ID --learner ADDR
    dpnet check CONFIG               validate a config completely (schema, tasks, model) without training
    dpnet model-info CONFIG          parameter count, FLOPs and structure of a model block
    dpnet watch / report / analyze   live dashboard, figures and tables of a run, spectrum and EDD of a checkpoint
    dpnet probe CONFIG               direct-training reward of each task (for atomic-to-compositional order)
    dpnet eval-tlr CHECKPOINT        terrain level reached of a quadruped policy
    dpnet keys generate DIR          CURVE key pairs for the learner, actors and admins
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
from typing import Optional, Sequence

DEFAULT_CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "curricula",
                              "minihack-room-quick.yaml")
log = logging.getLogger("dpnet")


def _fail(text: str, code: int = 2) -> int:
    print(f"dpnet: error: {text}", file=sys.stderr)
    return code


def _load_checked(path: str):
    from curricula.loader import check_tasks, load_config

    cfg = load_config(path)
    check_tasks(cfg, path)
    return cfg


def cmd_run(args: argparse.Namespace) -> int:
    """`dpnet run`: validate, make the run directory, supervise learner and actors."""
    from curricula.loader import dump_config
    from curricula.validate import ConfigError
    from deploy.logs import setup_logging
    from deploy.supervisor import Supervisor, env_families
    from learner.run.dirlock import lock_or_refusal
    from learner.run.rundir import make_run_dir  # not learner.service: the supervisor needs no torch
    from protocol.endpoints import free_tcp_base

    if args.resume and not os.path.isdir(args.resume):
        return _fail(f"--resume {args.resume}: no such directory")
    if args.resume and not os.path.isfile(os.path.join(args.resume, "config.yaml")):
        return _fail(f"--resume {args.resume}: not a run directory (no config.yaml)")
    # one supervisor per run directory, taken before anything in it is written (a second one is refused)
    existing = args.resume or (args.run_dir if args.run_dir and os.path.isdir(args.run_dir) else None)
    if args.backend == "ray" and args.run_dir and existing is None:  # the Ray learner would make it later
        try:
            _load_checked(args.config)  # a bad config leaves no empty run directory behind
        except ConfigError as exc:
            return _fail(str(exc))
        os.makedirs(args.run_dir, exist_ok=True)
        existing = args.run_dir
    lock = lock_or_refusal(existing, "supervisor")
    if isinstance(lock, str):
        return _fail(lock)
    if args.backend == "ray":  # learner and actors as Ray actors (deploy/ray_backend.py)
        from deploy.ray_backend import cmd_run_ray

        return cmd_run_ray(args)
    if args.resume:
        run_dir = args.resume
        resolved = os.path.join(run_dir, "config.yaml")
        try:
            cfg = _load_checked(resolved)
        except ConfigError as exc:
            return _fail(str(exc))
        from deploy.resume_check import resume_refusal

        refusal = resume_refusal(run_dir, cfg)
        if refusal:
            return _fail(refusal)
    else:
        try:
            cfg = _load_checked(args.config)
        except ConfigError as exc:
            return _fail(str(exc))
        run_dir = args.run_dir or make_run_dir(args.runs_root, cfg.name, f"{os.getpid():06d}")
        os.makedirs(run_dir, exist_ok=True)
        if lock is None:  # a directory made just now
            lock = lock_or_refusal(run_dir, "supervisor")
            if isinstance(lock, str):
                return _fail(lock)
        resolved = os.path.join(run_dir, "config.yaml")
        with open(resolved, "w", encoding="utf-8") as f:
            f.write(dump_config(cfg))
    keys = None
    if not args.insecure:  # throw-away CURVE keys of this run (a resumed run reuses its own)
        from deploy.supervisor import ensure_run_keys
        from protocol.auth import AuthError

        try:
            keys = ensure_run_keys(run_dir)
        except AuthError as exc:
            return _fail(str(exc))
    setup_logging("supervisor", os.path.join(run_dir, "logs", "supervisor.log"))
    address = args.address or free_tcp_base()
    n = cfg.actors.count if args.actors is None else args.actors
    log.info("run directory %s; learner at %s; %d actors x %d envs", run_dir, address, n,
             args.envs or cfg.actors.envs_per_actor)
    sup = Supervisor(address, resolved, run_dir, n, cfg.actors.restart_limit, device=args.device or cfg.learner.device,
                     learner_threads=cfg.learner.threads, actor_threads=cfg.actors.threads, envs=args.envs,
                     resume=bool(args.resume), keys=keys, preload=env_families(t.id for t in cfg.tasks))
    code = sup.run()
    log_end(run_dir, code)
    return code


def log_end(run_dir: str, code: int) -> None:
    """The supervisor's last line: ``done`` for a run that ended well, else the exit code and where to look."""
    if code == 0:
        log.info("done: %s", run_dir)
    elif code < 0:  # the learner was killed by a signal: its log cannot say why
        import signal

        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        log.error("failed (exit %d): %s; the learner was killed by %s (from outside: its log ends without a "
                  "cause); continue the run with `dpnet run --resume %s`", code, run_dir, name, run_dir)
    else:
        log.error("failed (exit %d): %s; the cause is in %s", code, run_dir, os.path.join(run_dir, "logs", "learner.log"))


def cmd_learner(args: argparse.Namespace) -> int:
    """`dpnet learner`: serve until stopped (or until the given config finished, with --exit-when-done)."""
    import torch

    from curricula.validate import ConfigError
    from deploy.logs import setup_logging
    from learner.service import LearnerService
    from protocol.errors import TransportError

    setup_logging("learner", args.log_file)
    torch.set_num_threads(args.threads)
    cfg = None
    if args.config:
        try:
            cfg = _load_checked(args.config)
        except ConfigError as exc:
            return _fail(str(exc))
        if args.resume and not args.run_dir:
            return _fail("--resume needs --run-dir (the run directory to continue)")
    if cfg is not None and args.run_dir:
        os.makedirs(args.run_dir, exist_ok=True)
    from learner.run.dirlock import lock_or_refusal

    lock = lock_or_refusal(args.run_dir if cfg is not None else None, "learner")  # one learner per run directory
    if isinstance(lock, str):
        return _fail(lock)
    # the device is the process's: --device, else the given config's learner.device, else auto
    device = args.device or (cfg.learner.device if cfg is not None else "auto")
    from learner.transport.security import check_bind

    refusal = check_bind(args.bind, args.keys, args.insecure)  # non-loopback needs --keys or --insecure
    if refusal:
        return _fail(refusal)
    try:
        service = LearnerService(args.bind, run_root=args.runs_root, device=device,
                                 exit_when_done=args.exit_when_done, keys=args.keys)
    except (TransportError, ValueError) as exc:
        return _fail(str(exc))
    if cfg is not None:
        service.submit(cfg, run_dir=args.run_dir, resume=args.resume)
    if args.run_dir:  # tells a supervisor that the sockets are bound and actors may connect
        os.makedirs(args.run_dir, exist_ok=True)
        with open(os.path.join(args.run_dir, "endpoints.json"), "w", encoding="utf-8") as f:
            json.dump(vars(service.endpoints), f)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: service.stop())
    return service.serve()


def cmd_actor(args: argparse.Namespace) -> int:
    """`dpnet actor`: step environments for the learner at --connect."""
    from actors.actor import Actor
    from deploy.logs import setup_logging

    from protocol.errors import TransportError

    setup_logging(args.name or "actor", args.log_file)
    if args.preload is not None:  # start-up work that needs no learner (dpnet run: overlaps the learner's)
        from actors.preload import await_file, preload

        try:
            took = preload([f for f in args.preload.split(",") if f])
        except ValueError as exc:
            return _fail(str(exc))
        log.info("preloaded %s", ", ".join(f"{k} {v:.2f}s" for k, v in took.items()))
    if args.await_file and not await_file(args.await_file):
        log.warning("%s did not appear; connecting anyway", args.await_file)
    try:
        actor = Actor(args.connect, name=args.name, envs=args.envs, threads=args.threads, keys=args.keys)
    except (ValueError, TransportError) as exc:  # a bad address, or unusable --keys (AuthError)
        return _fail(str(exc))
    return actor.run()


def cmd_model_info(args: argparse.Namespace) -> int:
    """`dpnet model-info`: parameters, FLOPs and structure of a model block or a run config's model."""
    from deploy.model_info import model_info_text

    try:
        print(model_info_text(args.config, args.task, args.extra))
    except (ValueError, OSError) as exc:
        return _fail(str(exc))
    return 0


def cmd_keys_generate(args: argparse.Namespace) -> int:
    """`dpnet keys generate DIR`: write the learner, actor and admin key pairs, say which files go where."""
    from protocol.auth import AuthError, generate_keys

    try:
        out = generate_keys(args.dir, force=args.force)
    except AuthError as exc:
        return _fail(str(exc))
    for f in out.files:
        print(f"wrote {f}")
    print(out.hint())
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    from curricula.limits import MAX_COUNT, MAX_ENVS_PER_ACTOR
    from deploy.subcommand import int_in, positive_float

    p = argparse.ArgumentParser(prog="dpnet", description="Distributed actor-learner RL with DPNet and progressive training")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="train a config on this machine (learner + actors on loopback)")
    r.add_argument("config", nargs="?", default=DEFAULT_CONFIG, help="run/curriculum YAML (default: %(default)s)")
    r.add_argument("--actors", type=int_in(0, MAX_COUNT), default=None, help="actor processes (default: actors.count)")
    r.add_argument("--envs", type=int_in(1, MAX_ENVS_PER_ACTOR), default=None, help="environments per actor (default: actors.envs_per_actor)")
    r.add_argument("--runs-root", default="runs", help="where run directories are made")
    r.add_argument("--run-dir", default=None, help="use this run directory")
    r.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue the run in RUN_DIR from its checkpoint")
    r.add_argument("--address", default=None, help="learner address (default: a free loopback port)")
    r.add_argument("--device", default=None,
                   help="learner torch device (auto, cpu, cuda, ...; default: the config's learner.device)")
    r.add_argument("--insecure", action="store_true",
                   help="plain TCP: no CURVE keys (default: throw-away keys in RUN_DIR/keys encrypt and authenticate)")
    r.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local: a supervisor on this machine; ray: learner and actors as Ray actors (dpnet[ray])")
    r.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="with --backend ray: an existing Ray cluster (host:port or auto; default: start a local Ray)")
    r.set_defaults(fn=cmd_run)

    l = sub.add_parser("learner", help="run the learner service")
    l.add_argument("--bind", required=True, help="tcp://HOST:PORT (uses PORT..PORT+3) or ipc://PATH")
    l.add_argument("--config", default=None, help="a config to run right away")
    l.add_argument("--run-dir", default=None, help="run directory for --config")
    l.add_argument("--runs-root", default="runs", help="where run directories are made")
    l.add_argument("--device", default=None, help="torch device (default: --config's learner.device, else auto)")
    l.add_argument("--threads", type=int, default=1, help="torch threads")
    l.add_argument("--exit-when-done", action="store_true", help="exit once the queue is empty")
    l.add_argument("--resume", action="store_true", help="continue --config's run in --run-dir from its checkpoint")
    l.add_argument("--keys", default=None, metavar="DIR",
                   help="CURVE: learner.key_secret plus actor.key/admin.key from `dpnet keys generate DIR`")
    l.add_argument("--insecure", action="store_true", help="allow a non-loopback --bind without --keys (plain TCP)")
    l.add_argument("--log-file", default=None)
    l.set_defaults(fn=cmd_learner)

    a = sub.add_parser("actor", help="run one actor process")
    a.add_argument("--connect", required=True, help="the learner's address, tcp://HOST:PORT or ipc://PATH")
    a.add_argument("--name", default=None, help="stable actor name (default: host-pid)")
    a.add_argument("--envs", type=int_in(1, MAX_ENVS_PER_ACTOR), default=None, help="override the run's environments per actor")
    a.add_argument("--threads", type=int, default=1, help="torch threads (keep 1)")
    a.add_argument("--keys", default=None, metavar="DIR", help="CURVE: actor.key_secret and learner.key are in DIR")
    a.add_argument("--log-file", default=None)
    a.add_argument("--preload", default=None, metavar="FAMILIES",
                   help="before connecting: import these environment families (comma-separated: minihack, "
                        "quadruped; empty: none)")
    a.add_argument("--await-file", default=None, metavar="PATH",
                   help="connect only once PATH exists (dpnet run: the learner's endpoints.json, written once it is bound)")
    a.set_defaults(fn=cmd_actor)

    from deploy.client_commands import cmd_cancel, cmd_status, cmd_submit

    for name, fn, helptext in (("submit", cmd_submit, "queue a curriculum on a running learner"),
                               ("status", cmd_status, "show a learner's queue, run and actors"),
                               ("cancel", cmd_cancel, "cancel a queued or running curriculum")):
        s = sub.add_parser(name, help=helptext)
        if name == "submit":
            s.add_argument("config")
        if name == "cancel":
            s.add_argument("run_id")
        if name == "status":
            s.add_argument("--json", action="store_true")
        s.add_argument("--learner", required=True, help="the learner's address")
        s.add_argument("--timeout", type=positive_float, default=10.0)
        s.add_argument("--keys", default=None, metavar="DIR", help="CURVE: admin.key_secret and learner.key are in DIR")
        s.set_defaults(fn=fn)

    m = sub.add_parser("model-info", help="parameters, FLOPs and structure of a model")
    m.add_argument("config", help="a model block YAML (top-level 'model:') or a run config")
    m.add_argument("--task", default=None, help="for a run config: describe for this task set (default: all)")
    m.add_argument("extra", nargs=argparse.REMAINDER,
                   help="for a model block: --obs-shape 3,84,84 --obs-dtype uint8 --discrete 8 | --continuous 12")
    m.set_defaults(fn=cmd_model_info)

    k = sub.add_parser("keys", help="CURVE keys for authenticated learner connections")
    ksub = k.add_subparsers(dest="keys_command", required=True)
    kg = ksub.add_parser("generate", help="write learner, actor and admin key pairs into DIR")
    kg.add_argument("dir", metavar="DIR", help="key directory (created if missing)")
    kg.add_argument("--force", action="store_true", help="replace keys already in DIR")
    kg.set_defaults(fn=cmd_keys_generate)

    from deploy import analyze, check, eval_tlr, probe, ray_backend, report, watch

    ray_backend.add_parser(sub)  # dpnet actors scale N (runs on Ray)
    check.add_parser(sub)
    watch.add_parser(sub)
    report.add_parser(sub)
    analyze.add_parser(sub)
    eval_tlr.add_parser(sub)
    probe.add_parser(sub)
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of the ``dpnet`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.fn(args) or 0)
    except KeyboardInterrupt:
        return 130
    except (ValueError, OSError, RuntimeError) as exc:  # bad input: one clear line, not a traceback
        return _fail(str(exc))


if __name__ == "__main__":
    sys.exit(main())
