"""Load a run/curriculum YAML file into a validated :class:`RunConfig`."""
from __future__ import annotations

from typing import Any

import yaml

from curricula.schema import RunConfig
from curricula.source import check_wire_safe, load_yaml, read_config_text
from curricula.validate import ConfigError, from_mapping, to_plain


def parse_config(text: str, source: str = "<string>") -> RunConfig:
    """Parse YAML ``text`` (from ``source``, used in error messages) into a RunConfig.

    The one way text becomes a configuration (``run``, ``submit``, ``check``, ``learner --config`` and the
    learner's SUBMIT handler): bounded YAML (:func:`curricula.source.load_yaml`), the schema, and a
    check that the result can travel to the actors (:func:`curricula.source.check_wire_safe`).

    Raises:
        ConfigError: on text that is too large, binary, not YAML (with line and column), nested or
            aliased beyond the limits, or any invalid key or value.
    """
    data = load_yaml(text, source)
    if data is None:
        raise ConfigError(source, "", "the file is empty")
    if not isinstance(data, dict):
        raise ConfigError(source, "", f"expected a mapping at the top level, got {type(data).__name__}")
    cfg = from_mapping(RunConfig, data, source)
    check_wire_safe(to_plain(cfg), source)
    return cfg


def load_config(path: str) -> RunConfig:
    """Read and validate the YAML file at ``path``.

    Raises:
        ConfigError: naming ``path`` if the file is missing, unreadable, binary, too large or invalid.
    """
    return parse_config(read_config_text(path), path)


def dump_config(cfg: RunConfig) -> str:
    """The resolved configuration as YAML (every default spelled out)."""
    return yaml.safe_dump(to_plain(cfg), sort_keys=False)


def known_without_import(env_id: str) -> bool:
    """Whether ``env_id`` is known to be registered without importing its environment family: one of the
    paper's MiniHack tasks (:data:`~actors.envs.minihack_tasks.PAPER_TASKS`, all registered by MiniHack) or
    a Go1 id (:data:`~actors.envs.quadruped.registration.ENV_IDS`, registered with the package, which does
    not import MuJoCo). Neither MiniHack nor NLE is imported to answer; the quadruped package only for a
    ``dpnet/`` id."""
    from actors.envs.minihack_tasks import PAPER_TASKS

    if env_id in PAPER_TASKS:
        return True
    if env_id.startswith("dpnet/"):
        from actors.envs.quadruped.registration import ENV_IDS

        return env_id in ENV_IDS
    return False


def check_tasks(cfg: RunConfig, source: str = "") -> None:
    """Check that every task id names a known environment.

    A config whose ids are all :func:`known_without_import` passes without importing any environment family
    (so a MiniHack config's check imports neither MuJoCo nor the quadruped package, a Go1 config's not
    MiniHack or NLE); otherwise the families are imported and every registered id is compared.

    Raises:
        ConfigError: naming the task whose id is unknown (with the close matches among all known ids).
    """
    if all(known_without_import(t.id) for t in cfg.tasks):
        return
    from actors.envs.minihack_tasks import registered_minihack_ids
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
