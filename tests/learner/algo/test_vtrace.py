"""V-trace against a slow float64 reference written from the definition (IMPALA, Sec. 4.1, Remark 1)."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from learner.algo.vtrace import VTraceReturns, vtrace_from_importance_weights, vtrace_from_log_probs


def reference_vtrace(
    log_rhos: np.ndarray,
    discounts: np.ndarray,
    rewards: np.ndarray,
    values: np.ndarray,
    bootstrap_value: np.ndarray,
    clip_rho: float | None,
    clip_pg_rho: float | None,
    lambda_: float,
) -> tuple[np.ndarray, np.ndarray]:
    """v_s = V(x_s) + sum_{t>=s} (prod_{i=s}^{t-1} gamma_i c_i) delta_t, one batch column at a time.

    Only [T, B] inputs: trailing dimensions are flattened into B by the caller. No recursion is used.
    """
    T, B = log_rhos.shape
    vs = np.zeros((T, B))
    pg = np.zeros((T, B))
    for b in range(B):
        rho = [math.exp(float(log_rhos[t, b])) for t in range(T)]
        rho_bar = [r if clip_rho is None else min(clip_rho, r) for r in rho]
        c = [lambda_ * min(1.0, r) for r in rho]
        v = [float(values[t, b]) for t in range(T)] + [float(bootstrap_value[b])]
        delta = [rho_bar[t] * (rewards[t, b] + discounts[t, b] * v[t + 1] - v[t]) for t in range(T)]
        for s in range(T):
            total = v[s]
            for t in range(s, T):
                weight = 1.0
                for i in range(s, t):
                    weight *= discounts[i, b] * c[i]
                total += weight * delta[t]
            vs[s, b] = total
        for s in range(T):
            vs_next = vs[s + 1, b] if s + 1 < T else v[T]
            rho_pg = rho[s] if clip_pg_rho is None else min(clip_pg_rho, rho[s])
            pg[s, b] = rho_pg * (rewards[s, b] + discounts[s, b] * vs_next - v[s])
    return vs, pg


def make_inputs(T: int, B: int, extra: tuple[int, ...] = (), seed: int = 0) -> dict[str, torch.Tensor]:
    """Random float64 inputs with rhos spread on both sides of 1 (about e^-1.5 .. e^1.5) and some terminations."""
    g = torch.Generator().manual_seed(seed)
    shape = (T, B, *extra)
    log_rhos = (torch.rand(shape, generator=g, dtype=torch.float64) - 0.5) * 3.0
    terminated = torch.rand(shape, generator=g, dtype=torch.float64) < 0.2
    discounts = 0.9 * (~terminated).to(torch.float64)
    return {
        "log_rhos": log_rhos,
        "discounts": discounts,
        "rewards": torch.randn(shape, generator=g, dtype=torch.float64),
        "values": torch.randn(shape, generator=g, dtype=torch.float64),
        "bootstrap_value": torch.randn(shape[1:], generator=g, dtype=torch.float64),
    }


def run_reference(
    inputs: dict[str, torch.Tensor], clip_rho: float | None, clip_pg_rho: float | None, lambda_: float
) -> tuple[np.ndarray, np.ndarray]:
    """The reference on [T, B, ...] inputs, trailing dimensions folded into the batch and unfolded again."""
    T = inputs["log_rhos"].shape[0]
    flat = {k: v.reshape(T, -1).numpy() for k, v in inputs.items() if k != "bootstrap_value"}
    boot = inputs["bootstrap_value"].reshape(-1).numpy()
    vs, pg = reference_vtrace(
        flat["log_rhos"], flat["discounts"], flat["rewards"], flat["values"], boot, clip_rho, clip_pg_rho, lambda_
    )
    shape = inputs["log_rhos"].shape
    return vs.reshape(shape), pg.reshape(shape)


CASES = [
    # (clip_rho, clip_pg_rho, lambda_)
    (1.0, 1.0, 1.0),
    (0.7, 2.5, 1.0),
    (2.5, 0.7, 1.0),
    (None, None, 1.0),
    (None, 1.0, 0.9),
    (1.0, None, 0.5),
    (0.7, 2.5, 0.0),
]


@pytest.mark.parametrize("clip_rho,clip_pg_rho,lambda_", CASES)
@pytest.mark.parametrize("B", [1, 5])
def test_matches_reference(clip_rho: float | None, clip_pg_rho: float | None, lambda_: float, B: int) -> None:
    inputs = make_inputs(T=7, B=B, seed=B)
    out = vtrace_from_importance_weights(
        **inputs, clip_rho_threshold=clip_rho, clip_pg_rho_threshold=clip_pg_rho, lambda_=lambda_
    )
    vs, pg = run_reference(inputs, clip_rho, clip_pg_rho, lambda_)
    assert isinstance(out, VTraceReturns)
    np.testing.assert_allclose(out.vs.numpy(), vs, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(out.pg_advantages.numpy(), pg, rtol=1e-10, atol=1e-10)


def test_inputs_exercise_every_branch() -> None:
    """Guard the fixture: ratios on both sides of 1 and of the other thresholds, terminations mid-unroll."""
    inputs = make_inputs(T=7, B=5, seed=5)
    rhos = inputs["log_rhos"].exp()
    for threshold in (0.7, 1.0, 2.5):
        assert (rhos < threshold).any() and (rhos > threshold).any()
    assert (inputs["discounts"][1:-1] == 0).any()


def test_discount_zero_mid_unroll_cuts_the_trace() -> None:
    """With a zero discount at step 2, vs[:3] must not depend on anything after step 2."""
    inputs = make_inputs(T=6, B=3, seed=11)
    inputs["discounts"][2] = 0.0
    out = vtrace_from_importance_weights(**inputs)
    changed = {k: v.clone() for k, v in inputs.items()}
    changed["rewards"][3:] += 10.0
    changed["values"][3:] -= 5.0
    changed["bootstrap_value"] += 7.0
    out2 = vtrace_from_importance_weights(**changed)
    torch.testing.assert_close(out.vs[:3], out2.vs[:3], rtol=0, atol=1e-12)
    torch.testing.assert_close(out.pg_advantages[:3], out2.pg_advantages[:3], rtol=0, atol=1e-12)
    assert not torch.allclose(out.vs[3:], out2.vs[3:])
    vs, pg = run_reference(inputs, 1.0, 1.0, 1.0)
    np.testing.assert_allclose(out.vs.numpy(), vs, rtol=1e-10, atol=1e-10)


def test_truncation_folding_equals_bootstrapping_at_the_truncation() -> None:
    """The convention in the module docstring: fold gamma*V(final) into r_t and zero discount_t at truncation."""
    gamma = 0.9
    inputs = make_inputs(T=8, B=4, seed=3)
    inputs["discounts"] = torch.full_like(inputs["discounts"], gamma)
    t_trunc = 4
    v_final = torch.randn(4, dtype=torch.float64, generator=torch.Generator().manual_seed(9))
    folded = {k: v.clone() for k, v in inputs.items()}
    folded["rewards"][t_trunc] += gamma * v_final
    folded["discounts"][t_trunc] = 0.0
    out = vtrace_from_importance_weights(**folded)
    short = {k: v[: t_trunc + 1] for k, v in inputs.items() if k != "bootstrap_value"}
    out_short = vtrace_from_importance_weights(**short, bootstrap_value=v_final)
    torch.testing.assert_close(out.vs[: t_trunc + 1], out_short.vs, rtol=0, atol=1e-12)
    torch.testing.assert_close(out.pg_advantages[: t_trunc + 1], out_short.pg_advantages, rtol=0, atol=1e-12)


def test_trailing_dimension() -> None:
    inputs = make_inputs(T=5, B=3, extra=(2,), seed=7)
    out = vtrace_from_importance_weights(**inputs, clip_rho_threshold=0.7, clip_pg_rho_threshold=2.5, lambda_=0.8)
    assert out.vs.shape == (5, 3, 2)
    vs, pg = run_reference(inputs, 0.7, 2.5, 0.8)
    np.testing.assert_allclose(out.vs.numpy(), vs, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(out.pg_advantages.numpy(), pg, rtol=1e-10, atol=1e-10)


def test_on_policy_lambda_one_is_the_bootstrapped_discounted_return() -> None:
    """rho = 1 everywhere: vs_s = sum_t gamma-products * r_t + gamma-product * V(x_T), a second definition."""
    T, gamma = 6, 0.8
    rewards = torch.arange(1.0, T + 1, dtype=torch.float64).reshape(T, 1)
    values = torch.linspace(-1.0, 1.0, T, dtype=torch.float64).reshape(T, 1)
    boot = torch.tensor([3.0], dtype=torch.float64)
    discounts = torch.full((T, 1), gamma, dtype=torch.float64)
    out = vtrace_from_importance_weights(torch.zeros(T, 1, dtype=torch.float64), discounts, rewards, values, boot)
    expected = [sum(gamma ** (t - s) * (t + 1) for t in range(s, T)) + gamma ** (T - s) * 3.0 for s in range(T)]
    np.testing.assert_allclose(out.vs[:, 0].numpy(), expected, rtol=1e-12)


def test_float32_and_no_grad() -> None:
    inputs = {k: v.float().requires_grad_(True) for k, v in make_inputs(T=5, B=2, seed=1).items()}
    out = vtrace_from_importance_weights(**inputs)
    assert out.vs.dtype == torch.float32 and not out.vs.requires_grad and not out.pg_advantages.requires_grad
    vs, _ = run_reference({k: v.detach().double() for k, v in inputs.items()}, 1.0, 1.0, 1.0)
    np.testing.assert_allclose(out.vs.numpy(), vs, rtol=1e-4, atol=1e-4)


def test_from_log_probs_matches_importance_weights() -> None:
    inputs = make_inputs(T=5, B=3, seed=2)
    behaviour = -torch.rand(5, 3, dtype=torch.float64) * 2.0
    target = (behaviour + inputs["log_rhos"]).requires_grad_(True)
    rest = {k: v for k, v in inputs.items() if k != "log_rhos"}
    out = vtrace_from_log_probs(target, behaviour, **rest, clip_rho_threshold=0.7, clip_pg_rho_threshold=2.5)
    ref = vtrace_from_importance_weights(inputs["log_rhos"], **rest, clip_rho_threshold=0.7, clip_pg_rho_threshold=2.5)
    torch.testing.assert_close(out.vs, ref.vs)
    torch.testing.assert_close(out.pg_advantages, ref.pg_advantages)
    assert target.grad is None and not out.vs.requires_grad


@pytest.mark.parametrize(
    "key,shape",
    [("rewards", (5, 2)), ("values", (4, 3, 1)), ("discounts", (4,)), ("bootstrap_value", (4,))],
)
def test_shape_mismatch_is_an_error(key: str, shape: tuple[int, ...]) -> None:
    inputs = make_inputs(T=4, B=3, seed=0)
    inputs[key] = torch.zeros(shape, dtype=torch.float64)
    with pytest.raises(ValueError, match=key):
        vtrace_from_importance_weights(**inputs)


@pytest.mark.parametrize(
    "kwargs,name",
    [({"clip_rho_threshold": 0.0}, "clip_rho_threshold"), ({"clip_pg_rho_threshold": -1.0}, "clip_pg_rho_threshold"),
     ({"lambda_": 1.5}, "lambda_")],
)
def test_bad_parameters_are_errors(kwargs: dict[str, float], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        vtrace_from_importance_weights(**make_inputs(T=3, B=2), **kwargs)
