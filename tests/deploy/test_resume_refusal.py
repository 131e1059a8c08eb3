"""`dpnet run --resume` refuses, before it starts anything, a config.yaml edited so that the checkpoint no
longer fits it: another curriculum schedule, or another model block. A resumed run trains the schedule it
started with, with the checkpoint's network; both were ignored or refused only after the processes started.
Also refused: an edited observation preset (the network would not take its observations) and a run that has
already finished."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from curricula.loader import parse_config
from curricula.schedule import Schedule

pytestmark = pytest.mark.timeout(180)


def _copy_with(real_run_dir: Path, tmp_path: Path, edit) -> Path:
    run = tmp_path / "run"
    shutil.copytree(real_run_dir, run, ignore=shutil.ignore_patterns("*.lock"))
    doc = yaml.safe_load((run / "config.yaml").read_text())
    edit(doc)
    (run / "config.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    return run


def _files(run: Path) -> dict[str, bytes]:
    return {str(p.relative_to(run)): p.read_bytes() for p in sorted(run.rglob("*")) if p.is_file() and p.suffix != ".lock"}


def _resume(run: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "deploy.cli", "run", "--resume", str(run)],
                          capture_output=True, text=True, timeout=120)


def test_an_edited_budget_is_refused_naming_the_segment(real_run_dir: Path, real_run_steps: int,
                                                        tmp_path: Path) -> None:
    def longer(doc: dict) -> None:
        doc["curriculum"]["steps_per_task"] = 2 * real_run_steps

    run = _copy_with(real_run_dir, tmp_path, longer)
    before = _files(run)
    out = _resume(run)
    assert out.returncode == 2, out.stdout + out.stderr
    assert (f"its curriculum schedule is not the one {run}/checkpoints/latest.pt was saved with (segment 0: "
            f"Room-Random-5x5 steps 0-{real_run_steps:,} in the checkpoint, Room-Random-5x5 steps "
            f"0-{2 * real_run_steps:,} in the config)") in out.stderr
    assert _files(run) == before  # nothing started, nothing written (but the ownership lock): metrics, logs, checkpoints


def test_an_edited_model_block_is_refused_naming_the_key(real_run_dir: Path, tmp_path: Path) -> None:
    def wider(doc: dict) -> None:
        doc["model"]["hidden"] = [64]

    out = _resume(_copy_with(real_run_dir, tmp_path, wider))
    assert out.returncode == 2, out.stdout + out.stderr
    assert "config.yaml: model.hidden differs from the network" in out.stderr
    assert out.stderr.count("\n") == 1


def _as_killed(run: Path) -> Path:
    """The run as a killed learner leaves it: summary.json not finished."""
    summary = json.loads((run / "summary.json").read_text())
    summary["state"] = "running"
    (run / "summary.json").write_text(json.dumps(summary))
    return run


def test_the_unedited_config_of_an_unfinished_run_is_not_refused(real_run_dir: Path, tmp_path: Path) -> None:
    """A run killed at its last checkpoint resumes (and ends at once: its budget is spent)."""
    out = _resume(_as_killed(_copy_with(real_run_dir, tmp_path, lambda doc: None)))
    assert out.returncode == 0, out.stdout + out.stderr
    assert "done:" in out.stderr


def test_a_finished_run_is_refused_and_keeps_its_files(real_run_dir: Path, tmp_path: Path) -> None:
    """Resuming a finished run started every process and rewrote summary.json with no episode statistics."""
    run = _copy_with(real_run_dir, tmp_path, lambda doc: None)
    before = _files(run)
    out = _resume(run)
    assert out.returncode == 2, out.stdout + out.stderr
    assert f"{run} is already finished (summary.json: state finished at " in out.stderr
    assert "there is nothing to resume" in out.stderr and out.stderr.count("\n") == 1
    assert _files(run) == before


def test_an_edited_observation_preset_is_refused_naming_the_key(real_run_dir: Path, tmp_path: Path) -> None:
    """glyph-crop -> glyph-map passed the schedule and model checks; the learner then failed, after the
    processes started, with a raw load_state_dict error."""
    def mapped(doc: dict) -> None:
        doc["env"]["observation"] = "glyph-map"

    run = _copy_with(real_run_dir, tmp_path, mapped)
    before = _files(run)
    out = _resume(run)
    assert out.returncode == 2, out.stdout + out.stderr
    assert ("config.yaml: env.observation 'glyph-map' gives observations of shape [1767] int16, but the network in "
            "the checkpoint takes [9, 9] int16") in out.stderr
    assert _files(run) == before


def test_schedule_mismatch_names_what_differs() -> None:
    text = """
name: m
tasks: [{id: MiniHack-Room-Random-5x5-v0, type: room}, {id: MiniHack-Corridor-R2-v0, type: corridor}]
curriculum: {order: explicit, steps_per_task: 100, cycles: 2}
"""
    schedule = Schedule(parse_config(text))
    mine = schedule.fingerprint()
    assert schedule.mismatch(mine) is None
    assert schedule.mismatch(mine[:3]) == "3 segments (300 steps) in the checkpoint, 4 (400 steps) in the config"
    edited = [list(x) for x in mine]
    edited[1] = ["Corridor-R2", 100, 250]
    assert schedule.mismatch(edited) == ("segment 1: Corridor-R2 steps 100-250 in the checkpoint, Corridor-R2 "
                                         "steps 100-200 in the config")
    assert "not a list of [name, start, end]" in schedule.mismatch([["a", "b"]])
    assert "not a list of [name, start, end]" in schedule.mismatch(7)


def test_a_checkpoint_the_learner_refuses_ends_the_run_as_failed(real_run_dir: Path, tmp_path: Path) -> None:
    """Weights that do not fit the network get past the supervisor's checks; the learner refuses them, and the
    supervisor's last line says the run failed (it said 'done') and where the cause is."""
    import torch

    run = _as_killed(_copy_with(real_run_dir, tmp_path, lambda doc: None))
    path = run / "checkpoints" / "latest.pt"
    state = torch.load(path, weights_only=True)
    name = next(k for k, v in state["model"].items() if v.dim() == 2)
    state["model"][name] = torch.zeros(state["model"][name].shape[0] + 1, state["model"][name].shape[1])
    torch.save(state, path)
    out = _resume(run)
    assert out.returncode != 0, out.stdout + out.stderr
    assert "the checkpoint's weights do not fit the model" in out.stderr
    assert out.stderr.rstrip().endswith(f"failed (exit {out.returncode}): {run}; the cause is in "
                                        f"{run}/logs/learner.log"), out.stderr[-500:]
