"""Validate plain YAML data into frozen dataclasses, with errors that say file, key path and what was expected.

A dataclass field may carry ``metadata`` with ``min``/``max`` (inclusive bounds, applied to each item
of a list), ``choices`` (allowed values), ``pattern`` (a compiled regular expression a string must match
in full, described by ``pattern_doc``) and ``doc`` (shown in errors). Supported annotations: ``int``,
``float``, ``str``, ``bool``, ``Optional[X]``, ``tuple[X, ...]``, ``dict[str, Any]``, ``Any``,
``Literal``, nested dataclasses and classes with a ``from_config(value, path)`` class method (a block another package parses, such as
``learner.models.ModelConfig``; its ValueErrors say ``key.path: problem``). Numbers written as ``1e6``
(which YAML reads as a string) are accepted for numeric fields.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
import re
import types
import typing
from typing import Any, Mapping, Optional, TypeVar, Union

T = TypeVar("T")

RUN_NAME_MAX = 64
RUN_NAME_PATTERN = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]{0,%d}" % (RUN_NAME_MAX - 1))
RUN_NAME_DOC = (f"a run name of letters, digits, '-', '_' and '.' (not first), at most {RUN_NAME_MAX} "
                "characters (it names the run directory)")
"""A run's ``name`` is a single safe directory name: no ``/``, no ``..``, no hidden directory. A name that
does not match is refused (not rewritten), so the directory is always the one the name says."""


def check_run_name(name: Any) -> str:
    """``name`` if it is a safe run name (:data:`RUN_NAME_PATTERN`), else ValueError saying what is allowed."""
    if not isinstance(name, str) or not RUN_NAME_PATTERN.fullmatch(name):
        raise ValueError(f"name: expected {RUN_NAME_DOC}, got {name!r}")
    return name


def setting(default: Any = None, doc: str = "", factory: Any = None, **meta: Any) -> Any:
    """A dataclass field of a config block: its default (or ``factory``), its ``doc`` (shown in errors) and
    the checks in ``meta`` (``min``, ``max``, ``choices``, ``pattern``) that :func:`from_mapping` applies."""
    meta["doc"] = doc
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _key_path(exc: ValueError) -> Optional[tuple[str, str]]:
    """``(key path, problem)`` of an error that names its full key path (``ModelConfigError`` does)."""
    path, problem = getattr(exc, "key_path", None), getattr(exc, "problem", None)
    return (path, problem) if isinstance(path, str) and path and isinstance(problem, str) and problem else None


class ConfigError(ValueError):
    """A configuration value is missing, unknown or wrong. The text names the file and the key path."""

    def __init__(self, source: str, path: str, problem: str) -> None:
        self.source, self.path, self.problem = source, path, problem
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{path or '<top level>'}: {problem}")


def _describe(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if tp is int:
        return "an integer"
    if tp is float:
        return "a number"
    if tp is str:
        return "a string"
    if tp is bool:
        return "true or false"
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    if origin in (tuple, list):
        return f"a list of {_describe(typing.get_args(tp)[0])}"
    if origin in (dict, Mapping):
        return "a mapping"
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin in (Union, types.UnionType):
        return " or ".join(_describe(a) if a is not type(None) else "null" for a in typing.get_args(tp))
    return str(tp)


def _number(value: Any) -> Optional[float]:
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, str):
        try:
            return float(value.replace("_", ""))
        except ValueError:
            return None
    return None


def convert(tp: Any, value: Any, source: str, path: str) -> Any:
    """Convert ``value`` to annotation ``tp`` or raise :class:`ConfigError` at ``path``."""
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if origin in (Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return convert(arg, value, source, path)
            except ConfigError as exc:
                errors.append(exc)
        raise ConfigError(source, path, f"expected {_describe(tp)}, got {value!r}")
    if isinstance(tp, type) and callable(getattr(tp, "from_config", None)):
        try:
            return tp.from_config(value, path)
        except ValueError as exc:
            where = _key_path(exc)
            raise ConfigError(source, *(where or (path, str(exc)))) from None
    if dataclasses.is_dataclass(tp):
        return from_mapping(tp, value, source, path)
    if origin is typing.Literal:
        if value in typing.get_args(tp):
            return value
        raise ConfigError(source, path, f"expected {_describe(tp)}, got {value!r}")
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(source, path, f"expected true or false, got {value!r}")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value  # exact, also beyond float precision
        num = _number(value)
        if num is None or not math.isfinite(num) or num != int(num):
            raise ConfigError(source, path, f"expected an integer, got {value!r}")
        return int(num)
    if tp is float:
        num = _number(value)
        if num is None or math.isnan(num):  # NaN would slip past every min/max bound
            raise ConfigError(source, path, f"expected a number, got {value!r}")
        return num
    if tp is str:
        if isinstance(value, str):
            return value
        raise ConfigError(source, path, f"expected a string, got {value!r}")
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(source, path, f"expected {_describe(tp)}, got {value!r}")
        (item,) = typing.get_args(tp)[:1]
        return tuple(convert(item, v, source, f"{path}[{i}]") for i, v in enumerate(value))
    if origin in (dict, Mapping) or tp is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(source, path, f"expected a mapping, got {value!r}")
        args = typing.get_args(tp)
        val_tp = args[1] if len(args) == 2 else Any
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise ConfigError(source, path, f"keys must be strings, got {k!r}")
            out[k] = convert(val_tp, v, source, f"{path}.{k}")
        return out
    raise TypeError(f"unsupported annotation {tp!r} at {path}")


def _bound(value: Any) -> str:
    """A bound as an error shows it: ``4096``, ``1_000_000_000_000``, ``0.5``, ``1e+09``."""
    if isinstance(value, int) and not isinstance(value, bool):
        return f"{value:_}" if abs(value) >= 100_000 else str(value)
    if isinstance(value, float) and value != 0 and not 1e-4 <= abs(value) < 1e6:
        return f"{value:g}"
    return repr(value)


def _check_meta(meta: Mapping[str, Any], value: Any, source: str, path: str) -> None:
    """Apply a field's ``choices``, ``min``/``max`` (to each item of a list) and ``pattern`` checks."""
    if value is None:
        return
    if isinstance(value, tuple) and ("min" in meta or "max" in meta):
        for i, item in enumerate(value):
            _check_meta(meta, item, source, f"{path}[{i}]")
        return
    if "choices" in meta and value not in meta["choices"]:
        raise ConfigError(source, path, f"expected one of {list(meta['choices'])}, got {value!r}")
    lo, hi = meta.get("min"), meta.get("max")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        want = (f"a value in [{_bound(lo)}, {_bound(hi)}]" if lo is not None and hi is not None
                else f"a value >= {_bound(lo)}" if lo is not None else f"a value <= {_bound(hi)}")
        raise ConfigError(source, path, f"expected {want}, got {value!r}")
    pattern = meta.get("pattern")
    if pattern is not None and not pattern.fullmatch(value):
        raise ConfigError(source, path, f"expected {meta.get('pattern_doc') or pattern.pattern}, got {value!r}")


