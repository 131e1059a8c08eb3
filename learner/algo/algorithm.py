"""The learning rule of a run as one object: the network, its optimiser, the update and the schedules.

Like rsl_rl's ``PPO``, :class:`Algorithm` owns what one update needs and nothing of the run around it:
the model and the optimiser built for it, the minibatch shuffling generator, the loss and optimiser
settings, and the learning-rate schedules (a stage's base lr and weight decay, the linear decay over
the budget, rsl_rl's adaptive-KL rule after every gradient step). The run (:mod:`learner.run.state`)
decides *when* to update and what extra losses (EWC) apply; the algorithm decides *how*.

``update`` computes the V-trace targets once per batch and takes ``epochs x minibatches`` gradient
steps (:func:`learner.algo.update.apply_update`); a network that grows (plain MLP -> DPNet) or is
restored from a checkpoint is swapped in with :meth:`Algorithm.rebuild`, which makes a fresh optimiser
for the new parameter set.
"""
from __future__ import annotations

from typing import Any, Callable, Mapping, Optional, Sequence

import torch

from curricula.schema_learning import LearnerConfig, LossConfig, OptimizerConfig
from learner.algo.update import UpdateResult, adapt_lr_to_kl, apply_update, make_optimizer, set_base_lr
from learner.models.base import ActorCritic
from learner.transport.batching import Batch
from protocol.cputime import CpuLedger


class Algorithm:
    """V-trace actor-critic (IMPALA; PPO-clip, epochs and minibatches as configured) on one network."""

    def __init__(self, model: ActorCritic, loss: LossConfig, optimizer: OptimizerConfig, learner: LearnerConfig,
                 seed: int) -> None:
        self.loss_cfg, self.opt_cfg, self.learner_cfg = loss, optimizer, learner
        self.model = model
        self.optimizer = self._make_optimizer()
        self.shuffle = torch.Generator().manual_seed(int(seed))  # minibatch order (learner.minibatches)
        self.cpu: Optional[CpuLedger] = None  # a CPU-time ledger charged with backward and optimizer time

    def _make_optimizer(self) -> torch.optim.Optimizer:
        o = self.opt_cfg
        return make_optimizer(self.model, o.name, o.lr, o.eps, o.alpha, o.momentum, o.betas, o.weight_decay,
                              o.critic_lr_scale, o.gate_lr_scale, o.gate_eps)

    def rebuild(self, model: ActorCritic) -> None:
        """Train ``model`` from now on (grown or restored) with a fresh optimiser for its parameters."""
        self.model = model
        self.optimizer = self._make_optimizer()

    @property
    def lr(self) -> float:
        """The learning rate of the first parameter group (the actor's)."""
        return float(self.optimizer.param_groups[0]["lr"])

    def update(self, batch: Batch, extra_losses: Sequence[Callable[[], torch.Tensor]] = (),
               record: bool = False, pull: bool = False) -> UpdateResult:
        """One update on ``batch`` (already on the model's device): targets, gradient steps, KL-adapted lr
        (``pull``: also measure the extra terms' pull, :func:`learner.algo.update.apply_update`)."""
        ocfg, lcfg = self.opt_cfg, self.learner_cfg
        adapt: Optional[Callable[[Mapping[str, float]], Any]] = None
        if ocfg.lr_schedule == "adaptive-kl":  # rsl_rl adapts after every gradient step (minibatch)
            adapt = lambda terms: adapt_lr_to_kl(self.optimizer, terms["approx_kl"], ocfg.desired_kl)  # noqa: E731
        return apply_update(self.model, self.optimizer, batch, self.loss_cfg, lcfg.reward_clip, ocfg.grad_clip,
                            extra_losses=extra_losses, record=record, epochs=lcfg.epochs,
                            minibatches=lcfg.minibatches, after_step=adapt, generator=self.shuffle,
                            minibatch_unit=lcfg.minibatch_unit, cpu=self.cpu, pull=pull)

    def apply_stage(self, weight_decay: float, lr: float) -> None:
        """A stage's settings: its weight decay on every group and its base learning rate."""
        for g in self.optimizer.param_groups:
            g["weight_decay"] = weight_decay
        set_base_lr(self.optimizer, lr)

    def schedule(self, progress: float, stage_lr: float) -> None:
        """After an update: the linear schedule decays the stage's lr to 0 over the budget (``progress``
        in [0, 1]); the constant and adaptive-KL schedules leave it alone here."""
        if self.opt_cfg.lr_schedule == "linear":
            set_base_lr(self.optimizer, stage_lr * max(0.0, 1.0 - progress))

    def state_dict(self) -> dict[str, Any]:
        """The optimiser state (the model's weights are saved by the run with its config)."""
        return {"optimizer": self.optimizer.state_dict(), "shuffle": self.shuffle.get_state()}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`state_dict` output (call after :meth:`rebuild` with the restored model)."""
        self.optimizer.load_state_dict(state["optimizer"])
        if state.get("shuffle") is not None:
            self.shuffle.set_state(state["shuffle"])
