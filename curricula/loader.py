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


def check_observation(cfg: RunConfig, source: str = "") -> None:
    """Check that ``env.observation`` names a preset of the tasks' family (MiniHack or the Go1), without
    importing either family's simulation; a task set of another family (``actors.envs.register_family``)
    is left to that family's factory.

    Raises:
        ConfigError: at ``env.observation``, for an unknown preset (with the close match) or one of the
            other family's.
    """
    import difflib

    from actors.envs.observations import OBSERVATION_PRESETS as MINIHACK_PRESETS

    name = cfg.env.observation
    if all(t.id.startswith("MiniHack-") for t in cfg.tasks):
        family = "MiniHack"
        if name in MINIHACK_PRESETS:
            return  # the common case imports nothing of the Go1 package
    elif all(t.id.startswith("dpnet/Go1-") for t in cfg.tasks):
        family = "quadruped (dpnet/Go1-*)"
    else:  # a mixed set (refused by describe_task_set) or a registered family of the user's, with its own presets
        return
    from actors.envs.quadruped.registration import OBSERVATION_PRESETS as GO1_PRESETS

    families = {"MiniHack": tuple(sorted(MINIHACK_PRESETS)), "quadruped (dpnet/Go1-*)": GO1_PRESETS}
    valid = families[family]
    if name in valid:
        return
    other = next((f for f, names in families.items() if f != family and name in names), None)
    if other is not None:
        hint = " (env.observation defaults to glyph-crop, so a Go1 config must set it)" if name == "glyph-crop" else ""
        raise ConfigError(source, "env.observation", f"{name!r} is a {other} preset; {family} tasks take "
                                                     f"{', '.join(valid)}{hint}")
    near = difflib.get_close_matches(name, [n for names in families.values() for n in names], n=1)
    hint = f" (did you mean {near[0]!r}?)" if near else ""
    raise ConfigError(source, "env.observation", f"unknown observation preset {name!r}{hint}; {family} tasks "
                                                 f"take {', '.join(valid)}")


def check_tasks(cfg: RunConfig, source: str = "") -> None:
    """Check that every task id names a known environment, and that ``env.observation`` is a preset of
    their family (:func:`check_observation`).

    A config whose ids are all :func:`known_without_import` passes without importing any environment family
    (so a MiniHack config's check imports neither MuJoCo nor the quadruped package, a Go1 config's not
    MiniHack or NLE); otherwise the families are imported and every registered id is compared.

    Raises:
        ConfigError: naming the task whose id is unknown (with the close matches among all known ids).
    """
    _check_ids(cfg, source)
    check_observation(cfg, source)


def _check_ids(cfg: RunConfig, source: str) -> None:
    """The id half of :func:`check_tasks`."""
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
