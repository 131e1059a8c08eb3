"""Tests for learner.algo.ewc: diagonal Fisher against closed forms, penalty, online EWC, checkpoints."""

from __future__ import annotations

import io

import pytest
import torch
from torch.func import functional_call

from learner.algo.ewc import EWCState, diagonal_fisher, ewc_penalty

D = torch.float64  # everything in float64, passed explicitly (no global default-dtype change)


def T(v) -> torch.Tensor:
    return torch.tensor(v, dtype=D)


def linear_logits(params: dict[str, torch.Tensor], obs: torch.Tensor) -> torch.Tensor:
    return obs @ params["W"].T + params["b"]


def gaussian_head(params: dict[str, torch.Tensor], obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    return obs @ params["W"].T, params["log_std"]


def gaussian_state_std(params: dict[str, torch.Tensor], obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    return obs @ params["W"].T, obs @ params["V"].T


@pytest.fixture
def cat_setup() -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    params = {"W": 0.7 * torch.randn(3, 2, generator=g, dtype=D), "b": T([0.2, -0.5, 0.1])}
    states = T([[1.0, 0.5], [-0.3, 2.0], [0.8, -1.2], [0.0, 0.4]])
    return params, states


def closed_form_categorical(params, states, mask=None):
    """d log pi(a)/d logits = onehot(a) - pi, so F_logit_j = E_a (delta_aj - pi_j)^2 = pi_j (1 - pi_j)."""
    logits = linear_logits(params, states)
    if mask is not None:
        logits = logits.masked_fill(~mask, float("-inf"))
    pi = torch.softmax(logits, -1)  # [S, A]; exactly 0 where illegal
    v = pi * (1 - pi)
    return {"W": (v[:, :, None] * states[:, None, :] ** 2).mean(0), "b": v.mean(0)}


def slow_reference(model_fn, params, states, mask=None):
    """Double loop over states and actions with autograd, float64: sum_a pi_a (d log pi_a)^2."""
    out = {k: torch.zeros_like(v) for k, v in params.items()}
    for i in range(states.shape[0]):
        for a in range(3):
            p = {k: v.clone().requires_grad_(True) for k, v in params.items()}
            logits = model_fn(p, states[i : i + 1])[0]
            if mask is not None:
                logits = logits.masked_fill(~mask[i], -1e300)
            logp = torch.log_softmax(logits, -1)
            prob = float(logp[a].detach().exp())
            if prob == 0.0:
                continue
            grads = torch.autograd.grad(logp[a], list(p.values()))
            for k, gk in zip(p, grads):
                out[k] += prob * gk**2
    return {k: v / states.shape[0] for k, v in out.items()}


def assert_dicts_close(a, b, **kw):
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], **kw)


def test_expected_categorical_matches_closed_form(cat_setup) -> None:
    params, states = cat_setup
    want = closed_form_categorical(params, states)
    for vectorise in (True, False):
        got = diagonal_fisher(linear_logits, params, [states[:2], states[2:]], vectorise=vectorise)
        assert_dicts_close(got, want)
    assert_dicts_close(want, slow_reference(linear_logits, params, states))


def test_num_states_caps_the_states_used(cat_setup) -> None:
    params, states = cat_setup
    got = diagonal_fisher(linear_logits, params, [states[:3], states[3:]], num_states=2)
    assert_dicts_close(got, closed_form_categorical(params, states[:2]))


def test_masked_categorical(cat_setup) -> None:
    params, states = cat_setup
    mask = torch.tensor([[True, False, True], [True, True, False], [False, True, True], [True, True, True]])
    want = closed_form_categorical(params, states, mask)
    got = diagonal_fisher(linear_logits, params, [{"obs": states, "action_mask": mask}])
    assert_dicts_close(got, want)
    assert_dicts_close(got, slow_reference(linear_logits, params, states, mask))
    got_loop = diagonal_fisher(linear_logits, params, [{"obs": states, "action_mask": mask}], vectorise=False)
    assert_dicts_close(got_loop, want)
    # An action illegal in every state has zero Fisher in its logit row.
    all_but_1 = torch.tensor([[True, False, True]]).expand(4, 3)
    f = diagonal_fisher(linear_logits, params, [{"obs": states, "action_mask": all_but_1}])
    assert torch.all(f["W"][1] == 0) and f["b"][1] == 0
    assert torch.all(torch.isfinite(f["W"])) and f["W"][0].abs().sum() > 0
    # Masking changes the result (the test can fail).
    assert not torch.allclose(got["b"], closed_form_categorical(params, states)["b"])


