"""The learner service: sockets, threads, the run queue and the training loop.

``LearnerService(address).serve()`` binds the four learner endpoints, accepts actors, takes
curricula (given at start or submitted over the control socket), and for each run: trains on the
batches the trajectory thread assembles, broadcasts parameters every K updates, follows the
curriculum, logs progress and metrics, checkpoints, and at the end tells the actors to stop (or to
wait for the next run) and writes the run's accounting.

Runs are kept apart: the trajectory receiver decides every unroll's fate against the current run
(:mod:`learner.transport.receiver`), episode statistics and evaluation reports that name another run are
dropped and counted, and at a run's end every per-run queue is emptied before its ``accounting.json``
is written and the accounting starts afresh for the next run.
"""
from __future__ import annotations

import logging
import os
import queue
import threading
import time
import uuid
from typing import Any, Optional

import zmq

from curricula.loader import check_tasks, dump_config, parse_config
from curricula.schema import RunConfig
from curricula.validate import ConfigError
from learner.transport.accounting import Accounting
from learner.transport.control_server import ControlServer
from learner.run.metrics import MultiSink
from learner.run.resume import checkpoint_at_boundary, open_sinks
from learner.transport.receiver import Gate, TrajectoryReceiver
from learner.transport.security import LearnerAuth
from curricula.results import write_results
from learner.run.checkpoints import latest_checkpoint
from learner.run.rundir import make_run_dir  # deploy.cli imports it from here too
from learner.run.state import Run, resolve_device
from learner.run.evaluators import publish_round, watch
from learner.run.on_policy import needed_actors, standing_of
from learner.run.files import write_evaluations, write_run_end, write_schedule
from learner.transport.shutdown import shutdown_actors
from learner.run.progress import report
from protocol.cputime import LEARNER_COMPONENTS, CpuLedger, actors_record, clock
from protocol.endpoints import derive_endpoints
from protocol.episodes import EvalReport
from protocol.errors import ProtocolError
from protocol.messages import Kind, Message
from protocol.limits import trajectory_frame_cap
from protocol.sockets import make_socket, send

log = logging.getLogger(__name__)


