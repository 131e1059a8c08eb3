"""Reading a run configuration's text as untrusted data: bounded in size, depth and alias expansion.

Every way a configuration enters dpnet (``dpnet run``, ``submit``, ``check``, ``learner --config`` and
the learner's SUBMIT handler) goes through :func:`read_config_text` (files) and :func:`load_yaml`
(text), by way of :func:`curricula.loader.parse_config`. Whatever the input, the result is plain data
a sane run could have written, or a :class:`ConfigError` naming the file:

- the text is at most :data:`MAX_CONFIG_BYTES` of UTF-8 (a binary or non-UTF-8 file is "not a text
  YAML file");
- the document nests at most :data:`MAX_DEPTH` levels and, with every alias expanded, holds at most
  :data:`MAX_NODES` nodes (an alias bomb cannot blow up the memory of whoever walks the data);
  an alias that refers to itself (a recursive document) is refused;
- only the standard YAML scalars (no tags that build Python objects: ``yaml.SafeLoader``);
- no key twice in one mapping ("duplicate key 'seed' (first on line 2)", with the line of the second).

:func:`check_wire_safe` then checks the validated configuration's plain data: every value must be
something msgpack carries to the actors (an integer within 64 bits, a finite or infinite float, a
string, a list, a mapping with string keys), so that no configuration can make a task assignment
that cannot be sent.
"""
from __future__ import annotations

import os
from typing import Any

import yaml

from curricula.validate import ConfigError

MAX_CONFIG_BYTES = 1 << 20
"""Largest configuration accepted (1 MiB; the shipped curricula are a few KiB)."""
MAX_DEPTH = 64
"""Deepest nesting of mappings and lists, aliases followed."""
MAX_NODES = 1_000_000
"""Most YAML nodes of a document with every alias expanded (about what 1 MiB of text can hold without
aliases)."""
WIRE_INT_MIN, WIRE_INT_MAX = -(1 << 63), (1 << 64) - 1
"""The integers msgpack encodes."""


class _BoundedLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses documents nested deeper than :data:`MAX_DEPTH` while composing
    (PyYAML's composer recurses, so deeper text would overflow the interpreter's stack)."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:  # noqa: D102  (PyYAML's hook)
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise _LimitError(f"nested deeper than {MAX_DEPTH} levels")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> Any:  # noqa: D102  (PyYAML's hook)
        # a key written twice in one mapping is a mistake (YAML 1.2 forbids it; PyYAML keeps the last one
        # silently, so a second `model:` block pasted into a file would replace the first unseen)
        if isinstance(node, yaml.MappingNode):
            first: dict[Any, Any] = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":  # `<<:` merges may be overridden on purpose
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    seen = first.setdefault(key, key_node.start_mark)
                except TypeError:  # an unhashable key: SafeConstructor's own error says so
                    continue
                if seen is not key_node.start_mark:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {key!r} (first on line {seen.line + 1})", key_node.start_mark)
        return super().construct_mapping(node, deep=deep)


class _LimitError(Exception):
    """A document over one of this module's limits (turned into a ConfigError by :func:`load_yaml`)."""


def _expanded_size(root: yaml.Node) -> int:
    """Nodes of the document under ``root`` with every alias expanded (shared nodes counted each time
    they are reached), computed once per distinct node, together with the depth aliases lead to.

    Raises:
        _LimitError: for a recursive alias, a depth over MAX_DEPTH or a size over MAX_NODES.
    """
    memo: dict[int, tuple[int, int]] = {}  # id(node) -> (expanded nodes, height)
    active: set[int] = set()

    def walk(node: yaml.Node, depth: int) -> tuple[int, int]:
        key = id(node)
        if key in active:
            raise _LimitError("an alias refers to a node that contains it (a recursive document)")
        if key not in memo:
            if depth > MAX_DEPTH:
                raise _LimitError(f"nested deeper than {MAX_DEPTH} levels once aliases are expanded")
            active.add(key)
            children = (node.value if isinstance(node, yaml.SequenceNode)
                        else [x for kv in node.value for x in kv] if isinstance(node, yaml.MappingNode) else [])
            count, height = 1, 1
            for child in children:
                c, h = walk(child, depth + 1)
                count, height = count + c, max(height, h + 1)
                if count > MAX_NODES:
                    raise _LimitError(f"aliases expand the document beyond {MAX_NODES:,} nodes")
            active.discard(key)
            memo[key] = (count, height)
        count, height = memo[key]
        if depth - 1 + height > MAX_DEPTH:
            raise _LimitError(f"nested deeper than {MAX_DEPTH} levels once aliases are expanded")
        return count, height

    return walk(root, 1)[0]


