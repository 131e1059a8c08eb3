"""One training run inside the learner: model, optimiser, curriculum controller, continual learning.

The service (:mod:`learner.service`) owns sockets and threads; a :class:`Run` owns the learning
state: it turns batches into updates, follows the curriculum's events (EWC snapshots at task
boundaries, stage settings, network growth, evaluation rounds), decides what every actor should run,
and saves and restores itself.
"""
from __future__ import annotations

import logging
import os
import time
from collections import deque
from typing import Any, Callable, Mapping, Optional, Sequence

import numpy as np
import torch

from actors.envs.tasks import TaskSpecLite, describe_task_set
from curricula.controller import Assignment, Controller, StageStart, TaskBoundary
from curricula.schema import RunConfig
from learner.transport.batching import Batch
from learner.run.checkpoints import CheckpointError, save_atomic
from learner.run.episode_stats import EpisodeStats
from learner.run.evaluators import EvaluatorWatch
from learner.algo.continual import ContinualLearning
from learner.algo.grad_share import PullSampler
from learner.analysis.depth_stats import DepthStats
from learner.models import ModelConfig, ModelConfigError, build_model, parse_model_config
from learner.algo.algorithm import Algorithm
from learner.algo.update import UpdateResult
from protocol.assignment import EvalSpec, EvalTask, TaskAssignment
from protocol.episodes import EVAL_GREEDY, EpisodeStat, EvalReport
from protocol.messages import Kind, Message
from protocol.trajectory import TrajectorySpec

log = logging.getLogger(__name__)
STATE_FORMAT = 1


def resolve_device(name: str) -> torch.device:
    """``auto`` -> the first GPU when present, else the CPU; anything else as torch reads it."""
    return torch.device(("cuda" if torch.cuda.is_available() else "cpu") if name == "auto" else name)


def task_specs(cfg: RunConfig) -> list[TaskSpecLite]:
    """The run's tasks with shared and per-task env settings merged."""
    out = []
    for t in cfg.tasks:
        kwargs = {**cfg.env.env_kwargs, **t.env_kwargs}
        out.append(TaskSpecLite(t.label, t.id, kwargs, t.max_episode_steps or cfg.env.max_episode_steps))
    return out


