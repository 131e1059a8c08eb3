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
    config.yaml), a model block that is not the checkpoint's network, or a task set whose spaces the network
    does not take (an edited ``env.observation``): the learner refused the first two only after the
    processes started, ignored the third and failed on the fourth; this says so first, naming the key.
    Last, a run that already finished (summary.json, at the checkpoint's step) has nothing to resume: that
    started every process and rewrote summary.json without its episode statistics.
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
    spaces = spaces_mismatch(cfg, state)
    if spaces:
        return (f"{config_path}: {spaces}. A resumed run goes on with the checkpoint's network: restore "
                f"env.observation and the tasks of config.yaml, or train the new ones as a new run")
    finished = _finished_at(run_dir)
    if finished is not None and finished >= int(state.get("env_steps", 0) or 0):
        return (f"{run_dir} is already finished (summary.json: state finished at {finished:,} env steps, the step of "
                f"{checkpoint}); there is nothing to resume. `dpnet report {run_dir}` reads its results; train "
                f"further as a new run")
    return ""


def _finished_at(run_dir: str) -> "int | None":
    """The env steps at which ``run_dir``'s summary.json says the run finished, or None (not finished, or no
    readable summary). Resuming a finished run started every process and then rewrote summary.json with
    no episode statistics."""
    import json

    try:
        with open(os.path.join(run_dir, "summary.json"), encoding="utf-8") as f:
            summary = json.load(f)
    except (OSError, ValueError):
        return None
    if not isinstance(summary, dict) or summary.get("state") != "finished":
        return None
    steps = summary.get("env_steps")
    return int(steps) if isinstance(steps, int) and not isinstance(steps, bool) else None


def spaces_mismatch(cfg: Any, state: dict) -> str:
    """How the observation or action space of ``cfg``'s task set differs from the one the checkpoint's
    network was built for (``state["spaces"]``), or "" (also for a checkpoint without spaces: the learner
    names it). Only shape, dtype and the action's kind and size count: they decide whether the weights fit.

    An edited ``env.observation`` (glyph-crop -> glyph-map, say) passed the schedule and model checks and
    failed in the learner, after the processes started, with a raw ``load_state_dict`` error.
    """
    from actors.envs.tasks import describe_task_set
    from learner.run.state import task_specs

    saved = state.get("spaces")
    if not isinstance(saved, dict) or not isinstance(saved.get("obs"), dict) or not isinstance(saved.get("action"), dict):
        return ""
    try:
        now = describe_task_set(task_specs(cfg), cfg.env.observation, cfg.env.exploration_bonus).space_meta()
    except ValueError as exc:
        return f"its task set has no spaces ({exc})"
    fit = lambda o: (list(o.get("shape", [])), str(o.get("dtype")))  # noqa: E731
    if fit(saved["obs"]) != fit(now["obs"]):
        return (f"env.observation {cfg.env.observation!r} gives observations of shape {now['obs']['shape']} "
                f"{_dtype(now['obs'])}, but the network in the checkpoint takes {saved['obs'].get('shape')} "
                f"{_dtype(saved['obs'])}")
    act = lambda a: (a.get("type"), a.get("n"), list(a.get("shape", [])))  # noqa: E731
    if act(saved["action"]) != act(now["action"]):
        return (f"the tasks' action space is {_action(now['action'])}, but the network in the checkpoint acts "
                f"in {_action(saved['action'])}")
    return ""


def _dtype(obs: dict) -> str:
    import numpy as np

    try:
        return np.dtype(obs.get("dtype")).name
    except TypeError:
        return str(obs.get("dtype"))


def _action(a: dict) -> str:
    return f"{a.get('n')} discrete actions" if a.get("type") == "discrete" else f"a box of shape {a.get('shape')}"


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
