"""How hard EWC's penalty pulls: its gradient norm, share and dominant fraction, against a by-hand reference."""
from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import torch

from learner.algo.ewc import EWCState, ewc_penalty
from learner.algo.grad_share import PullSampler, gradient_share, term_gradients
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
        got = apply_update(m, opt, batch, cfg, reward_clip=1.0, grad_clip=None, extra_losses=extra, pull=True).terms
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


def test_the_pull_is_measured_only_when_asked_and_on_the_first_of_several_steps() -> None:
    model, batch, cfg = _model(), _batch(), LossConfig(discount=0.9)
    state, lam = _ewc(model, 30.0)
    want = _reference(model, batch, cfg, state, lam)
    extra = (lambda mod: ("ewc", ewc_penalty(dict(mod.named_parameters()), state, lam)),)
    off = apply_update(copy.deepcopy(model), torch.optim.SGD(model.parameters(), lr=0.0), batch, cfg, 1.0, None,
                       extra_losses=extra).terms
    assert "ewc" in off and not any(k.startswith("ewc_grad_") for k in off)
    m = copy.deepcopy(model)
    # two epochs x two minibatches: targets fixed before the first step, the pull from that first step alone
    many = apply_update(m, torch.optim.SGD(m.parameters(), lr=0.05), batch, cfg, 1.0, None, extra_losses=extra,
                        epochs=2, minibatches=2, minibatch_unit="columns", generator=torch.Generator().manual_seed(0),
                        pull=True).terms
    assert many["gradient_steps"] == 4.0
    assert 0.0 < many["ewc_grad_share"] < 1.0 and 0.0 < many["ewc_grad_dominant"] < 1.0
    # the first step's minibatch is half the columns, so its figures differ from the whole batch's reference
    assert many["ewc_grad_norm"] != want["ewc_grad_norm"] or many["ewc_grad_share"] != want["ewc_grad_share"]


def test_the_sampler_measures_once_per_interval_and_repeats_the_last_figures() -> None:
    now = [0.0]
    s = PullSampler("ewc", every_s=1.0, clock=lambda: now[0])
    off = {"pg": 1.0}
    s.merge(off, measured=False)  # the penalty is off: zeros, and the penalty itself 0.0
    assert off == {"pg": 1.0, "ewc": 0.0, "ewc_grad_norm": 0.0, "ewc_grad_share": 0.0, "ewc_grad_dominant": 0.0}
    assert s.due()
    first = {"ewc": 2.0, "ewc_grad_norm": 3.0, "ewc_grad_share": 0.2, "ewc_grad_dominant": 0.01}
    s.merge(first, measured=True)
    assert not s.due()
    now[0] = 0.5
    between = {"ewc": 2.5}
    s.merge(between, measured=False)  # not measured: the last measurement, the penalty's own value kept
    assert between == {"ewc": 2.5, "ewc_grad_norm": 3.0, "ewc_grad_share": 0.2, "ewc_grad_dominant": 0.01}
    now[0] = 1.0
    assert s.due()
    s.merge({"ewc": 2.6, "ewc_grad_norm": 4.0, "ewc_grad_share": 0.3, "ewc_grad_dominant": 0.02}, measured=True)
    again = {"ewc": 2.7}
    s.merge(again, measured=False)
    assert again["ewc_grad_share"] == 0.3
    later = {}
    s.merge(later, measured=False)  # off again (a new stage without EWC): back to zeros
    assert later["ewc_grad_share"] == 0.0 and later["ewc"] == 0.0
