"""`dpnet analyze`: the rollout's action spectrum follows Appendix E and its EDD samples Appendix F.

A plain CNN checkpoint of the real run has no EDD ("not applicable"); a DPNet-CNN checkpoint (freshly
initialised, saved the way the learner saves one) has one EDD sample per policy step, and the
report picks the analyze output up.
"""
from __future__ import annotations

from typing import Callable

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from actors.envs.tasks import describe_task_set
from actors.vector import LockstepEnvs
from curricula.loader import parse_config
from deploy import report_figures as figs
from deploy.analyze import analyze, main, rollout
from deploy.report import write_report
from learner.models import build_model
from learner.models.edd import effective_decision_depth
from learner.run.state import task_specs
from learner.analysis.spectrum import action_spectrum
from tests.fresh_checkpoint import write_fresh_checkpoint

DPNET_CONFIG = """
name: dpnet-analyze
tasks:
  - id: MiniHack-Room-Random-5x5-v0
    type: room
env:
  observation: glyph-crop
model:
  arch: dpnet-cnn
  embedding_dim: 4
  channels: [8, 8, 8]
  block_convs: 2
  pool: [3, 2]
  hidden: [32]
  gating: full
  span: 2
  gate_hidden: 8
"""


@pytest.fixture(scope="module")
def dpnet_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """RUN_DIR/checkpoints/latest.pt of an untrained DPNet-CNN, with the run's config.yaml beside it."""
    return write_fresh_checkpoint(tmp_path_factory.mktemp("dpnet-run"), DPNET_CONFIG)


def test_analyze_cli_on_the_real_run_checkpoint(real_run_dir: Path, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str], assert_png: Callable) -> None:
    out = tmp_path / "analysis"
    code = main([str(real_run_dir / "checkpoints" / "latest.pt"), "--task", "Room-Random-5x5", "--envs", "3",
                 "--out", str(out)])
    printed = capsys.readouterr().out
    assert code == 0
    assert [Path(p).name for p in printed.split()[:3]] == ["spectrum.json", "edd.json", "spectrum.png"]
    assert "N=3 K=8 T=100 n=100" in printed and "EDD not applicable" in printed
    sp = json.loads((out / "spectrum.json").read_text())
    assert (sp["n"], sp["F"], sp["N"], sp["K"], sp["T"]) == (100, 51, 3, 8, 100)
    assert sp["action_output"] == "legal-action probabilities" and sp["frequency_unit"] == "cycles/step"
    assert sp["frequency"] == pytest.approx(np.arange(51) / 100)
    # bin 0 of each output is sum_t p_k(t) >= 0, so summed over the legal actions it is T exactly
    assert sp["d"][0] == pytest.approx(100.0, rel=1e-5)
    assert np.asarray(sp["P"]).shape == (8, 51) and np.allclose(np.sum(sp["P"], axis=0), sp["d"])
    edd = json.loads((out / "edd.json").read_text())
    assert edd["applicable"] is False and "cnn" in edd["reason"] and edd["samples"] == []
    assert_png(out / "spectrum.png", figs.figure_pixels(figs.SQUARE))
    assert not (out / "edd.png").exists()


def test_analyze_a_dpnet_checkpoint(dpnet_checkpoint: Path, assert_png: Callable) -> None:
    res = analyze(str(dpnet_checkpoint), "MiniHack-Room-Random-5x5-v0", envs=2, steps=60, n=100, seed=5)
    sp, edd = res["spectrum"], res["edd"]
    out = dpnet_checkpoint.parent.parent / "analysis" / "Room-Random-5x5"
    assert sorted(Path(p).name for p in res["files"]) == ["edd.json", "edd.png", "spectrum.json", "spectrum.png"]
    assert all(Path(p).parent == out for p in res["files"])
    assert (sp["N"], sp["K"], sp["T"], sp["F"]) == (2, 8, 60, 51)
    assert sp["d"][0] == pytest.approx(60.0, rel=1e-5)  # T = 60 < n: zero-padded, bin 0 sums 60 steps

    # the same rollout again by hand: identical M, and the spectrum of eqs. 11-15 on it
    cfg = parse_config((dpnet_checkpoint.parent.parent / "config.yaml").read_text())
    info = describe_task_set(task_specs(cfg), cfg.env.observation)
    state = torch.load(dpnet_checkpoint, weights_only=True)
    model = build_model(state["model_config"], info.obs_space, info.action_space)
    model.load_state_dict(state["model"])
    model.eval()
    mask = info.masks["Room-Random-5x5"]
    envs = LockstepEnvs.from_task("MiniHack-Room-Random-5x5-v0", "glyph-crop", 2, {}, seed=5)
    try:
        first = envs.reset(seeds=[5, 6])
        with torch.no_grad():
            edd0 = effective_decision_depth(model(torch.from_numpy(first), record=True).record).numpy()
        ro = rollout(model, envs, 60, mask, lambda a: info.union.to_local("MiniHack-Room-Random-5x5-v0", a),
                     "sample", 5)
    finally:
        envs.close()
    assert ro.outputs.shape == (2, 8, 60)
    assert np.allclose(ro.outputs.sum(axis=1), 1.0, atol=1e-5)  # probabilities of the legal actions
    ref = action_spectrum(ro.outputs, n=100)
    assert np.array_equal(np.asarray(sp["d"]), ref.d) and np.array_equal(np.asarray(sp["P"]), ref.P)

    assert edd["applicable"] is True and len(edd["samples"]) == 2 * 60
    assert np.allclose(edd["samples"][:2], edd0, atol=1e-6)  # the first step's samples are EDD of the first obs
    assert edd["summary"]["median"] == pytest.approx(float(np.median(edd["samples"])))
    assert all(0.0 <= x <= 10.0 for x in edd["samples"])
    assert_png(out / "edd.png", figs.figure_pixels(figs.WIDE))

    # the report of that run directory picks the analyze output up (and has no metrics to plot)
    report = dpnet_checkpoint.parent.parent / "report"
    written = [Path(p).name for p in write_report([str(dpnet_checkpoint.parent.parent)], str(report))]
    assert {"action_spectrum.png", "edd_by_task.png", "edd_by_type.png"} <= set(written)
    stats = json.loads((report / "edd_stats.json").read_text())
    assert stats["tasks"]["Room-Random-5x5"]["n"] == 120 and stats["types"]["room"]["n"] == 120
    assert "analysis/*/edd.json (dpnet analyze)" in (report / "report.md").read_text()


def test_analyze_rejects_an_unknown_task_and_a_missing_checkpoint(dpnet_checkpoint: Path, tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ValueError, match="not a task of this run"):
        analyze(str(dpnet_checkpoint), "Corridor-R2", envs=1, steps=5)
    assert main([str(dpnet_checkpoint), "--task", "Corridor-R2"]) == 2
    assert main([str(tmp_path / "none.pt"), "--task", "x"]) == 2
    err = capsys.readouterr().err
    assert "not a task of this run" in err and "no such checkpoint" in err
