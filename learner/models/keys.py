"""Typed reading of one plain ``model:`` mapping, with errors that name the key path.

A :class:`KeyReader` hands out each key's value checked against its expected type, remembers which keys
were asked for, and rejects the rest (``model.spn: unknown key (did you mean 'span'?)``). The
architecture parsers (:mod:`learner.models.dpnet_config`, :mod:`learner.models.plain_config`) use it.
"""
from __future__ import annotations

import difflib
from typing import Any, Callable, Mapping, Sequence

from learner.models.errors import ModelConfigError

MAX_MODEL_INT = 65_536
"""Largest integer a ``model:`` key takes (a width, a channel count, an embedding table, a span): larger
ones cannot build a model, and every number of a configuration must fit the wire (msgpack: 64 bits)."""
MAX_LIST_LENGTH = 256
"""Most items of a list key (layers of a trunk, blocks of a CNN)."""


class KeyReader:
    """Reads typed keys from one mapping, remembering which were used so unknown keys can be rejected."""

    def __init__(self, params: Mapping[str, Any], path: str = "model") -> None:
        if not isinstance(params, Mapping):
            raise ModelConfigError(f"{path}: expected a mapping, got {type(params).__name__}")
        self.params, self.path, self.used = params, path, {"arch"}

    def key(self, name: str) -> str:
        """The dotted path of key ``name``."""
        return f"{self.path}.{name}"

    def raw(self, name: str, default: Any) -> Any:
        """The value of ``name`` (or ``default``), marking it used."""
        self.used.add(name)
        return self.params.get(name, default)

    def boolean(self, name: str, default: bool) -> bool:
        """A true/false key."""
        value = self.raw(name, default)
        if not isinstance(value, bool):
            raise ModelConfigError(f"{self.key(name)}: expected true or false, got {value!r}")
        return value

    def integer(self, name: str, default: int | None, minimum: int = 0, maximum: int = MAX_MODEL_INT) -> int | None:
        """An integer key in ``[minimum, maximum]`` (``None`` allowed only when it is the default)."""
        value = self.raw(name, default)
        if value is None and default is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise ModelConfigError(f"{self.key(name)}: expected an integer >= {minimum}, got {value!r}")
        if value > maximum:
            raise ModelConfigError(f"{self.key(name)}: expected an integer in [{minimum}, {maximum}], got {value!r}")
        return value

    def number(self, name: str, default: float, check: Callable[[float], bool], expected: str) -> float:
        """A float key satisfying ``check``."""
        value = self.raw(name, default)
        try:
            ok = not isinstance(value, bool) and isinstance(value, (int, float)) and check(float(value))
        except OverflowError:  # an integer beyond any float
            ok = False
        if not ok:
            raise ModelConfigError(f"{self.key(name)}: expected {expected}, got {value!r}")
        return float(value)

    def choice(self, name: str, default: str, options: Sequence[str]) -> str:
        """A string key from ``options``."""
        value = self.raw(name, default)
        if value not in options:
            quoted = " or ".join(repr(o) for o in options) if len(options) == 2 else f"one of {list(options)}"
            raise ModelConfigError(f"{self.key(name)}: expected {quoted}, got {value!r}")
        return str(value)

    def int_list(self, name: str, default: Sequence[int], minimum: int = 1, allow_int: bool = False,
                 allow_empty: bool = False) -> tuple[int, ...]:
        """A list of integers (or one integer when ``allow_int``)."""
        value = self.raw(name, list(default))
        if allow_int and isinstance(value, int) and not isinstance(value, bool):
            value = [value]
        ok = isinstance(value, (list, tuple)) and (allow_empty or len(value) > 0) and all(
            isinstance(v, int) and not isinstance(v, bool) and v >= minimum for v in value)
        if not ok:
            raise ModelConfigError(f"{self.key(name)}: expected a list of integers >= {minimum}, got {value!r}")
        if len(value) > MAX_LIST_LENGTH or max(value, default=minimum) > MAX_MODEL_INT:
            raise ModelConfigError(f"{self.key(name)}: expected at most {MAX_LIST_LENGTH} integers in "
                                   f"[{minimum}, {MAX_MODEL_INT}], got {value!r}")
        return tuple(int(v) for v in value)

    def finish(self) -> None:
        """Raise on the first key that no reader asked for."""
        unknown = sorted(set(self.params) - self.used)
        if unknown:
            known = sorted(self.used - {"arch"})
            near = difflib.get_close_matches(str(unknown[0]), known, n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise ModelConfigError(f"{self.key(unknown[0])}: unknown key{hint}; expected one of {known}")
