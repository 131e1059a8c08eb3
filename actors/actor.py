"""The actor process: E environments in lockstep, one batched policy forward per step, unrolls to the learner.

Loop: wait for an assignment (WELCOME or TASK_ASSIGNMENT) and the first weights; then repeatedly
collect an unroll of T steps (T+1 observations, the first repeating the previous unroll's last),
send it on the PUSH socket as a :class:`~protocol.trajectory.Trajectory` stamped with run, task, actor
id, incarnation, sequence number and the policy version that produced it, and -- only between unrolls
-- swap in the newest published weights and apply any new assignment (a
:class:`~protocol.assignment.TaskAssignment`; a malformed one is logged and ignored). Every unroll
collected is sent: whether it is still wanted is the learner's call. If the learner goes away the control client reconnects with
back-off; the actor keeps its environments and waits instead of dying. A SHUTDOWN from the learner
or SIGTERM/SIGINT ends it cleanly (GOODBYE with the number of unrolls sent, environments closed).

Every heartbeat carries the actor's CPU-time ledger (:mod:`protocol.cputime`): thread CPU seconds of
inference, encoding, sending and parameter loading, timed here, and the environments' own components.
"""
from __future__ import annotations

import logging
import os
import queue
import signal
import socket
import threading
import time
from typing import Any, Optional, Union

import numpy as np
import zmq

from actors.actor_task import ActorTask
from actors.eval_group import EvalGroup, make_task
from actors.envs.smoothness import SmoothnessTracker
from actors.param_wait import (counts_as_republish, is_needed, may_lead, may_unroll, outstanding, read_need,
                               read_standing)
from actors.parking import ParkedTasks
from protocol.assignment import TaskAssignment
from protocol.auth import Security, load_client_keys
from protocol.cputime import ACTOR_COMPONENTS, CpuLedger, clock
from protocol.control import ControlClient
from protocol.endpoints import derive_endpoints
from protocol.episodes import EvalReport
from protocol.errors import ProtocolError
from protocol.limits import PARAMETER_FRAME_BYTES
from protocol.messages import Kind, Message
from protocol.trajectory import Trajectory
from protocol.sockets import drain_latest, make_socket, make_sub, send_with_timeout

log = logging.getLogger(__name__)


def task_key(asg: Optional[TaskAssignment]) -> Optional[tuple]:
    """What identifies the environments and model an assignment needs (a change means a rebuild)."""
    return asg.key if asg is not None else None


def read_assignment(data: Any, current: Optional[TaskAssignment]) -> Optional[TaskAssignment]:
    """The assignment of a WELCOME / TASK_ASSIGNMENT (``None``: wait for one); a malformed one is logged
    and ``current`` kept."""
    if data is None:
        return None
    try:
        return TaskAssignment.from_wire(data)
    except ProtocolError as exc:
        log.warning("ignored a malformed assignment from the learner: %s", exc)
        return current


