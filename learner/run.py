"""One training run inside the learner: model, optimiser, curriculum controller, counters, stats.

The service (:mod:`learner.service`) owns sockets and threads; a :class:`Run` owns the learning
state and knows how to turn a batch into an update, what each actor should be doing, and how to
save itself.
"""
from __future__ import annotations

import logging
import os
import time
from collections import defaultdict, deque
from typing import Any, Optional

import numpy as np
import torch

from actors.tasks import TaskSpecLite, describe_task_set
from curricula.controller import Controller
from curricula.schema import RunConfig
from learner.batching import Batch, UnrollSpec
from learner.checkpoints import save_atomic
from learner.depth_stats import DepthStats
from learner.models import build_model
from learner.update import UpdateResult, apply_update, make_optimizer
from protocol.messages import Kind, Message

log = logging.getLogger(__name__)


def resolve_device(name: str) -> torch.device:
    """``auto`` -> the first GPU when present, else the CPU; anything else as torch reads it."""
    if name == "auto":
        if torch.cuda.is_available():
            return torch.device("cuda")
        return torch.device("cpu")
    return torch.device(name)


def task_specs(cfg: RunConfig) -> list[TaskSpecLite]:
    """The run's tasks with shared and per-task env settings merged."""
    out = []
    for t in cfg.tasks:
        kwargs = {**cfg.env.env_kwargs, **t.env_kwargs}
        out.append(TaskSpecLite(t.label, t.id, kwargs, t.max_episode_steps or cfg.env.max_episode_steps))
    return out


class EpisodeStats:
    """Running per-task episode statistics over the last ``window`` episodes, kept apart per mode."""

    def __init__(self, window: int) -> None:
        self.window = window
        self.returns: dict[tuple[str, str], deque] = defaultdict(lambda: deque(maxlen=window))
        self.success: dict[tuple[str, str], deque] = defaultdict(lambda: deque(maxlen=window))
        self.lengths: dict[tuple[str, str], deque] = defaultdict(lambda: deque(maxlen=window))
        self.count: dict[tuple[str, str], int] = defaultdict(int)

    def add(self, ep: dict[str, Any]) -> None:
        """Record one finished episode ``{"task", "return", "length", "success", "mode"}``."""
        try:
            key = (str(ep.get("mode", "train")), str(ep["task"]))
            ret, length = float(ep["return"]), int(ep["length"])
        except (KeyError, TypeError, ValueError, OverflowError):
            return
        self.returns[key].append(ret)
        self.lengths[key].append(length)
        self.success[key].append(bool(ep.get("success", False)))
        self.count[key] += 1

    def metrics(self) -> dict[str, float]:
        """``<mode>/<task>/{return,success,length,episodes}`` for every task seen."""
        out: dict[str, float] = {}
        for (mode, task), rets in self.returns.items():
            if not rets:
                continue
            out[f"{mode}/{task}/return"] = float(np.mean(rets))
            out[f"{mode}/{task}/success"] = float(np.mean(self.success[(mode, task)]))
            out[f"{mode}/{task}/length"] = float(np.mean(self.lengths[(mode, task)]))
            out[f"{mode}/{task}/episodes"] = self.count[(mode, task)]
        return out


