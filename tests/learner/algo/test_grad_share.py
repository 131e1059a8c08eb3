"""How hard EWC's penalty pulls: its gradient norm, share and dominant fraction, against a by-hand reference."""
from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import torch

from learner.algo.ewc import EWCState, ewc_penalty
from learner.algo.grad_share import gradient_share, term_gradients
from learner.algo.losses import LossConfig
from learner.algo.update import apply_update, compute_loss
from learner.models import build_model
from tests.learner.algo.test_update import _batch


def _model():
    torch.manual_seed(0)
    return build_model({"arch": "mlp", "hidden": [8]}, gym.spaces.Box(-1, 1, (3,), np.float32), gym.spaces.Discrete(4))


def _ewc(model, lam: float) -> tuple[EWCState, float]:
    """A snapshot whose Fisher covers all but the last parameter (so one parameter has no pull at all), with
    theta* away from the current parameters and a Fisher spread over three decades (some entries win)."""
    g = torch.Generator().manual_seed(3)
    names = [n for n, _ in model.named_parameters()][:-1]
    params = dict(model.named_parameters())
    fisher = {n: 10 ** (3 * torch.rand(params[n].shape, generator=g) - 2) for n in names}
    theta = {n: params[n].detach() + 0.5 * torch.randn(params[n].shape, generator=g) for n in names}
    state = EWCState()
    state.add(fisher, theta, "a", 100)
    return state, lam


def _reference(model, batch, cfg, state, lam) -> dict[str, float]:
    """Slow and plain: the RL loss's gradient from its own backward, the penalty's as lambda * F * (theta - theta*)
    per entry, then norms and counts by Python loops over the entries."""
    m = copy.deepcopy(model)
    terms, _ = compute_loss(m, batch, cfg, reward_clip=1.0)
    terms.total.backward()
    params = dict(m.named_parameters())
    rl = {n: (p.grad.flatten().tolist() if p.grad is not None else [0.0] * p.numel()) for n, p in params.items()}
    snap = state.snapshots[0]
    pull = {n: [0.0] * p.numel() for n, p in params.items()}
    for n in snap.fisher:
        f, d = snap.fisher[n].flatten().tolist(), (params[n].detach() - snap.theta_star[n]).flatten().tolist()
        pull[n] = [lam * fi * di for fi, di in zip(f, d)]
    term_sq = total_sq = 0.0
    dominant = entries = 0
    for n in params:
        for r, e in zip(rl[n], pull[n]):
            term_sq += e * e
            total_sq += (r + e) ** 2
            dominant += abs(e) > abs(r)
            entries += 1
    return {"ewc_grad_norm": term_sq ** 0.5, "ewc_grad_share": term_sq ** 0.5 / total_sq ** 0.5,
            "ewc_grad_dominant": dominant / entries}


def test_update_reports_the_penalty_pull_as_the_reference_computes_it() -> None:
    model, batch, cfg = _model(), _batch(), LossConfig(discount=0.9)
    for lam in (0.3, 30.0):  # a weak pull (a few entries dominate) and a strong one (most do)
        m = copy.deepcopy(model)
        state, lam = _ewc(m, lam)
        want = _reference(m, batch, cfg, state, lam)
        extra = (lambda mod: ("ewc", ewc_penalty(dict(mod.named_parameters()), state, lam)),)
        opt = torch.optim.SGD(m.parameters(), lr=0.01)
        got = apply_update(m, opt, batch, cfg, reward_clip=1.0, grad_clip=None, extra_losses=extra).terms
        for k, v in want.items():
            assert abs(got[k] - v) <= 1e-5 * max(1.0, abs(v)), (lam, k, got[k], v)
        assert 0.0 < got["ewc_grad_dominant"] < 1.0
    weak, strong = (_reference(copy.deepcopy(model), batch, cfg, *_ewc(copy.deepcopy(model), lam))
                    for lam in (0.3, 30.0))
    assert strong["ewc_grad_dominant"] > weak["ewc_grad_dominant"]
    assert strong["ewc_grad_share"] > weak["ewc_grad_share"]


def test_a_term_that_touches_no_parameter_reports_zeros() -> None:
    model = _model()
    params = list(model.parameters())
    assert term_gradients(torch.zeros(()), params) is None  # EWC before its first snapshot
    assert gradient_share("ewc", None, params) == {"ewc_grad_norm": 0.0, "ewc_grad_share": 0.0,
                                                   "ewc_grad_dominant": 0.0}
    # a term that depends on parameters but whose full-loss gradient is zero everywhere: share 0, not a division error
    for p in params:
        p.grad = torch.zeros_like(p)
    grads = [torch.zeros_like(p) for p in params]
    assert gradient_share("x", grads, params) == {"x_grad_norm": 0.0, "x_grad_share": 0.0, "x_grad_dominant": 0.0}


def test_the_update_without_extra_terms_reports_no_pull() -> None:
    model, batch, cfg = _model(), _batch(), LossConfig(discount=0.9)
    opt = torch.optim.SGD(model.parameters(), lr=0.01)
    terms = apply_update(model, opt, batch, cfg, reward_clip=1.0, grad_clip=None).terms
    assert not any(k.endswith("_grad_share") for k in terms)