def load_yaml(text: str, source: str) -> Any:
    """Parse YAML ``text`` (from ``source``, named in errors) within this module's limits.

    Raises:
        ConfigError: naming ``source`` for text over MAX_CONFIG_BYTES, a syntax error (with line and
            column), nesting over MAX_DEPTH, an alias expansion over MAX_NODES, a recursive alias, or a
            scalar YAML cannot turn into a value (e.g. an integer of thousands of digits).
    """
    if not isinstance(text, str):
        raise ConfigError(source, "", f"expected YAML text, got {type(text).__name__}")
    if len(text) > MAX_CONFIG_BYTES or len(text.encode("utf-8", "surrogatepass")) > MAX_CONFIG_BYTES:
        raise ConfigError(source, "", f"larger than {MAX_CONFIG_BYTES:,} bytes; not a run configuration")
    if "\x00" in text:
        raise ConfigError(source, "", "not a text YAML file (it contains NUL bytes)")
    loader = None
    try:
        loader = _BoundedLoader(text)  # its reader refuses control characters at once
        node = loader.get_single_node()
        if node is None:
            return None
        _expanded_size(node)
        return loader.construct_document(node)
    except _LimitError as exc:
        raise ConfigError(source, "", f"refused: {exc}") from None
    except yaml.reader.ReaderError as exc:  # control characters: binary data sent as text
        ch = exc.character if isinstance(exc.character, int) else ord(str(exc.character)[:1] or "?")
        raise ConfigError(source, "", f"not a text YAML file (character #x{ch:04x} at position "
                                      f"{exc.position})") from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark is not None else "?"
        raise ConfigError(source, "", f"not valid YAML at {where}: {exc.problem or exc}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(source, "", f"not valid YAML: {exc}") from None
    except (ValueError, OverflowError, RecursionError) as exc:  # e.g. an int beyond Python's digit limit
        raise ConfigError(source, "", f"not valid YAML: {type(exc).__name__}: {exc}") from None
    finally:
        if loader is not None:
            loader.dispose()


def read_config_text(path: str) -> str:
    """The text of the configuration file ``path``: at most MAX_CONFIG_BYTES of UTF-8.

    Raises:
        ConfigError: naming ``path`` if it is missing, not a regular file, unreadable, too large, or
            binary / not UTF-8 ("not a text YAML file").
    """
    if not os.path.exists(path):
        raise ConfigError(path, "", "no such file")
    if not os.path.isfile(path):
        raise ConfigError(path, "", "not a regular file")
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise ConfigError(path, "", f"cannot read: {exc.strerror or exc}") from None
    if len(data) > MAX_CONFIG_BYTES:
        raise ConfigError(path, "", f"larger than {MAX_CONFIG_BYTES:,} bytes; not a run configuration")
    if b"\x00" in data:
        raise ConfigError(path, "", "not a text YAML file (it contains NUL bytes)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(path, "", f"not a text YAML file (not UTF-8 at byte {exc.start})") from None


def check_wire_safe(data: Any, source: str, path: str = "") -> None:
    """Check that plain config data can travel in a msgpack message (to the actors).

    Raises:
        ConfigError: naming the key path of an integer outside 64 bits, a mapping key that is not a
            string, or a value of a type msgpack does not carry (a date, a set, ...).
    """
    if data is None or isinstance(data, (bool, float, str)):
        return
    if isinstance(data, int):
        if not WIRE_INT_MIN <= data <= WIRE_INT_MAX:
            raise ConfigError(source, path, f"integer {data} is outside the 64-bit range the wire carries")
        return
    if isinstance(data, (list, tuple)):
        for i, v in enumerate(data):
            check_wire_safe(v, source, f"{path}[{i}]")
        return
    if isinstance(data, dict):
        for k, v in data.items():
            if not isinstance(k, str):
                raise ConfigError(source, path, f"keys must be strings, got {k!r}")
            check_wire_safe(v, source, f"{path}.{k}" if path else k)
        return
    raise ConfigError(source, path, f"expected a number, string, list or mapping, got {type(data).__name__} "
                                    f"{data!r}")