class Run:
    """The learning state of one submitted configuration."""

    def __init__(self, run_id: str, cfg: RunConfig, run_dir: Optional[str], device: torch.device) -> None:
        self.run_id, self.cfg, self.run_dir, self.device = run_id, cfg, run_dir, device
        self.tasks = task_specs(cfg)
        self.by_label = {t.label: t for t in self.tasks}
        self.info = describe_task_set(self.tasks, cfg.env.observation)
        self.model = build_model(cfg.model, self.info.obs_space, self.info.action_space).to(device)
        o = cfg.optimizer
        self.optimizer = make_optimizer(self.model, o.name, o.lr, o.eps, o.alpha, o.momentum, o.betas, o.weight_decay)
        self.controller = Controller(cfg)
        self.spec = UnrollSpec(cfg.actors.unroll_length, tuple(self.info.obs_space.shape),
                               np.dtype(self.info.obs_space.dtype), self.model.head,
                               int(self.model.num_actions))
        self.version = 0
        self.env_steps = 0
        self.updates = 0
        self.started = time.time()
        self.episodes = EpisodeStats(cfg.learner.episode_window)
        self.lag: deque = deque(maxlen=200)
        self.last_terms: dict[str, float] = {}
        self.grad_norm = 0.0
        self.cancelled = False
        self.depth = DepthStats(seed=cfg.seed)
        self.record_every = 10  # updates between recorded (EDD) forwards
        if run_dir:
            os.makedirs(os.path.join(run_dir, "checkpoints"), exist_ok=True)

    # -- curriculum --------------------------------------------------------------------------------
    @property
    def current_task(self) -> str:
        """Label of the task being trained now."""
        return self.controller.position(self.env_steps).task.label

    @property
    def done(self) -> bool:
        """Whether the budget is spent (or the run was cancelled)."""
        return self.cancelled or self.controller.position(self.env_steps).done

    def active_tasks(self) -> frozenset:
        """Tasks whose unrolls are accepted now."""
        return frozenset({self.current_task})

    def assignment(self, actor_name: str) -> dict[str, Any]:
        """What the actor ``actor_name`` should run now (plain data, sent in WELCOME/TASK_ASSIGNMENT)."""
        t = self.by_label[self.current_task]
        a = self.cfg.actors
        return {
            "run": self.run_id, "task": t.label, "env_id": t.env_id, "env_kwargs": dict(t.env_kwargs),
            "max_episode_steps": t.max_episode_steps, "observation": self.cfg.env.observation,
            "envs": a.envs_per_actor, "unroll_length": a.unroll_length, "threads": a.threads,
            "model": dict(self.cfg.model), "spaces": self.info.space_meta(),
            "union": self.info.union.to_dict() if self.info.union is not None else None,
            "mode": "train", "seed": self.cfg.seed, "smoothness_weight": 0.0,
        }

    # -- learning ----------------------------------------------------------------------------------
    def train(self, batch: Batch) -> UpdateResult:
        """One update on ``batch``; advances the version and the step counter."""
        self.lag.extend((self.version - batch.versions).tolist())
        record = self.record_every > 0 and self.updates % self.record_every == 0
        res = apply_update(self.model, self.optimizer, batch.to(self.device), self.cfg.loss,
                           self.cfg.learner.reward_clip, self.cfg.optimizer.grad_clip, record=record)
        if record and res.output is not None:
            if not self.depth.add(res.output.record, batch.tasks, batch.obs.shape[0]):
                self.record_every = 0  # a plain network records nothing: stop asking
        self.version += 1
        self.updates += 1
        self.env_steps += batch.steps
        self.last_terms, self.grad_norm = res.terms, res.grad_norm
        if self.cfg.optimizer.lr_schedule == "linear":
            frac = max(0.0, 1.0 - self.env_steps / self.controller.total_steps)
            for g in self.optimizer.param_groups:
                g["lr"] = self.cfg.optimizer.lr * frac
        return res

    def parameters_message(self) -> Message:
        """The current weights as a PARAMETERS message (CPU arrays, one frame per tensor)."""
        arrays = {k: v.detach().to("cpu").contiguous().numpy() for k, v in self.model.state_dict().items()}
        return Message(Kind.PARAMETERS, sender="learner", seq=self.version, policy_version=self.version,
                       meta={"run": self.run_id}, arrays=arrays)

    # -- persistence -------------------------------------------------------------------------------
    def save_checkpoint(self, path: Optional[str] = None) -> Optional[str]:
        """Write the run's state atomically (write to a temporary file, then rename)."""
        if not self.run_dir and path is None:
            return None
        path = path or os.path.join(self.run_dir, "checkpoints", "latest.pt")
        state = {"run_id": self.run_id, "version": self.version, "env_steps": self.env_steps,
                 "updates": self.updates, "model": self.model.state_dict(),
                 "optimizer": self.optimizer.state_dict(), "model_config": dict(self.cfg.model),
                 "spaces": self.info.space_meta(), "torch_rng": torch.get_rng_state()}
        save_atomic(state, path)
        return path
