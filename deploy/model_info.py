"""`dpnet model-info CONFIG`: for a model block file (top-level ``model:``) or a whole run config."""
from __future__ import annotations

from typing import Optional


def model_info_text(path: str, task: Optional[str] = None, extra_args: Optional[list[str]] = None) -> str:
    """Parameter count, FLOPs per forward pass and per-layer structure of the model ``path`` describes.

    A run config (with ``tasks:``) is described for its own task set's spaces (MiniHack: the union
    action space); a model block file uses its ``example_spaces:`` or the flags in ``extra_args``.
    """
    from learner.models import ModelConfigError, parse_model_config
    from learner.models.info import describe, model_info_main

    from curricula.source import load_yaml, read_config_text

    doc = load_yaml(read_config_text(path), path) or {}  # ConfigError (a ValueError) naming the path
    if not isinstance(doc, dict) or "tasks" not in doc:
        if isinstance(doc, dict) and "model" in doc:
            try:  # the shape-free checks first, so an error names the file
                parse_model_config(doc["model"])
            except ModelConfigError as exc:
                raise ModelConfigError(f"{path}: {exc}") from None
        return model_info_main([path, *(extra_args or [])])
    from actors.envs.tasks import describe_task_set
    from curricula.loader import check_tasks, load_config
    from learner.run.state import task_specs

    task = _task_after_config(path, task, extra_args or [])
    cfg = load_config(path)
    check_tasks(cfg, path)  # an unknown id or preset is named by file and key, as `dpnet check` names it
    specs = task_specs(cfg)
    if task is not None:
        specs = [t for t in specs if task in (t.label, t.env_id)]
        if not specs:
            raise ValueError(f"{path}: no task {task!r}; tasks are {[t.label for t in task_specs(cfg)]}")
    info = describe_task_set(specs, cfg.env.observation)
    return describe(cfg.model, info.obs_space, info.action_space)


def _task_after_config(path: str, task: Optional[str], extra: list[str]) -> Optional[str]:
    """``--task`` written after a run config's path (``dpnet model-info RUN.yaml --task T``), which the
    parser leaves among the model-block flags; any other flag there is an error, since a run config's
    spaces come from its tasks."""
    import argparse

    if not extra:
        return task
    parser = argparse.ArgumentParser(add_help=False, exit_on_error=False)
    parser.add_argument("--task", default=None)
    try:
        known, rest = parser.parse_known_args(extra)
    except argparse.ArgumentError as exc:
        raise ValueError(f"{path}: {exc}") from None
    if rest:
        raise ValueError(f"{path} is a run config, whose spaces come from its tasks: {' '.join(rest)} applies "
                         f"to a model block file only")
    if known.task is not None and task is not None and known.task != task:
        raise ValueError(f"{path}: --task given twice ({task!r} and {known.task!r})")
    return known.task if known.task is not None else task