class Actor:
    """One actor process (see the module docstring)."""

    def __init__(self, address: str, name: Optional[str] = None, envs: Optional[int] = None,
                 threads: int = 1, heartbeat_s: float = 1.0, send_timeout_s: float = 1.0,
                 keys: Optional[str] = None) -> None:
        # keys: a directory with actor.key_secret and learner.key: CURVE on every socket (AuthError if unusable)
        sec = Security.client(load_client_keys(keys, "actor")) if keys else None
        self.endpoints = derive_endpoints(address)
        self.name = name or f"{socket.gethostname()}-{os.getpid()}"
        self.envs_override = envs
        self.threads = threads
        self.send_timeout_ms = int(send_timeout_s * 1000)
        self.ctx = zmq.Context()
        self.control = ControlClient(self.ctx, self.endpoints.control, "actor", self.name,
                                     status_fn=self._status, heartbeat_s=heartbeat_s, security=sec)
        self.push = make_socket(self.ctx, zmq.PUSH, self.endpoints.trajectories, bind=False, hwm=4, linger_ms=2000,
                                security=sec)
        self.sub = make_sub(self.ctx, self.endpoints.parameters, security=sec, max_frame_bytes=PARAMETER_FRAME_BYTES)
        self.stop_event = threading.Event()
        self.actor_id, self.incarnation = -1, -1
        self.assignment: Optional[TaskAssignment] = None
        self.task: Optional[Union[ActorTask, EvalGroup]] = None
        self.parked = ParkedTasks(self._fold_and_close)  # training tasks kept alive (actors.park_tasks)
        # the last evaluation job's tasks, by signature: the next job plays on their environments
        self.eval_spares: dict[tuple, ActorTask] = {}
        self.pending_params: Optional[Message] = None
        self.last_params: Optional[Message] = None  # the newest weights, for a task resumed from parking
        self.republished = 0  # how often the current weights were re-published unchanged
        self.need: tuple[str, Optional[dict[str, int]]] = ("", None)  # (run, the newest weights' "need")
        self.standing: tuple[str, Optional[dict[str, tuple[int, int]]]] = ("", None)  # (run, their "standing")
        # wait_for_new_params, per actor and not per task: a task the actor moves to must not start an unroll
        # on the weights its previous task's last unroll used (each move would queue one more unroll than the
        # learner takes per version, a backlog of lag that grew by about one version every few rotations)
        self.last_unroll: tuple[str, int] = ("", -1)  # (run, policy version) of the previous training unroll
        self.republished_at_send = 0  # self.republished when that unroll was sent
        self.learner_token = ""  # the learner process that gave us our id and incarnation (WELCOME's "learner")
        self.sent = 0
        # unrolls sent per run by this incarnation (GOODBYE: the learner's accounting); an unroll's sequence number
        # is this count before it, so the learner counts the ones lost in flight as last seq + 1 - received
        self.sent_by_run: dict[str, int] = {}
        self.steps = 0
        self.bad_params = 0
        self.t0 = time.monotonic()
        self.cpu = CpuLedger(ACTOR_COMPONENTS)  # environments' components: folded in when their task closes

    def _status(self) -> dict[str, Any]:
        task = self.task  # read once: the main thread may replace it
        env_cpu: dict[str, float] = {}
        for t in [task, *self.parked, *list(self.eval_spares.values())]:
            if t is not None:
                for k, v in t.env_cpu_seconds().items():
                    env_cpu[k] = env_cpu.get(k, 0.0) + v
        return {"sent": self.sent, "steps": self.steps, "task": task.asg.task if task else "",
                "version": task.policy.version if task else -1,
                "sps": self.steps / max(1e-9, time.monotonic() - self.t0), **self.cpu.status(env_cpu)}

    def _close_task(self) -> None:
        """Close the current task's environments and the evaluation spares, folding their CPU seconds into
        the ledger."""
        task, self.task = self.task, None
        if task is not None:
            self._fold_and_close(task)
        self._close_spares()

    def _close_spares(self) -> None:
        spares, self.eval_spares = self.eval_spares, {}
        for t in spares.values():
            self._fold_and_close(t)

    def _leave_task(self) -> None:
        """Move off the current task: park it (a training task, ``park_tasks`` > 0), keep an evaluation
        job's environments for the next job (:class:`EvalGroup`'s spares), or close it."""
        task, self.task = self.task, None
        if task is not None and task.mode == "train" and task.asg.park_tasks > 0:
            self.parked.park(task, task.asg.park_tasks)
        elif isinstance(task, EvalGroup):
            self._close_spares()
            self.eval_spares = task.spares()
            for m in task.members:
                if not m.reusable:
                    self._fold_and_close(m)
        elif task is not None:
            self._fold_and_close(task)

    def _fold_and_close(self, task: ActorTask) -> None:
        task.close()
        for k, v in task.env_cpu_seconds().items():
            self.cpu.add(k, v)

    # -- control events ----------------------------------------------------------------------------
    def _events(self) -> None:
        while True:
            try:
                msg = self.control.events.get_nowait()
            except queue.Empty:
                return
            if msg.kind == Kind.WELCOME:
                inc, learner = int(msg.meta.get("incarnation", 0)), str(msg.meta.get("learner", ""))
                if (msg.meta.get("actor_id"), inc, learner) != (self.actor_id, self.incarnation, self.learner_token):
                    # a new incarnation, or a restarted learner that knows nothing of our earlier unrolls
                    self.actor_id, self.incarnation, self.learner_token = int(msg.meta.get("actor_id", 0)), inc, learner
                    self.sent, self.sent_by_run = 0, {}
                    self.last_unroll = ("", -1)  # a restarted learner may count versions from an older checkpoint
                    log.info("joined as actor %d, incarnation %d", self.actor_id, self.incarnation)
                else:
                    log.info("reconnected as actor %d, incarnation %d", self.actor_id, self.incarnation)
                self.assignment = read_assignment(msg.meta.get("assignment"), self.assignment)
            elif msg.kind == Kind.TASK_ASSIGNMENT:
                self.assignment = read_assignment(msg.meta.get("assignment"), self.assignment)
            elif msg.kind == Kind.SHUTDOWN:
                log.info("learner says the run is over: shutting down")
                self.stop_event.set()
            elif msg.kind == Kind.ERROR:
                log.warning("learner: %s", msg.meta.get("error"))

    def _params(self) -> None:
        msg, bad = drain_latest(self.sub)
        self.bad_params += bad
        if msg is None:
            return
        if msg.kind == Kind.SHUTDOWN:
            self.stop_event.set()
        elif msg.kind == Kind.PARAMETERS:
            self.pending_params = self.last_params = msg
            self.need = (str(msg.meta.get("run", "")), read_need(msg.meta))
            self.standing = (self.need[0], read_standing(msg.meta))
            if (self.task is not None and msg.policy_version == self.task.policy.version
                    and counts_as_republish(self._needed(self.need[0]))):
                # the learner re-publishes unchanged weights only when it has waited a second without a
                # full batch: it needs more unrolls before it can update (see actors.param_wait)
                self.republished += 1

    def _needed(self, run: str) -> Optional[bool]:
        """Whether the newest weights say the learner needs our next unroll of ``run`` (actors.param_wait)."""
        said, need = self.need
        return is_needed(need, self.name, self.sent_by_run.get(run, 0) - 1) if said == run else None

    def _apply_params(self) -> None:
        """Load the newest published weights into the current task's policy. An evaluation job keeps the
        weights it started with: a round measures one version of the policy, not the versions training
        publishes while its episodes run (the newest weights stay pending for the next job)."""
        msg, task = self.pending_params, self.task
        if msg is None or task is None or msg.meta.get("run") != task.asg.run:
            return
        if task.mode == "eval" and task.policy.version >= 0:
            return
        if msg.policy_version != task.policy.version:
            try:
                task.policy.load(msg.arrays, msg.policy_version)
            except ValueError as exc:
                self.bad_params += 1
                log.warning("ignored published parameters: %s", exc)
        self.pending_params = None

    def _sync_task(self) -> None:
        """Apply the current assignment at an unroll boundary (rebuild envs/policy if it changed)."""
        asg = self.assignment
        key = task_key(asg)
        if self.task is not None and key != self.task.key:
            self._leave_task()
        if asg is not None and self.task is None:
            resumed = self.parked.take(asg, int(self.envs_override or asg.envs)) if asg.mode == "train" else None
            if resumed is not None:
                log.debug("resuming %s (%s, run %s) where it stopped", asg.task, asg.env_id, asg.run)
                resumed.rebind(asg)
                self.task = resumed
                self.pending_params = self.last_params  # its weights are older than the newest ones
            else:
                if asg.mode == "eval" and asg.eval is not None:
                    log.info("evaluating %s (run %s, round of step %s)", ", ".join(
                        [asg.task, *(t.task for t in asg.eval.also)]), asg.run, f"{asg.eval.round:,}")
                    self.task = make_task(asg, self.actor_id, self.incarnation, self.envs_override, self.eval_spares)
                    self._close_spares()  # what this job did not play on
                else:
                    log.info("running %s (%s, run %s)", asg.task, asg.env_id, asg.run)
                    self.task = make_task(asg, self.actor_id, self.incarnation, self.envs_override)
        elif asg is not None and self.task is not None:
            self.task.asg = asg  # same task: pick up e.g. a new smoothness weight
            self.task.set_smoothness(asg.smoothness_weight)

    # -- main loop ---------------------------------------------------------------------------------
    def run(self) -> int:
        """Run until SHUTDOWN or a signal; returns the process exit code."""
        import torch

        torch.set_num_threads(self.threads)
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: self.stop_event.set())
        self.control.start()
        try:
            while not self.stop_event.is_set():
                self._events()
                c = clock()
                self._params()
                self.cpu.lap("params", c)
                if self.stop_event.is_set():
                    break
                self._sync_task()
                c = clock()
                self._apply_params()
                self.cpu.lap("params", c)
                if self.task is None or self.task.policy.version < 0 or not self.control.connected.is_set():
                    self.sub.poll(20)  # wakes as soon as parameters arrive (control events: within 20 ms)
                    continue
                if isinstance(self.task, EvalGroup):
                    if self.task.eval_done:
                        self.stop_event.wait(0.05)
                    else:
                        self._evaluate(self.task)
                elif self._await_new_params(self.task):
                    self._unroll(self.task)
        finally:
            self.control.stop(goodbye={"sent": self.sent, "steps": self.steps, "sent_by_run": dict(self.sent_by_run)})
            self._close_task()
            self.parked.close_all()
            self.push.close(linger=2000)
            self.sub.close(0)
            self.ctx.term()
        log.info("actor %s stopped after %d unrolls (%d steps)", self.name, self.sent, self.steps)
        return 0

    def _evaluate(self, group: EvalGroup) -> None:
        """Run T steps of the job's evaluation episodes (nothing is sent for training) and report, per task,
        the episodes that finished, as they finish, each tagged with its mode; the job is done when every
        task has played its plan (:mod:`actors.evaluation`: M episodes per mode; the learner reassigns this
        actor then). A job of several tasks steps them in one batched forward (:mod:`actors.eval_group`)."""
        taken, finished = group.play(group.T, self.cpu)
        self.steps += taken
        for task, episodes in finished.items():
            report = EvalReport(group.asg.run, group.eval.round, task, tuple(episodes))
            self.control.post(Message(Kind.METRICS, sender=self.name, incarnation=self.incarnation,
                                      policy_version=group.policy.version, meta={"eval": report.to_wire()}))

    def _await_new_params(self, task: ActorTask) -> bool:
        """``param_wait_s > 0`` (``actors.wait_for_new_params``): before an unroll, wait until the rule of
        :mod:`actors.param_wait` lets it start: weights newer than those of this actor's previous unroll
        (whichever task it was on) unless the learner still holds that unroll for its next batch, or two
        re-publishes of unchanged weights that still list this actor as needed; after ``param_wait_s`` at
        the latest. False: do not unroll now (stopping, or reassigned: the main loop rebuilds the task first)."""
        wait_s = task.asg.param_wait_s
        run, last = self.last_unroll
        if wait_s <= 0 or last < 0 or run != task.asg.run:
            return True
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            if self._may_start(task, run, last):
                break
            if self.stop_event.wait(0.002):
                return False
            self._events()
            self._params()
            self._apply_params()
            if task_key(self.assignment) != task.key or self.stop_event.is_set():
                return False
        return True

    def _may_start(self, task: ActorTask, run: str, last: int) -> bool:
        """The rule of :mod:`actors.param_wait` now: with ``lead_unrolls`` > 0 and a learner that says where
        our unrolls stand, at most that many outstanding; otherwise the on-policy ``need`` rule."""
        republished = self.republished - self.republished_at_send
        if task.asg.lead_unrolls > 0:
            said, standing = self.standing
            pending = outstanding(standing if said == run else None, self.name, self.sent_by_run.get(run, 0) - 1)
            ok = may_lead(pending, task.asg.lead_unrolls, republished)
            if ok is not None:
                return ok
        return may_unroll(task.policy.version, last, self._needed(run), republished)

    def _unroll(self, task: ActorTask) -> None:
        T, E = task.T, task.E
        head = task.policy.model.head
        actions = np.empty((T, E), np.int64) if head == "categorical" else np.empty(
            (T, E, task.policy.model.num_actions), np.float32)
        logp = np.empty((T, E), np.float32)
        rewards = np.empty((T, E), np.float32)
        term = np.empty((T, E), bool)
        trunc = np.empty((T, E), bool)
        trunc_obs, trunc_idx, episodes = [], [], []
        version = task.policy.version
        self.last_unroll = (task.asg.run, version)
        core = task.policy.core_state(E)  # a recurrent core's state before obs[0] (None: feed-forward)
        cpu = self.cpu
        for t in range(T):
            c = clock()
            a, lp, out = task.policy.act(task.obs[t])
            local = task.union.to_local(task.asg.env_id, a) if task.union is not None else a
            cpu.lap("inference", c)
            res = task.envs.step(local, out=task.obs[t + 1])  # the environments keep their own CPU time
            task.policy.episodes_ended(res.terminated | res.truncated)  # obs[t + 1] starts a new episode there
            r = res.reward
            if task.smooth_w:
                if task.smoother is None:
                    task.smoother = SmoothnessTracker(E, out.shape[1])
                r = r + task.smooth_w * task.smoother.reward(out)
                ended = res.terminated | res.truncated
                if ended.any():
                    task.smoother.reset(np.flatnonzero(ended))
            actions[t], logp[t], rewards[t], term[t], trunc[t] = a, lp, r, res.terminated, res.truncated
            for e, o in res.final_obs.items():
                trunc_obs.append(o)
                trunc_idx.append((t, e))
            episodes += [task.episode(ep) for ep in res.episodes]
        c = clock()
        obs_shape = task.obs.shape[2:]
        traj = Trajectory(
            run_id=task.asg.run, task=task.asg.task, sender=self.name, incarnation=self.incarnation,
            seq=self.sent_by_run.get(task.asg.run, 0),
            policy_version=version, obs=task.obs, actions=actions, behaviour_logp=logp, rewards=rewards,
            terminated=term, truncated=trunc,
            trunc_obs=np.stack(trunc_obs) if trunc_obs else np.zeros((0, *obs_shape), task.obs.dtype),
            trunc_index=np.asarray(trunc_idx, np.int32).reshape(-1, 2), mask=task.mask, actor_id=self.actor_id,
            episodes=tuple(episodes), core_state=core)
        msg = traj.to_message()
        c = cpu.lap("encode", c)
        while not self.stop_event.is_set():
            if send_with_timeout(self.push, msg, self.send_timeout_ms):
                self.republished_at_send = self.republished
                self.sent += 1
                self.sent_by_run[traj.run_id] = self.sent_by_run.get(traj.run_id, 0) + 1
                self.steps += T * E
                break
            self._events()  # learner slow or away: keep answering control while we wait
        cpu.lap("send", c)
        # zmq may still be reading the buffers: start the next unroll from a fresh buffer
        nxt = np.empty_like(task.obs)
        nxt[0] = task.obs[T]
        task.obs = nxt
