"""Load a run/curriculum YAML file into a validated :class:`RunConfig`."""
from __future__ import annotations

import os
from typing import Any

import yaml

from curricula.schema import RunConfig
from curricula.validate import ConfigError, from_mapping, to_plain


def parse_config(text: str, source: str = "<string>") -> RunConfig:
    """Parse YAML ``text`` (from ``source``, used in error messages) into a RunConfig.

    Raises:
        ConfigError: on a YAML syntax error (with line and column) or any invalid key or value.
    """
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark is not None else "?"
        raise ConfigError(source, "", f"not valid YAML at {where}: {getattr(exc, 'problem', exc)}") from None
    if data is None:
        raise ConfigError(source, "", "the file is empty")
    if not isinstance(data, dict):
        raise ConfigError(source, "", f"expected a mapping at the top level, got {type(data).__name__}")
    return from_mapping(RunConfig, data, source)


def load_config(path: str) -> RunConfig:
    """Read and validate the YAML file at ``path``.

    Raises:
        ConfigError: if the file is missing, unreadable or invalid.
    """
    if not os.path.isfile(path):
        raise ConfigError(path, "", "no such file")
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except OSError as exc:
        raise ConfigError(path, "", f"cannot read: {exc}") from None
    return parse_config(text, path)


def dump_config(cfg: RunConfig) -> str:
    """The resolved configuration as YAML (every default spelled out)."""
    return yaml.safe_dump(to_plain(cfg), sort_keys=False)


def check_tasks(cfg: RunConfig, source: str = "") -> None:
    """Check that every task id names a known environment (imports the env families).

    Raises:
        ConfigError: naming the task whose id is unknown.
    """
    from actors.envs.minihack import registered_minihack_ids
    import difflib

    known: set[str] = set(registered_minihack_ids())
    try:
        import gymnasium as gym
        import actors.envs.quadruped  # noqa: F401  registers dpnet/Go1-* when available

        known |= {k for k in gym.registry if k.startswith("dpnet/")}
    except ImportError:
        pass
    for i, t in enumerate(cfg.tasks):
        if t.id not in known:
            near = difflib.get_close_matches(t.id, sorted(known), n=3)
            hint = f"; did you mean {', '.join(near)}?" if near else ""
            raise ConfigError(source, f"tasks[{i}].id", f"unknown task {t.id!r}{hint}")


def as_dict(cfg: RunConfig) -> dict[str, Any]:
    """Plain-data form of a config."""
    return to_plain(cfg)