def from_mapping(cls: type[T], data: Any, source: str = "", path: str = "") -> T:
    """Build dataclass ``cls`` from the mapping ``data``, validating every key recursively.

    Raises:
        ConfigError: for an unknown key (with the closest valid one suggested), a missing required
            key, or a value of the wrong type or outside its bounds.
    """
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(source, path, f"expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in data:
        if key not in fields:
            near = difflib.get_close_matches(str(key), list(fields), n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise ConfigError(source, _join(path, str(key)), f"unknown key{hint}; expected one of {sorted(fields)}")
    kwargs = {}
    for name, f in fields.items():
        sub = _join(path, name)
        if name in data:
            value = convert(hints[name], data[name], source, sub)
            _check_meta(f.metadata, value, source, sub)
            kwargs[name] = value
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            doc = f.metadata.get("doc")
            raise ConfigError(source, sub, f"required key is missing ({doc or _describe(hints[name])})")
    try:
        obj = cls(**kwargs)  # a __post_init__ may check values too
        check = getattr(obj, "validate", None)
        if callable(check):
            check()
    except ConfigError:
        raise
    except ValueError as exc:
        where = _key_path(exc)  # an error that knows its key path below this block
        if where is not None:
            raise ConfigError(source, _join(path, where[0]), where[1]) from None
        # checks say "field: problem"; put the field into the key path where it belongs
        key, sep, problem = str(exc).partition(": ")
        if sep and key in fields:
            raise ConfigError(source, _join(path, key), problem) from None
        raise ConfigError(source, path, str(exc)) from None
    return obj


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def to_plain(obj: Any) -> Any:
    """Turn a (nested) config dataclass back into plain YAML-able data."""
    if callable(getattr(obj, "to_mapping", None)):
        return to_plain(obj.to_mapping())
    if dataclasses.is_dataclass(obj):
        return {f.name: to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    if isinstance(obj, Mapping):
        return {k: to_plain(v) for k, v in obj.items()}
    return obj
