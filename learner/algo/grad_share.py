"""How hard an extra loss term (EWC's penalty) pulls on the parameters, beside the rest of the loss.

A penalty's value says little about what it does to learning: the optimiser sees gradients, and RMSProp and
Adam rescale each parameter's step by that parameter's own gradient history. For an extra term with value
``P`` inside a loss ``L = L_rl + P`` this module measures, before clipping, on the gradients of one step:

- ``<name>_grad_norm``: ``||dP/dtheta||`` (all parameters as one vector);
- ``<name>_grad_share``: ``||dP/dtheta|| / ||dL/dtheta||``;
- ``<name>_grad_dominant``: the fraction of parameter entries where ``|dP/dtheta_i| > |dL_rl/dtheta_i|``,
  i.e. where the term pulls harder than the reinforcement-learning loss; under a per-parameter adaptive
  optimiser these entries move mostly as the term wants, however small its share of the whole norm.

``dP/dtheta`` is taken with :func:`torch.autograd.grad` on the term alone (its graph is the elementwise
penalty, cheap beside the network's backward); ``dL_rl/dtheta = dL/dtheta - dP/dtheta``.
"""
from __future__ import annotations

import time
from typing import Callable, Optional, Sequence

import torch


def term_gradients(value: torch.Tensor, params: Sequence[torch.Tensor]) -> Optional[list[Optional[torch.Tensor]]]:
    """``d value / d params`` without freeing the graph (the full loss is back-propagated after), or None
    where ``value`` does not depend on any parameter (e.g. EWC before its first snapshot). Entries of
    parameters the term does not touch are None."""
    if not value.requires_grad:
        return None
    return list(torch.autograd.grad(value, list(params), retain_graph=True, allow_unused=True))


def gradient_share(name: str, term_grads: Optional[Sequence[Optional[torch.Tensor]]],
                   params: Sequence[torch.Tensor]) -> dict[str, float]:
    """The three figures of the module docstring for the term ``name``, from its gradients
    (:func:`term_gradients`) and the parameters' ``.grad`` of the full loss (before clipping).
    A term with no gradients reports zeros."""
    keys = (f"{name}_grad_norm", f"{name}_grad_share", f"{name}_grad_dominant")
    if term_grads is None:
        return dict.fromkeys(keys, 0.0)
    term_sq, total_sq, dominant, entries = [], [], [], 0
    with torch.no_grad():  # sums stay tensors until the end: one device sync, not one per parameter
        for p, g_term in zip(params, term_grads):
            g_total = p.grad if p.grad is not None else torch.zeros_like(p)
            entries += p.numel()
            total_sq.append(g_total.double().square().sum())
            if g_term is not None:
                term_sq.append(g_term.double().square().sum())
                dominant.append((g_term.abs() > (g_total - g_term).abs()).sum())
        zero = torch.zeros((), dtype=torch.float64, device=params[0].device if params else None)
        sums = torch.stack([sum(x, zero) for x in (term_sq, total_sq, dominant)]).cpu().tolist()
    term_sq, total_sq, dominant = sums
    norm = term_sq ** 0.5
    share = norm / total_sq ** 0.5 if total_sq > 0 else 0.0
    return dict(zip(keys, (norm, share, dominant / entries if entries else 0.0)))


class PullSampler:
    """When to measure an extra term's pull, and the latest figures for every metrics record in between.

    Measuring costs a second backward through the penalty (+12% of a quick DPNet + EWC update with ten
    snapshots, 198 against 176 CPU-ms: ``benchmarks/ewc_pull_cost.py``), so the learner measures at
    most once every ``every_s`` seconds (its metrics interval, at most 5 s) and repeats the last measurement
    until the next. While the term is off the figures are zeros.
    """

    def __init__(self, name: str = "ewc", every_s: float = 5.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.name, self.every_s, self.clock = name, float(every_s), clock
        self.latest = gradient_share(name, None, ())
        self._due = float("-inf")

    def due(self) -> bool:
        """Whether the next update with the term on should measure its pull."""
        return self.clock() >= self._due

    def merge(self, terms: dict[str, float], measured: bool) -> None:
        """Put the latest pull into an update's ``terms``: its own if it ``measured`` (then the next is due in
        ``every_s``), zeros (and the penalty 0.0) if the term was off, else the last measurement."""
        if self.name not in terms:
            terms[self.name] = 0.0
            self.latest = gradient_share(self.name, None, ())
        elif measured and f"{self.name}_grad_share" in terms:
            self.latest = {k: terms[k] for k in self.latest}
            self._due = self.clock() + self.every_s
        terms.update(self.latest)