class LearnerService:
    """The learner process's top level."""

    def __init__(self, address: str, run_root: str = "runs", device: str = "auto",
                 exit_when_done: bool = False, heartbeat_s: float = 1.0, keys: Optional[str] = None) -> None:
        self.endpoints = derive_endpoints(address)
        self.run_root = run_root
        self.device_name = device
        self.exit_when_done = exit_when_done
        self.ctx = zmq.Context()
        self.auth = LearnerAuth(self.ctx, keys)  # keys: CURVE on all four sockets, roles checked
        self.acc = Accounting()
        self.gate = Gate()
        self.cpu = CpuLedger(LEARNER_COMPONENTS)  # the CPU-time ledger, in every metrics record
        self.batches: "queue.Queue" = queue.Queue(maxsize=2)  # Batch, from the receiver
        self.episodes: "queue.Queue" = queue.Queue(maxsize=10_000)  # (run id, EpisodeStat); overflow counted
        self.pending: list[tuple[str, RunConfig, Optional[str], bool]] = []
        self._last_alive: list[str] = []
        self.finished: list[dict[str, Any]] = []
        self.lock = threading.Lock()
        self.run: Optional[Run] = None
        self.sinks: Optional[MultiSink] = None
        self._stop = threading.Event()
        self._actors_shut_down = False
        self.control = ControlServer(self.ctx, self.endpoints.control, self._handle_request, self._assignment,
                                     lambda: self.gate.version, liveness_s=5 * heartbeat_s, auth=self.auth)
        self.control.on_incarnation_end = self.acc.end_incarnation  # a replaced or departed actor's losses count
        self.receiver = TrajectoryReceiver(self.ctx, self.endpoints.trajectories, self.gate, self.acc,
                                           self.batches, self.episodes, auth=self.auth, cpu=self.cpu)
        sec = self.auth.security
        self.params_pub = make_socket(self.ctx, zmq.PUB, self.endpoints.parameters, bind=True, hwm=2, security=sec)
        self.metrics_pub = make_socket(self.ctx, zmq.PUB, self.endpoints.metrics, bind=True, hwm=100, security=sec)

    # -- requests (called from the control thread) ------------------------------------------------
    def submit(self, cfg: RunConfig, run_dir: Optional[str] = None, resume: bool = False) -> str:
        """Queue ``cfg`` (``resume``: continue the run in ``run_dir`` from its checkpoint); returns its run id."""
        run_id = uuid.uuid4().hex[:12]
        with self.lock:
            self.pending.append((run_id, cfg, run_dir, resume))
        log.info("queued run %s (%s)", run_id, cfg.name)
        return run_id

    def stop(self) -> None:
        """Ask :meth:`serve` to finish the current run early and return."""
        self._stop.set()

    def _assignment(self, actor_name: str) -> Optional[dict[str, Any]]:
        run = self.run  # called from the control thread: the main loop sends new actors theirs shortly
        asg = run.assignment(actor_name) if run is not None else None
        return asg.to_wire() if asg is not None else None

    def _handle_request(self, msg: Message) -> Message:
        reply = lambda **meta: Message(Kind.REPLY, sender="learner", meta=meta)  # noqa: E731
        if msg.kind == Kind.STATUS:
            return reply(**self.status())
        if msg.kind == Kind.SUBMIT:
            text, source = msg.meta.get("config"), str(msg.meta.get("source", "<submitted>"))
            if not isinstance(text, str):
                return Message(Kind.ERROR, sender="learner", meta={"error": "SUBMIT needs the YAML text in 'config'"})
            try:
                cfg = parse_config(text, source)
                check_tasks(cfg, source)
            except ConfigError as exc:
                return Message(Kind.ERROR, sender="learner", meta={"error": str(exc)})
            return reply(run_id=self.submit(cfg), position=len(self.pending))
        if msg.kind == Kind.CANCEL:
            run_id = str(msg.meta.get("run_id", ""))
            with self.lock:
                for i, (rid, _cfg, _d, _r) in enumerate(self.pending):
                    if rid == run_id:
                        self.pending.pop(i)
                        return reply(cancelled=run_id, state="queued")
            run = self.run
            if run is not None and run.run_id == run_id:
                run.cancelled = True
                return reply(cancelled=run_id, state="running")
            return Message(Kind.ERROR, sender="learner", meta={"error": f"no queued or running run {run_id!r}"})
        return Message(Kind.ERROR, sender="learner", meta={"error": f"unexpected {msg.kind.name}"})

    def status(self) -> dict[str, Any]:
        """The learner's state as plain data (for `dpnet status`)."""
        run = self.run
        cur = None
        if run is not None:
            elapsed = max(1e-9, time.time() - run.started)
            cur = {"run_id": run.run_id, "name": run.cfg.name, "env_steps": run.env_steps,
                   "total_steps": run.controller.total_steps, "updates": run.updates, "version": run.version,
                   "sps": run.env_steps / elapsed, **run.controller.describe(run.env_steps),
                   "run_dir": run.run_dir}
        with self.lock:
            queued = [{"run_id": rid, "name": cfg.name} for rid, cfg, _d, _r in self.pending]
        return {"current": cur, "queued": queued, "finished": list(self.finished),
                "actors": self.control.snapshot(), "protocol": self._protocol()}

    def _protocol(self) -> dict[str, int]:
        """This run's unroll accounting, the CURVE counts and the actor registry's (for status and metrics)."""
        return {**self.acc.totals(), **self.auth.counts(), **self.control.counts()}

    # -- main loop ---------------------------------------------------------------------------------
    def serve(self) -> int:
        """Run until stopped (or, with ``exit_when_done``, until the queue is empty).

        Returns the exit code: 0, or with ``exit_when_done`` 1 when a run ended in state ``failed`` (so that
        ``dpnet run``, whose exit code is the learner's, fails with its run)."""
        self.control.start()
        self.receiver.start()
        log.info("learner listening on %s (trajectories %s, parameters %s, metrics %s)", self.endpoints.control,
                 self.endpoints.trajectories, self.endpoints.parameters, self.endpoints.metrics)
        code = 0
        try:
            while not self._stop.is_set():
                nxt = None
                with self.lock:
                    if self.pending:
                        nxt = self.pending.pop(0)
                if nxt is None:
                    if self.exit_when_done and self.finished:
                        break
                    self._stop.wait(0.1)
                    continue
                self._train_run(*nxt)
        finally:
            self._shutdown_actors()
            self.receiver.stop()
            self.control.stop()
            self.receiver.join(2)
            self.control.join(2)
            self.params_pub.close(0)
            self.metrics_pub.close(0)
            self.auth.stop()  # its ZAP and monitor sockets live on this context
            self.ctx.term()
        if self.exit_when_done and any(f.get("state") == "failed" for f in self.finished):
            code = 1
        return code

    def _start(self, run_id: str, cfg: RunConfig, run_dir: Optional[str], resume: bool) -> Run:
        run_dir = run_dir or make_run_dir(self.run_root, cfg.name, run_id)
        os.makedirs(run_dir, exist_ok=True)
        run = Run(run_id, cfg, run_dir, resolve_device(self.device_name))
        if resume:
            path, state = latest_checkpoint(run_dir)
            run.run_id = state.get("run_id", run_id)
            run.load_state_dict(state)
            log.info("resumed run %s from %s at step %s (%d updates)", run.run_id, path, f"{run.env_steps:,}",
                     run.updates)
        else:
            with open(os.path.join(run_dir, "config.yaml"), "w", encoding="utf-8") as f:
                f.write(dump_config(cfg))
            write_schedule(run_dir, run)
            run.start_fresh()
        self.sinks = open_sinks(run, self.metrics_pub, resume)  # resume: metrics.jsonl cut back to the checkpoint
        self._drain_episodes(None)  # whatever arrived between runs is not this run's
        self._eval_reports(None)
        self.acc.begin(run.run_id)
        self.control.prune()  # actors gone, dead or forged before this run are forgotten
        with self.gate.lock:
            self.gate.max_frame_bytes = trajectory_frame_cap(run.spec, cfg.actors.envs_per_actor)
            self.gate.spec, self.gate.batch_size = run.spec, cfg.learner.batch_size
            self.gate.max_lag, self.gate.version = cfg.learner.max_policy_lag, run.version
            self.gate.active_tasks, self.gate.run_id = run.active_tasks(), run.run_id
        self.receiver.wait_synced(run.run_id)  # the run's frame cap is in force before any actor hears of it
        self.run = run
        run.algo.cpu = self.cpu  # backward and optimizer are timed inside the update
        n_params = sum(p.numel() for p in run.model.parameters())
        log.info("run %s (%s) in %s: %d tasks, %s steps, model %s (%d parameters) on %s", run.run_id,
                 cfg.name, run_dir, len(cfg.tasks), f"{run.controller.total_steps:,}", run.model_config.get("arch"),
                 n_params, run.device)
        self._publish(run)
        self._reassign(run, force=True)
        return run

    def _publish(self, run: Run) -> None:
        c = clock()
        acfg, alive = run.cfg.actors, self.control.alive_names()
        held, seqs = self.receiver.standing_counts(run.run_id)  # a lead needs wait_for_new_params (validated)
        need = needed_actors(acfg.wait_for_new_params, run.assignments, alive, held, seqs)
        standing = standing_of(acfg.lead_unrolls, run.assignments, alive, held, seqs)
        send(self.params_pub, run.parameters_message(need, standing))
        self.cpu.lap("publish", c)

    def _reassign(self, run: Run, force: bool = False) -> None:
        """Recompute every live actor's assignment and send the ones that changed."""
        alive = self.control.alive_names()
        if not force and alive == self._last_alive:
            return
        self._last_alive = alive
        for name, asg in run.reassign(alive).items():
            self.control.send_to(name, Message(Kind.TASK_ASSIGNMENT, sender="learner",
                                               meta={"assignment": asg.to_wire()}))
        with self.gate.lock:
            self.gate.active_tasks = run.active_tasks()

    def _train_run(self, run_id: str, cfg: RunConfig, run_dir: Optional[str], resume: bool = False) -> None:
        try:
            run = self._start(run_id, cfg, run_dir, resume)
        except Exception as exc:  # a bad model block, task set or checkpoint fails this run, not the learner
            log.error("run %s (%s) could not start: %s", run_id, cfg.name, exc)
            self.finished.append({"run_id": run_id, "name": cfg.name, "state": "failed", "error": str(exc)})
            self.run = None
            return
        lcfg = cfg.learner
        try:
            self._train_loop(run, lcfg)
        except Exception as exc:  # a bug or a bad state fails this run (logged with its traceback), not the learner
            log.exception("run %s (%s) failed at step %s", run.run_id, cfg.name, f"{run.env_steps:,}")
            run.error = f"{type(exc).__name__}: {exc}"
        self._finish(run)

    def _train_loop(self, run: Run, lcfg: Any) -> None:
        """Train ``run`` until it is done or the learner stops (the body of :meth:`_train_run`)."""
        last_log = last_pub = last_ckpt = time.monotonic()
        window_steps, window_t = 0, time.monotonic()
        cpu = self.cpu.seconds
        first = True  # the first update of this process is logged: benchmarks/startup.py reads the line
        while not run.done and not self._stop.is_set():
            batch = self.receiver.take(0.05)  # None, or a batch the run still wants
            c = clock()
            self._drain_episodes(run)
            self.cpu.lap("metrics", c)
            now = time.monotonic()
            changed = False
            if batch is not None:
                model_rev = run.model_rev
                inner, c = cpu["backward"] + cpu["optimizer"], clock()
                _res, events = run.train(batch)
                self.cpu.add("forward", clock() - c - (cpu["backward"] + cpu["optimizer"] - inner))
                self.receiver.trained(batch)
                window_steps += batch.steps
                if first:
                    first = False
                    log.info("first update of run %s: %d env steps trained (at unix time %.3f)", run.run_id,
                             run.env_steps, time.time())
                with self.gate.lock:
                    self.gate.version, self.gate.active_tasks = run.version, run.active_tasks()
                changed = run.handle_events(events)
                if checkpoint_at_boundary(run, events):  # every task boundary (after its EWC snapshot) and stage
                    last_ckpt = now
                if run.version % lcfg.publish_every == 0 or run.model_rev != model_rev:
                    self._publish(run)
                    last_pub = now
            elif now - last_pub > 1.0:
                self._publish(run)  # late joiners and idle periods: keep the newest weights on the wire
                last_pub = now
            changed |= self._eval_reports(run) | watch(run, self.control.alive_names(), self.sinks)
            self._reassign(run, force=changed)
            if now - last_log >= lcfg.log_every_s:
                sps = window_steps / max(1e-9, now - window_t)
                self._report(run, sps)
                last_log, window_steps, window_t = now, 0, now
            if now - last_ckpt >= lcfg.checkpoint_every_s:
                run.save_checkpoint()
                last_ckpt = now

    def _eval_reports(self, run: Optional[Run]) -> bool:
        """Fold evaluators' reports of ``run`` into the open round (others are dropped and counted); log and
        write a round when it closes. Returns whether the set of pending evaluation jobs changed."""
        changed = False
        while True:
            try:
                name, msg = self.control.reports.get_nowait()
            except queue.Empty:
                return changed
            try:
                rep = EvalReport.from_wire(msg.meta.get("eval"))
            except ProtocolError as exc:
                self.control.rejected += 1
                self.control.rejects.reject("malformed evaluation reports", f"from {name}: {exc}")
                continue
            if run is None or rep.run != run.run_id:
                self.acc.episodes_of_other_run(len(rep.episodes))
                continue
            moved, closed = run.record_eval(rep, name, msg.policy_version)
            changed |= moved
            if closed:
                publish_round(run, self.sinks)

    def _drain_episodes(self, run: Optional[Run]) -> None:
        """Move the received training episodes of ``run`` into its statistics (others: dropped, counted)."""
        while True:
            try:
                run_id, ep = self.episodes.get_nowait()
            except queue.Empty:
                return
            if run is not None and run_id == run.run_id:
                run.episodes.add(ep)
            else:
                self.acc.episodes_of_other_run()

    def _report(self, run: Run, sps: float) -> None:
        c = clock()
        actors = self.control.snapshot()
        report(run, self.sinks, sps, self._protocol(), actors, self.control.rejected,
               cpu={**self.cpu.record(), **actors_record(actors)})
        self.cpu.lap("metrics", c)

    def _finish(self, run: Run) -> None:
        state = ("failed" if run.error else "cancelled" if run.cancelled else
                 "stopped" if self._stop.is_set() else "finished")
        with self.gate.lock:  # unrolls still arriving are received, but no task is trained any more
            self.gate.active_tasks = frozenset()
        last_run = self.exit_when_done and not self.pending
        if last_run or self._stop.is_set():
            self._shutdown_actors()
        else:
            self.control.broadcast(lambda name: Message(Kind.TASK_ASSIGNMENT, sender="learner",
                                                        meta={"assignment": None}))
        self._await_in_flight()
        self.receiver.end_run()  # from here on nothing is this run's: its queues are emptied
        self.acc.end_incarnations()  # and every incarnation's unrolls lost in flight are counted
        self._drain_episodes(run)
        self._eval_reports(run)
        self._report(run, 0.0)
        path = None if run.error else run.save_checkpoint()  # a failed run keeps its last good checkpoint
        run.depth.write(run.run_dir)
        if run.run_dir:
            write_evaluations(run.run_dir, run.controller.history)
            if run.controller.history:
                write_results(run.run_dir, run.controller.history, run.controller.task_schedule(),
                              [t.label for t in run.cfg.tasks], title=run.cfg.name)
        summary = {"run_id": run.run_id, "name": run.cfg.name, "state": state, "env_steps": run.env_steps,
                   "updates": run.updates, "wall_s": time.time() - run.started, "run_dir": run.run_dir,
                   "checkpoint": path, "episodes": run.episodes.metrics(), **({"error": run.error} if run.error else {})}
        write_run_end(run.run_dir, self.acc.snapshot(), summary)
        self.acc.begin(None)
        if self.sinks is not None:
            self.sinks.close()
        self.finished.append({k: summary[k] for k in ("run_id", "name", "state", "env_steps", "run_dir", "error")
                              if k in summary})
        log.info("run %s %s after %s steps, %d updates", run.run_id, state, f"{run.env_steps:,}", run.updates)
        self.run = None

    def _await_in_flight(self, wait_s: float = 3.0) -> None:
        """Give unrolls still on the wire a moment to arrive, so the accounting sees them."""
        deadline = time.monotonic() + wait_s
        time.sleep(0.2)
        while time.monotonic() < deadline:
            senders = self.acc.snapshot()["senders"].values()
            if all(s["sent"] is None or s["received"] >= s["sent"] for s in senders):
                return
            time.sleep(0.05)

    def _shutdown_actors(self, wait_s: float = 5.0) -> None:
        """Tell every actor to exit and collect their GOODBYEs (once per learner)."""
        if not self._actors_shut_down:
            self._actors_shut_down = True
            shutdown_actors(self.control, self.params_pub, self.acc, wait_s)
