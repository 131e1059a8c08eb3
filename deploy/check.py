"""`dpnet check CONFIG`: validate a run configuration completely, without training.

The same checks ``dpnet run`` and ``dpnet submit`` make (bounded YAML, the schema, the task ids; one
code path, :func:`curricula.loader.load_config`, with the same error text: file, key path, problem), and
then what the learner does first when the run starts: work out the task set's observation and action
spaces and build the model (every stage's, for a staged curriculum with growth) on the CPU. Exit 0 with
a short summary when all is well, 2 with one ``dpnet: error: FILE: KEY.PATH: problem`` line otherwise.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from typing import Any

from curricula.validate import ConfigError


@dataclass(frozen=True)
class CheckSummary:
    """What a valid configuration will train."""

    name: str
    tasks: tuple[str, ...]
    total_steps: int
    arch: str
    parameters: tuple[int, ...]
    """Parameters of the model at the start, then after each growth stage."""
    stages: int

    def text(self, path: str) -> str:
        """The lines `dpnet check` prints."""
        staged = f", {self.stages} stage(s)" if self.stages else ""
        return (f"{path}: ok\n"
                f"  run {self.name}: {len(self.tasks)} task(s){staged}, {self.total_steps:,} environment steps\n"
                f"  tasks: {', '.join(self.tasks)}\n"
                f"  model: {self.arch}, {self.parameters[0]:,} parameters"
                + "".join(f", grown to {n:,}" for n in self.parameters[1:]))


def _model_error(path: str, exc: Exception, key: str) -> ConfigError:
    """A model build failure as a ConfigError naming the file and, where the error knows it, the key path."""
    text = str(exc)
    where, sep, problem = text.partition(": ")
    if sep and where.startswith(("model", "curriculum.stages")):
        return ConfigError(path, where, problem)
    return ConfigError(path, key, f"cannot build the model for this task set: {type(exc).__name__}: {text}")


def check_config(path: str) -> CheckSummary:
    """Validate the configuration file ``path`` completely (nothing is trained, nothing is written).

    Raises:
        ConfigError: naming ``path`` and the key path, for whatever ``dpnet run`` or ``submit`` would
            refuse, for task spaces that do not fit together, and for a model that cannot be built for
            the task set (any stage's).
    """
    from curricula.loader import check_tasks, load_config

    cfg = load_config(path)
    check_tasks(cfg, path)
    from actors.envs.tasks import describe_task_set
    from learner.models import build_model
    from learner.run.state import task_specs

    try:
        info = describe_task_set(task_specs(cfg), cfg.env.observation, cfg.env.exploration_bonus)
    except ValueError as exc:
        key, sep, problem = str(exc).partition(": ")
        raise ConfigError(path, key if sep else "tasks", problem if sep else str(exc)) from None
    models: list[tuple[str, Any]] = [("model", cfg.model)]
    models += [(f"curriculum.stages[{i}].grow_model", m) for i, m in enumerate(cfg.stage_models)
               if cfg.curriculum.stages[i].grow is not None]
    parameters = []
    for key, block in models:
        try:
            net = build_model(block, info.obs_space, info.action_space)
        except Exception as exc:  # noqa: BLE001  (a builder may fail in torch; report it, do not crash)
            raise _model_error(path, exc, key) from None
        parameters.append(sum(p.numel() for p in net.parameters()))
    return CheckSummary(cfg.name, tuple(t.label for t in cfg.tasks), cfg.total_steps, str(cfg.model.arch),
                        tuple(parameters), len(cfg.curriculum.stages))


def cmd_check(args: argparse.Namespace) -> int:
    """`dpnet check CONFIG...`: 0 when every file is valid, 2 at the first that is not."""
    for path in args.config:
        try:
            summary = check_config(path)
        except ConfigError as exc:
            print(f"dpnet: error: {exc}", file=sys.stderr)
            return 2
        print(summary.text(path))
    return 0


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register ``check`` on the ``dpnet`` subparsers."""
    c = sub.add_parser("check", help="validate a run config completely (schema, tasks, model) without training")
    c.add_argument("config", nargs="+", help="run/curriculum YAML file(s)")
    c.set_defaults(fn=cmd_check)
    return c


if __name__ == "__main__":
    from deploy.subcommand import run_subcommand

    sys.exit(run_subcommand("check", add_parser))