def test_gaussian_expected_closed_form() -> None:
    states = T([[1.0, 0.5], [-0.3, 2.0], [0.8, -1.2]])
    params = {"W": T([[0.3, -0.2], [0.5, 0.1]]), "log_std": T([-0.5, 0.3])}
    got = diagonal_fisher(gaussian_head, params, [states], policy="gaussian")
    # mean_k = W_k . s: d log N / d mean = (a - mu) / sigma^2 -> E = 1 / sigma^2; d/d log_std -> E = 2.
    inv_var = torch.exp(-2 * params["log_std"])
    want = {"W": inv_var[:, None] * (states**2).mean(0)[None, :], "log_std": 2 * torch.ones(2, dtype=D)}
    assert_dicts_close(got, want)
    # State-dependent log_std = V s: F_V = 2 E[s^2].
    params2 = {"W": params["W"], "V": T([[0.1, 0.0], [-0.2, 0.05]])}
    got2 = diagonal_fisher(gaussian_state_std, params2, [states], policy="gaussian", vectorise=False)
    sig2 = torch.exp(2 * states @ params2["V"].T)  # [S, K]
    want_w = ((states[:, None, :] ** 2) / sig2[:, :, None]).mean(0)
    assert_dicts_close(got2, {"W": want_w, "V": 2 * (states**2).mean(0).expand(2, 2)})


def test_sampled_converges_to_expected(cat_setup) -> None:
    params, states = cat_setup
    g = torch.Generator().manual_seed(1)
    exact = diagonal_fisher(linear_logits, params, [states])
    approx = diagonal_fisher(linear_logits, params, [states], estimator="sampled", action_samples=4000, generator=g)
    for k in exact:
        torch.testing.assert_close(approx[k], exact[k], rtol=0.06, atol=1e-3)
    few = diagonal_fisher(linear_logits, params, [states], estimator="sampled", action_samples=1,
                          generator=torch.Generator().manual_seed(1))
    assert not torch.allclose(few["b"], exact["b"], rtol=0.06)

    gparams = {"W": T([[0.3, -0.2], [0.5, 0.1]]), "log_std": T([-0.5, 0.3])}
    gexact = diagonal_fisher(gaussian_head, gparams, [states], policy="gaussian")
    gapprox = diagonal_fisher(gaussian_head, gparams, [states], policy="gaussian", estimator="sampled",
                              action_samples=4000, generator=torch.Generator().manual_seed(2))
    for k in gexact:
        torch.testing.assert_close(gapprox[k], gexact[k], rtol=0.08, atol=1e-3)


def test_vmap_equals_loop_on_mlp_module() -> None:
    torch.manual_seed(3)
    net = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.Tanh(), torch.nn.Linear(8, 5)).double()
    params = dict(net.named_parameters())

    def model_fn(p, obs):
        return functional_call(net, p, (obs,))

    states = torch.randn(6, 4, dtype=D)
    mask = torch.rand(6, 5) > 0.3
    mask[:, 0] = True
    batches = [{"obs": states, "action_mask": mask}]
    for est in ("expected", "sampled"):
        fast = diagonal_fisher(model_fn, params, batches, estimator=est, action_samples=3, chunk_size=4,
                               generator=torch.Generator().manual_seed(5))
        slow = diagonal_fisher(model_fn, params, batches, estimator=est, action_samples=3, vectorise=False,
                               generator=torch.Generator().manual_seed(5))
        assert_dicts_close(fast, slow)
        assert all(not v.requires_grad for v in fast.values())
    assert_dicts_close(diagonal_fisher(model_fn, params, batches), slow_reference_mlp(model_fn, params, states, mask))


def slow_reference_mlp(model_fn, params, states, mask):
    out = {k: torch.zeros_like(v) for k, v in params.items()}
    for i in range(states.shape[0]):
        for a in range(5):
            if not mask[i, a]:
                continue
            p = {k: v.detach().clone().requires_grad_(True) for k, v in params.items()}
            logp = torch.log_softmax(model_fn(p, states[i : i + 1])[0].masked_fill(~mask[i], -1e300), -1)
            gs = torch.autograd.grad(logp[a], list(p.values()))
            for k, gk in zip(p, gs):
                out[k] += float(logp[a].detach().exp()) * gk**2
    return {k: v / states.shape[0] for k, v in out.items()}


def test_normalise(cat_setup) -> None:
    params, states = cat_setup
    raw = diagonal_fisher(linear_logits, params, [states])
    peak = max(float(v.max()) for v in raw.values())
    by_max = diagonal_fisher(linear_logits, params, [states], normalise="max")
    assert_dicts_close(by_max, {k: v / peak for k, v in raw.items()})
    assert max(float(v.max()) for v in by_max.values()) == pytest.approx(1.0)
    by_norm = diagonal_fisher(linear_logits, params, [states], normalise="norm")
    assert_dicts_close(by_norm, {k: v / torch.linalg.vector_norm(v) for k, v in raw.items()})
    with pytest.raises(ValueError, match="normalise"):
        diagonal_fisher(linear_logits, params, [states], normalise="l1")


def test_argument_errors(cat_setup) -> None:
    params, states = cat_setup
    with pytest.raises(ValueError, match="policy"):
        diagonal_fisher(linear_logits, params, [states], policy="beta")
    with pytest.raises(ValueError, match="estimator"):
        diagonal_fisher(linear_logits, params, [states], estimator="empirical")
    with pytest.raises(ValueError, match="at least one state"):
        diagonal_fisher(linear_logits, params, [])


