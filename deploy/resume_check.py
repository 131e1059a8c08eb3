"""Before `dpnet run --resume RUN_DIR` (local or on Ray) starts anything: does RUN_DIR/config.yaml still fit
the run's checkpoint?

A resumed run trains the curriculum schedule it started with, with the network its checkpoint holds (the
model block in force at the checkpoint's step, growth included). Other keys of config.yaml (the learning
rate, the actor counts) take effect on resume.
"""
from __future__ import annotations

import os
from typing import Any


def resume_refusal(run_dir: str, cfg: Any) -> str:
    """Why ``run_dir`` cannot resume with ``cfg`` (its config.yaml, loaded); "" if it can.

    No readable checkpoint, one saved for another curriculum schedule (e.g. a budget edited in
    config.yaml), or a model block that is not the checkpoint's network: the learner refused the first two
    only after the processes started and ignored the third; this says so first, naming the segment or key.
    """
    from curricula.schedule import Schedule
    from learner.run.checkpoints import CheckpointError, latest_checkpoint  # imports torch

    config_path = os.path.join(run_dir, "config.yaml")
    try:
        checkpoint, state = latest_checkpoint(run_dir)
    except CheckpointError as exc:
        return str(exc)
    if not isinstance(state, dict):
        return ""
    schedule = Schedule(cfg)
    saved = (state.get("controller") or {}).get("schedule")
    diff = schedule.mismatch(saved) if saved is not None else None
    if diff is not None:
        return (f"{config_path}: its curriculum schedule is not the one {checkpoint} was saved with ({diff}). "
                f"A resumed run trains the schedule it started with: restore the curriculum of config.yaml, "
                f"or train the new schedule as a new run")
    keys = model_mismatch(schedule, state)
    if keys:
        return (f"{config_path}: model.{keys[0]} differs from the network {checkpoint} holds"
                f"{' (also ' + ', '.join('model.' + k for k in keys[1:]) + ')' if keys[1:] else ''}. A resumed run "
                f"goes on with the checkpoint's network: restore the model block of config.yaml, or train the "
                f"new model as a new run")
    return ""


def model_mismatch(schedule: Any, state: dict) -> list[str]:
    """The keys in which the checkpoint's model block differs from the one ``schedule`` has in force at the
    checkpoint's step (or the step before, for a checkpoint taken just before a growth boundary); [] if none."""
    from learner.models import ModelConfigError, parse_model_config

    step = int(state.get("env_steps", 0) or 0)
    try:
        saved = parse_model_config(state["model_config"]).to_mapping()
    except (KeyError, TypeError, ModelConfigError):
        return []  # the learner names a checkpoint without a usable model block
    options = [schedule.model_config(s).to_mapping() for s in sorted({step, max(0, step - 1)})]
    if any(saved == o for o in options):
        return []
    want = options[-1]
    return sorted(k for k in set(saved) | set(want) if saved.get(k) != want.get(k))