class Run:
    """The learning state of one submitted configuration."""

    def __init__(self, run_id: str, cfg: RunConfig, run_dir: Optional[str], device: torch.device) -> None:
        self.run_id, self.cfg, self.run_dir, self.device = run_id, cfg, run_dir, device
        self.park_tasks = park_tasks(cfg)  # the same in every assignment of the run
        self.tasks = task_specs(cfg)
        self.by_label = {t.label: t for t in self.tasks}
        self.info = describe_task_set(self.tasks, cfg.env.observation, cfg.env.exploration_bonus)
        self.controller = Controller(cfg)
        self.model_config: ModelConfig = self.controller.model_config(0)
        self.model_rev = 0
        self.algo = Algorithm(build_model(self.model_config, self.info.obs_space, self.info.action_space).to(device),
                              cfg.loss, cfg.optimizer, cfg.learner, cfg.seed)
        # core_shapes: a recurrent model's unrolls must carry its core state, in these shapes ({}: none)
        self.spec = TrajectorySpec(cfg.actors.unroll_length, tuple(self.info.obs_space.shape),
                                   np.dtype(self.info.obs_space.dtype), self.model.head, int(self.model.num_actions),
                                   core_shapes=dict(self.model.core_shapes()))
        reg = cfg.curriculum.regularizer
        stage_regs = [s.regularizer for s in (cfg.curriculum.stages or ()) if s.regularizer.enabled]
        reg = reg if reg.enabled else (stage_regs[0] if stage_regs else None)
        self.continual = ContinualLearning.from_config(reg, seed=cfg.seed) if reg is not None else None
        self.version = 0
        self.env_steps = 0
        self.updates = 0
        self.started = time.time()
        self.training_done_at: Optional[float] = None
        self.episodes = EpisodeStats(cfg.learner.episode_window)
        self.lag: deque = deque(maxlen=200)
        self.last_terms: dict[str, float] = {}
        self.grad_norm = 0.0
        self.cancelled = False
        self.error: Optional[str] = None  # why the run failed while training (None: it did not)
        self.depth = DepthStats(seed=cfg.seed)
        self.record_every = 10  # updates between recorded (EDD) forwards
        self.pull = PullSampler("ewc", min(5.0, cfg.learner.log_every_s))  # how hard EWC pulls, sampled
        self.assignments: dict[str, Assignment] = {}
        self._sent: dict[str, TaskAssignment] = {}
        self.eval_timeout_s = 600.0
        self.evaluators = EvaluatorWatch(cfg.curriculum.evaluation.actor_timeout_s)  # silent evaluators lose jobs
        self.metrics_mark: Optional[Callable[[], Optional[int]]] = None  # metrics.jsonl length, for checkpoints
        self.metrics_bytes: Optional[int] = None  # that length in the checkpoint resumed from
        if run_dir:
            os.makedirs(os.path.join(run_dir, "checkpoints"), exist_ok=True)

    @property
    def model(self) -> torch.nn.Module:
        """The network being trained (owned by :attr:`algo`)."""
        return self.algo.model

    @property
    def optimizer(self) -> torch.optim.Optimizer:
        """The network's optimiser (owned by :attr:`algo`)."""
        return self.algo.optimizer

    # -- curriculum --------------------------------------------------------------------------------
    @property
    def current_task(self) -> str:
        """Label of the (first) task being trained now."""
        return self.controller.position(self.env_steps).task.label

    @property
    def training_done(self) -> bool:
        """Whether the training budget is spent (a final evaluation may still be running)."""
        return self.env_steps >= self.controller.total_steps

    @property
    def done(self) -> bool:
        """Budget spent and final evaluation done (or given up on), or cancelled."""
        if self.cancelled or self.controller.finished(self.env_steps):
            return True
        if self.training_done:
            self.training_done_at = self.training_done_at or time.monotonic()
            if time.monotonic() - self.training_done_at > self.eval_timeout_s:
                log.warning("the final evaluation did not complete within %.0f s; finishing without it",
                            self.eval_timeout_s)
                while self.controller.eval_pending():  # the open round, then a queued one it held back
                    self.controller.abandon_eval(f"the final evaluation did not complete within "
                                                 f"{self.eval_timeout_s:.0f} s")
                return True
        return False

    def active_tasks(self) -> frozenset:
        """Tasks whose unrolls are trained on now."""
        return frozenset() if self.training_done else self.controller.active_tasks(self.env_steps)

    def start_fresh(self) -> None:
        """Events at step 0 (an evaluation before training, the first stage's settings)."""
        self.handle_events(self.controller.advance(-1, 0))

    def reassign(self, alive: Sequence[str]) -> dict[str, TaskAssignment]:
        """New assignments for ``alive`` actors; returns the payloads of those that changed."""
        new = self.controller.assign(self.env_steps, list(alive), current=self.assignments,
                                     barred=self.evaluators.barred)
        self.evaluators.jobs(self.controller.eval_round_step, new, time.monotonic())
        self.assignments = new
        payloads = {n: self.payload(a) for n, a in new.items()}
        # compare what is sent, not the Assignment: the same eval task in a new round is a new job
        changed = {n: p for n, p in payloads.items() if self._sent.get(n) != p}
        self._sent = payloads
        return changed

    def assignment(self, actor_name: str) -> Optional[TaskAssignment]:
        """The current assignment payload of ``actor_name`` (None until one was made)."""
        a = self.assignments.get(actor_name)
        return self.payload(a) if a is not None else None

    def payload(self, a: Assignment) -> TaskAssignment:
        """Everything an actor needs to run ``a`` (``to_wire()`` of it goes in WELCOME / TASK_ASSIGNMENT)."""
        t = self.by_label[a.task]
        acfg, env, ev = self.cfg.actors, self.cfg.env, None
        if a.mode == "eval":
            # the open round's count: the final round's final_episodes, else episodes (per mode)
            also = tuple(EvalTask(x.label, x.env_id, dict(x.env_kwargs), x.max_episode_steps)
                         for x in (self.by_label[label] for label in a.also))
            ev = EvalSpec(int(self.controller.eval_round_step), int(self.controller.eval_round_episodes),
                          bool(a.greedy), bool(self.cfg.curriculum.evaluation.both_modes), also)
        return TaskAssignment(
            run=self.run_id, task=t.label, env_id=t.env_id, env_kwargs=dict(t.env_kwargs),
            max_episode_steps=t.max_episode_steps, observation=env.observation,
            envs=int(acfg.envs_per_actor), unroll_length=int(acfg.unroll_length), threads=int(acfg.threads),
            model=dict(self.model_config), model_rev=self.model_rev, spaces=self.info.space_meta(),
            union=self.info.union.to_dict() if self.info.union is not None else None, mode=a.mode,
            seed=int(self.cfg.seed), smoothness_weight=float(a.smoothness_weight),
            exploration_bonus=float(env.exploration_bonus), exploration_stop=str(env.exploration_stop),
            param_wait_s=float(acfg.param_wait_s) if acfg.wait_for_new_params else 0.0, eval=ev,
            park_tasks=self.park_tasks, lead_unrolls=int(acfg.lead_unrolls))  # 0 unless waiting (validated)

    def record_eval(self, rep: EvalReport, sender: Optional[str] = None,
                    version: Optional[int] = None) -> tuple[bool, bool]:
        """Fold an evaluator's report of this run into the open round: (pending set changed, round closed).

        A late report changes nothing. ``sender``: the reporting actor (only a task's owner counts,
        :mod:`learner.run.evaluators`); ``version``: the policy version of its episodes (the round records it)."""
        step = self.controller.eval_round_step
        if rep.run != self.run_id or step is None or rep.round != step:
            return False, False
        if sender is not None and rep.episodes:
            self.evaluators.progress(sender, time.monotonic())
        if sender is not None and not self.evaluators.counts(sender, rep.task):
            return False, False  # a second evaluator of the task: only its owner's fixed plan counts
        closed_before, changed = len(self.controller.history), False
        for ep in rep.episodes:  # mode "eval" (sampled) or EVAL_GREEDY (checked by EvalReport.from_wire)
            self.episodes.add(EpisodeStat(rep.task, ep.episode_return, ep.length, ep.success, ep.mode, ep.extras))
            changed |= self.controller.record_eval(rep.task, ep.episode_return, ep.success,
                                                   greedy=ep.mode == EVAL_GREEDY, version=version,
                                                   length=ep.length)
        return changed, len(self.controller.history) > closed_before

    def watch_evaluators(self, alive: Sequence[str]) -> bool:
        """Take evaluation jobs from actors silent for ``evaluation.actor_timeout_s`` (see
        :mod:`learner.run.evaluators`); close the round, incomplete, when no live actor is left to run it.
        Returns whether the assignments must be recomputed."""
        if not self.controller.eval_pending():
            return False
        late = self.evaluators.expire(time.monotonic())
        if late:
            log.warning("evaluation: %s produced no evaluation episodes within %.0f s; their jobs go to other "
                        "actors", ", ".join(late), self.evaluators.timeout_s)
        if self.evaluators.nobody_left(alive) and self.controller.pending_eval_tasks():
            names = sorted(alive)
            who = ", ".join(names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")
            self.controller.abandon_eval(f"no live actor produced evaluation episodes within "
                                         f"{self.evaluators.timeout_s:g} s (timed out: {who})")
            return True
        return bool(late)

    def handle_events(self, events: Sequence[Any]) -> bool:
        """Apply curriculum events in order; returns whether assignments must be recomputed."""
        for e in events:
            if isinstance(e, TaskBoundary):
                if e.snapshot and self.continual is not None:
                    name = e.finished[0] if len(e.finished) == 1 else self.controller.segments[e.index].name
                    self.continual.snapshot(self.model, tuple(e.finished), name, e.at_step, self.device)
                if e.started:
                    log.info("curriculum: now training %s (step %s)", ", ".join(e.started), f"{e.at_step:,}")
            elif isinstance(e, StageStart):
                log.info("curriculum: stage %s starts at step %s", e.name, f"{e.at_step:,}")
                if e.grow is not None:
                    self._grow(e.at_step)
                self._apply_settings(e.settings)
        return bool(events)

    def _apply_settings(self, settings: Any) -> None:
        self.algo.apply_stage(settings.weight_decay, settings.lr)

    def _grow(self, at_step: int) -> None:
        from learner.models.growth import grow_dpnet
        from learner.models.normalize import NormalizedActorCritic

        new_cfg = self.controller.model_config(at_step)
        inner = self.model.inner if isinstance(self.model, NormalizedActorCritic) else self.model
        grown = grow_dpnet(inner, {"arch": new_cfg.arch, **new_cfg.arch_params()})
        if isinstance(self.model, NormalizedActorCritic):
            wrapper = self.model
            wrapper.inner = grown
            grown = wrapper
        self.algo.rebuild(grown.to(self.device))
        self.model_config, self.model_rev = new_cfg, self.model_rev + 1
        n = sum(p.numel() for p in self.model.parameters())
        log.info("grew the network into a DPNet at step %s (%d parameters); optimiser rebuilt", f"{at_step:,}", n)

    # -- learning ----------------------------------------------------------------------------------
    def train(self, batch: Batch) -> tuple[UpdateResult, list[Any]]:
        """One update on ``batch``; returns it and the curriculum events it crossed."""
        self.lag.extend((self.version - batch.versions).tolist())
        record = self.record_every > 0 and self.updates % self.record_every == 0
        batch = batch.to(self.device)
        extra = ()
        if self.continual is not None:
            self.continual.observe(batch)
            if self.controller.regularizer_active(self.env_steps):
                extra = (self.continual.extra_loss(),)
        pull = bool(extra) and self.pull.due()
        res = self.algo.update(batch, extra_losses=extra, record=record, pull=pull)
        if record and res.output is not None:
            if not self.depth.add(res.output.record, batch.tasks, batch.obs.shape[0]):
                self.record_every = 0  # a plain network records nothing: stop asking
        before = self.env_steps
        self.version, self.updates = self.version + 1, self.updates + 1
        self.env_steps += batch.steps
        self.last_terms, self.grad_norm = res.terms, res.grad_norm
        if self.continual is not None:  # the same columns while the penalty is off
            self.pull.merge(self.last_terms, measured=pull)
        self.algo.schedule(self.env_steps / self.controller.total_steps,
                           self.controller.stage_settings(self.env_steps).lr)
        self.last_terms["lr"] = self.algo.lr
        return res, self.controller.advance(before, self.env_steps)

    def parameters_message(self, need: Optional[Mapping[str, int]] = None,
                           standing: Optional[Mapping[str, tuple[int, int]]] = None) -> Message:
        """The current weights as a PARAMETERS message (CPU arrays, one frame per tensor). ``need``: the
        training actors whose next unroll the learner wants now, each with the sequence number of its newest
        unroll received (on-policy runs; :func:`learner.run.on_policy.needed_actors`). ``standing``: every
        training actor's newest sequence number received and unrolls held untrained (actors with
        ``lead_unrolls``; :func:`learner.run.on_policy.standing_of`)."""
        arrays = {k: v.detach().to("cpu").contiguous().numpy() for k, v in self.model.state_dict().items()}
        meta: dict[str, Any] = {"run": self.run_id, "model_rev": self.model_rev}
        if need is not None:
            meta["need"] = dict(need)
        if standing is not None:
            meta["standing"] = {k: [int(v[0]), int(v[1])] for k, v in standing.items()}
        return Message(Kind.PARAMETERS, sender="learner", seq=self.version, policy_version=self.version,
                       meta=meta, arrays=arrays)

    # -- persistence -------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """The whole run state as plain data (loads with ``torch.load(weights_only=True)``)."""
        return {
            "format": STATE_FORMAT, "run_id": self.run_id, "version": self.version, "env_steps": self.env_steps,
            "updates": self.updates, "model": self.model.state_dict(), "optimizer": self.optimizer.state_dict(),
            "shuffle": self.algo.shuffle.get_state(),
            "model_config": self.model_config.to_mapping(), "model_rev": self.model_rev,
            "spaces": self.info.space_meta(),
            "controller": self.controller.state_dict(),
            "continual": self.continual.state_dict() if self.continual is not None else None,
            "depth": self.depth.state_dict(), "wall_s": time.time() - self.started,
            "metrics_bytes": self.metrics_mark() if self.metrics_mark is not None else None,
            "rng": {"torch": torch.get_rng_state()},
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Continue from :meth:`state_dict` output (raises CheckpointError if it does not fit this run)."""
        if state.get("format") != STATE_FORMAT:
            raise CheckpointError(f"checkpoint format {state.get('format')!r} is not {STATE_FORMAT}")
        try:
            self.controller.load_state_dict(state["controller"])
        except ValueError as exc:
            raise CheckpointError(f"the checkpoint does not belong to this curriculum: {exc}") from None
        try:
            self.model_config = parse_model_config(state["model_config"])
        except ModelConfigError as exc:
            raise CheckpointError(f"the checkpoint's model block is invalid: {exc}") from None
        self.model_rev = int(state["model_rev"])
        model = build_model(self.model_config, self.info.obs_space, self.info.action_space).to(self.device)
        try:
            model.load_state_dict(state["model"])
        except RuntimeError as exc:
            raise CheckpointError(f"the checkpoint's weights do not fit the model: {exc}") from None
        self.algo.rebuild(model)
        self.algo.load_state_dict(state)
        self.version, self.env_steps, self.updates = int(state["version"]), int(state["env_steps"]), int(state["updates"])
        if self.continual is not None and state.get("continual"):
            self.continual.load_state_dict(state["continual"])
        self.depth.load_state_dict(state.get("depth") or {})
        self.metrics_bytes = state.get("metrics_bytes")  # learner.run.resume cuts metrics.jsonl back to it
        self.started = time.time() - float(state.get("wall_s", 0.0))
        rng = state.get("rng") or {}
        if "torch" in rng:
            torch.set_rng_state(rng["torch"])

    def save_checkpoint(self, path: Optional[str] = None) -> Optional[str]:
        """Write the run's state atomically (write to a temporary file, then rename)."""
        if not self.run_dir and path is None:
            return None
        path = path or os.path.join(self.run_dir, "checkpoints", "latest.pt")
        save_atomic(self.state_dict(), path)
        return path


def park_tasks(cfg: Any) -> int:
    """``actors.park_tasks``, or when null the task count of the largest rotating stage (0 without one): an
    actor rotating over a stage's tasks keeps every one of them alive, so each resumes where it stopped."""
    if cfg.actors.park_tasks is not None:
        return int(cfg.actors.park_tasks)
    cur = cfg.curriculum
    stages = cur.stages if cur.staged else ()
    return max((len(st.tasks) for st in stages if st.rotate_every_steps), default=0)
