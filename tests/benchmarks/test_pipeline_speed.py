"""benchmarks/pipeline_speed.py's pieces: budgets scaled for sequential and staged configs, the OpenMP
environment of a variant (restored afterwards), and the steady-window figures from metrics records."""
from __future__ import annotations

import os

import pytest
import yaml

from benchmarks.common import ROOT, scaled_config
from benchmarks.pipeline_speed import VARIANTS, environment, window_figures
from curricula.loader import parse_config


def test_scaled_config_scales_stages_and_the_counts_tied_to_them(tmp_path) -> None:
    path = tmp_path / "staged.yaml"
    path.write_text("""
tasks: [{id: dpnet/Go1-Flat-v0, name: Flat}, {id: dpnet/Go1-Slope-v0, name: Slope}]
curriculum:
  evaluation: {every_steps: 2000000}
  stages:
    - {name: a, steps: 3000000, tasks: [{task: Flat}]}
    - {name: b, steps: 1000000, tasks: [{task: Flat}, {task: Slope}]}
""")
    cfg = scaled_config(str(path), 1_000_000, {"learner.threads": 2, "actors.lead_unrolls": 1})
    assert [s["steps"] for s in cfg["curriculum"]["stages"]] == [750_000, 250_000]
    assert cfg["curriculum"]["evaluation"]["every_steps"] == 500_000
    assert cfg["learner"]["threads"] == 2 and cfg["actors"]["lead_unrolls"] == 1
    seq = tmp_path / "seq.yaml"
    seq.write_text("tasks: [{id: MiniHack-Room-5x5-v0}, {id: MiniHack-Room-Random-5x5-v0}]\n"
                   "curriculum: {steps_per_task: 1000, cycles: 2, evaluation: {every_steps: 1000}}\n")
    cfg = scaled_config(str(seq), 400, None)
    assert cfg["curriculum"]["steps_per_task"] == 100 and cfg["curriculum"]["evaluation"]["every_steps"] == 100


def test_every_variant_builds_a_valid_locomotion_quick_config() -> None:
    for name, (overrides, _env) in VARIANTS.items():
        cfg = scaled_config(os.path.join(ROOT, "curricula", "locomotion-quick.yaml"), 100_000, overrides)
        parsed = parse_config(yaml.safe_dump(cfg))
        assert parsed.total_steps == 100_000, name
        assert parsed.learner.threads == overrides["learner.threads"]
        assert parsed.actors.lead_unrolls == overrides.get("actors.lead_unrolls", 0)


def test_environment_sets_one_wait_setting_and_restores_the_callers(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("GOMP_SPINCOUNT", "7")
    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    with environment({"OMP_WAIT_POLICY": "PASSIVE"}):
        assert os.environ["OMP_WAIT_POLICY"] == "PASSIVE" and "GOMP_SPINCOUNT" not in os.environ
    assert os.environ["GOMP_SPINCOUNT"] == "7" and "OMP_WAIT_POLICY" not in os.environ


def _rec(step: int, t: float, learner: float, actors: float) -> dict:
    return {"step": step, "time": t, "cpu/learner/process_s": learner, "cpu/actors/process_s": actors}


def test_window_figures_start_past_the_warmup_and_end_at_the_last_record() -> None:
    recs = [{"step": 0, "time": 0.0}, _rec(100, 1.0, 1.0, 1.0), _rec(300, 2.0, 2.0, 1.5), _rec(1300, 4.0, 3.0, 3.5)]
    got = window_figures(recs, 1000, 0.2)  # the window starts at the first record with step >= 200
    assert got == {"sps_steady": 1000 / 2.0, "learner_cpu_per_1k": 1.0, "actors_cpu_per_1k": 2.0,
                   "window_steps": 1000.0}
    assert window_figures(recs, 1000, 1.2) is None  # fewer than two records past the warmup