# ------------------------------------------------------------------------------------------ penalty


def _p(**kw):
    return {k: T(v) for k, v in kw.items()}


def test_penalty_and_gradient_by_hand() -> None:
    state = EWCState()
    state.add(_p(w=[2.0, 0.5], b=[3.0]), _p(w=[1.0, -1.0], b=[0.0]), task="A", steps=100)
    theta = {k: v.clone().requires_grad_(True) for k, v in _p(w=[1.5, 1.0], b=[-2.0]).items()}
    lam = 10.0
    pen = ewc_penalty(theta, state, lam)
    # lam/2 * (2*0.25 + 0.5*4 + 3*4) = 5 * 14.5
    assert float(pen.detach()) == pytest.approx(72.5)
    pen.backward()
    torch.testing.assert_close(theta["w"].grad, T([lam * 2.0 * 0.5, lam * 0.5 * 2.0]))
    torch.testing.assert_close(theta["b"].grad, T([lam * 3.0 * -2.0]))


def test_multiple_snapshots_sum_and_missing_params_are_zero() -> None:
    state = EWCState()
    state.add(_p(w=[1.0]), _p(w=[0.0]), task="A", steps=10)
    state.add(_p(w=[2.0], branch=[4.0]), _p(w=[1.0], branch=[1.0]), task="B", steps=20)
    theta = _p(w=[3.0], grown=[100.0])  # 'grown' is absent from all snapshots; 'branch' absent from theta
    # 0.5 * (1*9 + 2*4) = 8.5
    assert float(ewc_penalty(theta, state, 1.0)) == pytest.approx(8.5)
    assert float(ewc_penalty(_p(grown=[5.0]), state, 1.0)) == 0.0
    assert float(ewc_penalty(theta, EWCState(), 1.0)) == 0.0
    with pytest.raises(ValueError, match="shape"):
        ewc_penalty(_p(w=[1.0, 2.0]), state, 1.0)


def test_online_ewc() -> None:
    state = EWCState(gamma=0.5)
    state.add(_p(w=[4.0, 1.0]), _p(w=[0.0, 0.0]), task="A", steps=10)
    state.add(_p(w=[2.0, 2.0], v=[1.0]), _p(w=[1.0, 1.0], v=[3.0]), task="B", steps=20)
    on = state.online
    assert on is not None and on.task == "B" and on.steps == 30
    torch.testing.assert_close(on.fisher["w"], T([0.5 * 4 + 2, 0.5 * 1 + 2]))
    torch.testing.assert_close(on.theta_star["w"], T([1.0, 1.0]))
    theta = _p(w=[2.0, 3.0], v=[1.0])
    # online: 0.5 * (4*1 + 2.5*4 + 1*4) = 9 ; multi-task: 0.5 * (4*4 + 1*9 + 2*1 + 2*4 + 1*4) = 19.5
    assert float(ewc_penalty(theta, state, 1.0, online=True)) == pytest.approx(9.0)
    assert float(ewc_penalty(theta, state, 1.0)) == pytest.approx(19.5)
    lean = EWCState(gamma=0.5, keep_snapshots=False)
    lean.add(_p(w=[4.0, 1.0]), _p(w=[0.0, 0.0]), task="A", steps=10)
    assert lean.snapshots == []
    with pytest.raises(ValueError, match="online=True"):
        ewc_penalty(theta, lean, 1.0)


def test_snapshots_do_not_alias_live_parameters() -> None:
    w = T([1.0, 2.0])
    state = EWCState()
    state.add({"w": torch.ones(2, dtype=D)}, {"w": w}, task="A", steps=1)
    w.add_(10.0)
    torch.testing.assert_close(state.snapshots[0].theta_star["w"], T([1.0, 2.0]))


def test_state_dict_round_trip() -> None:
    state = EWCState(gamma=0.9)
    state.add(_p(w=[4.0, 1.0]), _p(w=[0.5, 0.0]), task="Room-Random-5x5-v0", steps=1_000_000)
    state.add(_p(w=[2.0, 2.0]), _p(w=[1.0, 1.0]), task="Corridor-R2-v0", steps=500)
    buf = io.BytesIO()
    torch.save(state.state_dict(), buf)
    buf.seek(0)
    restored = EWCState()
    restored.load_state_dict(torch.load(buf, weights_only=True))
    assert restored.gamma == 0.9 and [s.task for s in restored.snapshots] == ["Room-Random-5x5-v0", "Corridor-R2-v0"]
    assert [s.steps for s in restored.snapshots] == [1_000_000, 500]
    theta = _p(w=[3.0, -1.0])
    for online in (False, True):
        assert float(ewc_penalty(theta, restored, 2.0, online=online)) == pytest.approx(
            float(ewc_penalty(theta, state, 2.0, online=online))
        )
    with pytest.raises(ValueError, match="format_version"):
        restored.load_state_dict({"format_version": 99})
