"""benchmarks/gpu_learner.py's core on the CPU: one tiny update of each paper model, the bf16 check, the JSON.

Correctness only (no wall-clock figures): the paper models at the quick settings (one column of 5 steps,
one PPO epoch, no warm-up), about 15 s of CPU on this machine's two cores.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch

from benchmarks import gpu_learner
from benchmarks.learner_batch import ewc_terms, learner_at, paper_steps, phases, synthetic_batch
from curricula.loader import load_config

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _restore_threads():
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


def test_quick_core_runs_each_paper_model_and_writes_the_json(tmp_path: Path) -> None:
    out = tmp_path / "gpu_learner.json"
    args = gpu_learner.parse_args(["--quick", "--device", "cpu", "--warmup", "0", "--out", str(out)])
    doc = gpu_learner.run_benchmark(args)
    assert json.loads(out.read_text()) == json.loads(json.dumps(doc))
    assert doc["device"] == "cpu" and doc["gpu_measured"] is False and doc["note"]
    assert doc["configs"]["minihack"]["total_steps"] == 1_000_000 * 10 * 2
    assert doc["configs"]["locomotion"]["total_steps"] == 900_000_000
    rows = doc["rows"]
    # minihack: one network; locomotion: the stage-1 MLP and the DPNet grown at parkour-a; fp32 and bf16 each
    assert len(rows) == 6
    assert {(r["config"], r["dtype"]) for r in rows} == {(c, d) for c in ("minihack", "locomotion")
                                                          for d in ("fp32", "bf16")}
    for r in rows:
        assert r["status"] == "ok", r
        assert r["samples_per_update"] == r["columns"] * r["unroll"] == 5
        assert r["samples_per_s"] > 0 and math.isfinite(r["learner_bound_hours"])
        assert r["peak_memory_mib"] > 0
    loco = [r for r in rows if r["config"] == "locomotion"]
    assert {r["gradient_steps"] for r in loco} == {4}  # quick: 1 epoch x the config's 4 minibatches
    grown = [r for r in loco if r["phase"].startswith("grown")]
    assert grown[0]["params"] > next(r for r in loco if r not in grown)["params"]
    for r in (r for r in rows if r["dtype"] == "bf16"):
        check = r["bf16_check"]
        assert check["fp32"] is None  # CPU: the learner's fp32 is the strict reference
        for key in ("loss", "grad", "grad_norm", "update_loss", "update_grad_norm", "param_delta"):
            assert math.isfinite(check["bf16"][key]) and check["bf16"][key] >= 0, (key, check)
        assert check["bf16"]["grad"] > 0  # bf16 did round something
        assert r["exact_enough"] == (max(check["bf16"]["loss"], check["bf16"]["grad"]) <= check["tolerance"])
    flagged = any(r.get("exact_enough") is False for r in rows)
    assert ("NOT EXACT ENOUGH" in gpu_learner.table(rows)) == flagged


def test_compare_of_identical_updates_is_zero() -> None:
    g = torch.arange(1.0, 5.0)
    res = {"loss": 2.0, "grad": g, "update_loss": 1.0, "update_grad_norm": 3.0, "delta": g / 10}
    assert set(gpu_learner.compare(res, res).values()) == {0.0}
    other = {**res, "grad": g * 1.01}
    assert gpu_learner.compare(res, other)["grad"] == pytest.approx(0.01)


def test_bf16_region_sees_the_weights_each_optimizer_step_leaves() -> None:
    # autocast's weight cache would forward the first step's bf16 copy in every later PPO step
    lin = torch.nn.Linear(4, 4)
    opt = torch.optim.SGD(lin.parameters(), lr=1.0)
    x = torch.randn(2, 4)
    with gpu_learner.precision(torch.device("cpu"), "bf16"):
        y0 = lin(x).float().sum()
        y0.backward()
        opt.step()
        y1 = lin(x).float().sum()
    assert lin(x).dtype == torch.float32
    assert y1.item() != y0.item()


def test_locomotion_stage_two_is_the_grown_dpnet_with_its_ewc_snapshots() -> None:
    cfg = load_config(str(REPO / "curricula" / "locomotion-paper.yaml"))
    assert paper_steps(cfg) == sum(s.steps for s in cfg.curriculum.stages)
    first, second = phases(cfg)
    assert (first.start, first.end, second.end) == (0, 300_000_000, 900_000_000)
    torch.set_num_threads(1)
    run = learner_at(cfg, second.midpoint, torch.device("cpu"), max_snapshots=1)
    assert run.model_rev == 1 and run.env_steps == second.midpoint  # grown at parkour-a
    # online EWC (one anchor for stage 1's sub-stages): one running snapshot, one penalty term
    assert run.continual.online and ewc_terms(run) == 1 and run.continual.ewc.online is not None
    assert run.controller.regularizer_active(run.env_steps)
    batch = synthetic_batch(run, columns=3, unroll=4)
    assert batch.obs.shape == (5, 3, *run.info.obs_space.shape) and batch.actions.shape == (4, 3, 12)
    assert batch.steps == 12 and batch.mask is None
    assert batch.trunc_obs.shape[0] == int(batch.truncated.sum()) == batch.trunc_index.shape[0]
    assert not (batch.terminated & batch.truncated).any()
    assert torch.isfinite(batch.behaviour_logp).all()
