"""`dpnet check`: a complete validation without training, with the error `run` and `submit` give."""
from __future__ import annotations

import glob
import os
import subprocess
import sys
from pathlib import Path

import pytest

from curricula.loader import load_config
from deploy.check import check_config

pytestmark = pytest.mark.timeout(300)

REPO = Path(__file__).resolve().parents[2]
SHIPPED = sorted(glob.glob(str(REPO / "curricula" / "*.yaml")))
ONE_TASK = "tasks: [{id: MiniHack-Room-Random-5x5-v0}]\n"


def dpnet(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "deploy.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)


def test_every_shipped_curriculum_passes() -> None:
    assert len(SHIPPED) >= 8
    out = dpnet("check", *SHIPPED, timeout=240)
    assert out.returncode == 0, out.stderr
    for path in SHIPPED:
        cfg = load_config(path)
        assert f"{path}: ok\n  run {cfg.name}: {len(cfg.tasks)} task(s)" in out.stdout
        assert f"{cfg.total_steps:,} environment steps" in out.stdout
    assert out.stdout.count(" parameters") == len(SHIPPED)


def test_summary_counts_the_parameters(tmp_path: Path) -> None:
    path = tmp_path / "small.yaml"
    path.write_text("name: small\n" + ONE_TASK + "model: {arch: cnn, channels: [4], hidden: [16]}\n"
                    "curriculum: {steps_per_task: 5000, cycles: 2}\n")
    summary = check_config(str(path))
    assert (summary.name, summary.tasks, summary.total_steps, summary.arch) == ("small", ("Room-Random-5x5",),
                                                                                10_000, "cnn")
    assert summary.parameters[0] > 0
    out = dpnet("check", str(path))
    assert out.returncode == 0 and f"model: cnn, {summary.parameters[0]:,} parameters" in out.stdout


def _same_error_everywhere(path: Path, want: str) -> None:
    """`check`, `run` and `submit` refuse ``path`` with the same line, starting with ``want`` (none needs a
    learner for that)."""
    lines = []
    for args in (("check", str(path)), ("run", str(path), "--actors", "0"),
                 ("submit", str(path), "--learner", "tcp://127.0.0.1:9", "--timeout", "1")):
        out = dpnet(*args)
        assert out.returncode != 0, (args, out.stdout)
        lines.append(out.stderr.strip().splitlines()[-1])
    assert lines[0].startswith(want) and lines == [lines[0]] * 3, lines


def test_unknown_model_key_is_refused_by_check_run_and_submit(tmp_path: Path) -> None:
    path = tmp_path / "bad-model.yaml"
    path.write_text(ONE_TASK + "model: {arch: cnn, chanels: [4]}\n")
    _same_error_everywhere(path, f"dpnet: error: {path}: model.chanels: unknown key (did you mean 'channels'?); "
                                 "expected one of [")


def test_huge_integer_and_unsafe_name_are_refused_everywhere(tmp_path: Path) -> None:
    path = tmp_path / "huge.yaml"
    path.write_text(ONE_TASK + "actors: {envs_per_actor: 1e20}\n")
    _same_error_everywhere(path, f"dpnet: error: {path}: actors.envs_per_actor: expected a value in [1, 4096], "
                                 "got 100000000000000000000")
    path = tmp_path / "escape.yaml"
    path.write_text(ONE_TASK + "name: ../../somewhere\n")
    _same_error_everywhere(path, f"dpnet: error: {path}: name: expected a run name of letters, digits, '-', '_' "
                                 "and '.' (not first), at most 64 characters (it names the run directory), got "
                                 "'../../somewhere'")


def test_binary_file_is_refused_everywhere(tmp_path: Path) -> None:
    path = tmp_path / "weights.pt"
    path.write_bytes(os.urandom(4096) + b"\x00")
    _same_error_everywhere(path, f"dpnet: error: {path}: <top level>: not a text YAML file (it contains NUL bytes)")


def test_model_that_does_not_fit_the_task_set(tmp_path: Path) -> None:
    """Only `check` builds the model before training: a DPNet-MLP cannot read MiniHack's glyph grid."""
    path = tmp_path / "mlp-on-glyphs.yaml"
    path.write_text(ONE_TASK + "model: {arch: dpnet-mlp}\n")
    out = dpnet("check", str(path))
    assert out.returncode == 2
    assert out.stderr.strip() == (f"dpnet: error: {path}: model.arch: dpnet-mlp needs a flat observation vector, "
                                  "got shape (9, 9)")


def test_unknown_task_and_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "typo.yaml"
    path.write_text("tasks: [{id: MiniHack-Room-Random-5x5-v1}]\n")
    out = dpnet("check", str(path))
    assert out.returncode == 2 and f"{path}: tasks[0].id: unknown task 'MiniHack-Room-Random-5x5-v1'" in out.stderr
    out = dpnet("check", str(tmp_path / "nope.yaml"))
    assert out.returncode == 2 and out.stderr.strip() == f"dpnet: error: {tmp_path / 'nope.yaml'}: <top level>: no such file"
