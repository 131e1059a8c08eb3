"""Submitted configurations are data: every number has a range, names are safe directory names, YAML is
bounded (size, depth, aliases), binary files are refused, and the run directory stays in the runs root."""
from __future__ import annotations

import dataclasses
import json
import os
import resource
import subprocess
import sys
import time
import types
import typing
from pathlib import Path

import msgpack
import pytest

from curricula.loader import load_config, parse_config
from curricula.schema import RunConfig
from curricula.source import MAX_CONFIG_BYTES, MAX_DEPTH
from curricula.validate import ConfigError, to_plain
from learner.run.rundir import RunDirError, make_run_dir

ONE_TASK = "tasks: [{id: MiniHack-Room-Random-5x5-v0}]\n"


def _numeric_fields(cls: type, seen: set, out: list) -> list:
    """(dataclass, field, type) of every int/float field reachable from ``cls`` (through Optional, tuples
    and nested blocks; not into blocks another package parses, such as the model)."""
    if cls in seen:
        return out
    seen.add(cls)
    hints = typing.get_type_hints(cls)

    def leaves(tp: typing.Any) -> list:
        origin = typing.get_origin(tp)
        if origin in (typing.Union, types.UnionType, tuple, list):
            return [x for a in typing.get_args(tp) if a is not type(None) and a is not Ellipsis for x in leaves(a)]
        return [tp]

    for f in dataclasses.fields(cls):
        for leaf in leaves(hints[f.name]):
            if dataclasses.is_dataclass(leaf) and not callable(getattr(leaf, "from_config", None)):
                _numeric_fields(leaf, seen, out)
            elif leaf in (int, float):
                out.append((cls.__name__, f.name, leaf))
    return out


def test_every_number_of_the_schema_has_a_range() -> None:
    fields = _numeric_fields(RunConfig, set(), [])
    assert len(fields) > 40  # the walk does reach the nested blocks
    missing = []
    for cls_name, name, _tp in fields:
        cls = next(c for c in _all_blocks() if c.__name__ == cls_name)
        meta = {f.name: f.metadata for f in dataclasses.fields(cls)}[name]
        if "min" not in meta or "max" not in meta:
            missing.append(f"{cls_name}.{name}")
    assert missing == [], f"numeric fields without min and max: {missing}"


def _all_blocks() -> list:
    out, todo = [], [RunConfig]
    while todo:
        cls = todo.pop()
        if cls in out:
            continue
        out.append(cls)
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            for a in [hints[f.name], *typing.get_args(hints[f.name])]:
                for b in [a, *typing.get_args(a)]:
                    if dataclasses.is_dataclass(b) and not callable(getattr(b, "from_config", None)):
                        todo.append(b)
    return out


def test_every_maximum_fits_the_wire() -> None:
    """Every bound, and so every accepted value, encodes in msgpack."""
    for cls in _all_blocks():
        for f in dataclasses.fields(cls):
            for key in ("min", "max"):
                if key in f.metadata:
                    msgpack.packb(f.metadata[key])


@pytest.mark.parametrize("snippet, key, want", [
    ("actors: {envs_per_actor: 1e20}", "actors.envs_per_actor", "expected a value in [1, 4096], got 100000000000000000000"),
    ("actors: {unroll_length: 100001}", "actors.unroll_length", "expected a value in [1, 10000]"),
    ("seed: 99999999999999999999999", "seed", "expected a value in [0, 4_294_967_295]"),
    ("curriculum: {steps_per_task: 1e13}", "curriculum.steps_per_task", "expected a value in [1, 1_000_000_000_000]"),
    ("optimizer: {lr: .inf}", "optimizer.lr", "expected a value in [0.0, 10.0], got inf"),
    ("optimizer: {betas: [0.9, 1.5]}", "optimizer.betas[1]", "expected a value in [0.0, 0.999999], got 1.5"),
    ("loss: {discount: 1e400}", "loss.discount", "expected a value in [0.0, 1.0], got inf"),
])
def test_out_of_range_numbers_name_the_key_and_the_range(snippet: str, key: str, want: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_config(ONE_TASK + snippet + "\n", "sub.yaml")
    assert info.value.source == "sub.yaml" and info.value.path == key and want in info.value.problem


def test_the_whole_budget_is_bounded() -> None:
    text = ONE_TASK + "curriculum: {steps_per_task: 1e12, cycles: 10000}\n"
    with pytest.raises(ConfigError, match=r"curriculum: the run's budget of 10,000,000,000,000,000 steps exceeds"):
        parse_config(text, "big.yaml")


@pytest.mark.parametrize("snippet, key", [
    ("env: {env_kwargs: {reward_win: 100000000000000000000}}", "env.env_kwargs.reward_win"),
    ("tasks: [{id: MiniHack-Room-Random-5x5-v0, env_kwargs: {when: 2024-01-01}}]", "tasks[0].env_kwargs.when"),
    ("model: {arch: cnn, hidden: [100000000000000000000]}", "model.hidden"),
    ("model: {arch: cnn, kernel: 1000000}", "model.kernel"),
])
def test_free_form_values_must_fit_the_wire(snippet: str, key: str) -> None:
    text = snippet + "\n" if snippet.startswith("tasks") else ONE_TASK + snippet + "\n"
    with pytest.raises(ConfigError) as info:
        parse_config(text, "free.yaml")
    assert info.value.source == "free.yaml" and info.value.path == key, str(info.value)


def test_an_accepted_config_always_encodes() -> None:
    cfg = parse_config(ONE_TASK + "env: {env_kwargs: {x: [1, 2.5, {y: -9223372036854775808}]}}\n")
    msgpack.packb(to_plain(cfg))


@pytest.mark.parametrize("name", ["../../somewhere", "/tmp/abs", "a/b", ".hidden", "..", "", "x" * 65, "sp ace",
                                  "nul\x00", "é"])
def test_unsafe_run_names_are_refused(name: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_config(ONE_TASK + f"name: {json.dumps(name)}\n", "n.yaml")
    assert info.value.path == "name" and "letters, digits, '-', '_' and '.'" in info.value.problem


@pytest.mark.parametrize("name", ["run", "minihack-10-paper", "a.b_c-1", "x" * 64, "1e6"])
def test_safe_run_names_are_kept(name: str) -> None:
    assert parse_config(ONE_TASK + f"name: '{name}'\n").name == name


def test_make_run_dir_stays_in_the_root(tmp_path: Path) -> None:
    root = tmp_path / "runs"
    path = make_run_dir(str(root), "ok", "abcdef123")
    assert os.path.dirname(path) == str(root) and os.path.isdir(path) and path.endswith("-abcdef")
    for bad in ("../escape", "/abs/path", "a/../../b", ".."):
        with pytest.raises(RunDirError, match="name: expected"):
            make_run_dir(str(root), bad, "abcdef")
    assert sorted(os.listdir(tmp_path)) == ["runs"]


def test_make_run_dir_refuses_a_symlink_out_of_the_root(tmp_path: Path) -> None:
    root, outside = tmp_path / "runs", tmp_path / "elsewhere"
    root.mkdir()
    outside.mkdir()
    now = time.time()  # the directory name has the time in it: plant a link for every second of the call
    for dt in range(-1, 4):
        stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now + dt))
        (root / f"trap-{stamp}-abcdef").symlink_to(outside)
    with pytest.raises(RunDirError, match="outside the runs root"):
        make_run_dir(str(root), "trap", "abcdef")
    assert list(outside.iterdir()) == []


def test_a_symlinked_runs_root_is_fine(tmp_path: Path) -> None:
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    path = make_run_dir(str(tmp_path / "link"), "ok", "abc123")
    assert os.path.isdir(path) and os.listdir(tmp_path / "real") == [os.path.basename(path)]


# -- the file and its YAML ---------------------------------------------------------------------------

def _load_error(tmp_path: Path, data: bytes, name: str = "cfg.yaml") -> ConfigError:
    path = tmp_path / name
    path.write_bytes(data)
    with pytest.raises(ConfigError) as info:
        load_config(str(path))
    assert info.value.source == str(path)
    return info.value


def test_binary_file(tmp_path: Path) -> None:
    err = _load_error(tmp_path, bytes(range(256)) * 8, "model.pt")
    assert str(err).startswith(f"{tmp_path / 'model.pt'}: <top level>: not a text YAML file")


def test_non_utf8_file(tmp_path: Path) -> None:
    err = _load_error(tmp_path, ONE_TASK.encode() + "name: caf\xe9\n".encode("latin-1"))
    assert "not a text YAML file (not UTF-8 at byte" in str(err)


def test_control_characters_in_submitted_text() -> None:
    with pytest.raises(ConfigError, match=r"^<submitted>: <top level>: not a text YAML file \(character #x0001"):
        parse_config(ONE_TASK + "name: a\x01b\n", "<submitted>")


def test_oversized_file(tmp_path: Path) -> None:
    err = _load_error(tmp_path, ONE_TASK.encode() + b"#" * MAX_CONFIG_BYTES)
    assert "larger than 1,048,576 bytes" in str(err)
    with pytest.raises(ConfigError, match="larger than 1,048,576 bytes"):
        parse_config("#" * (MAX_CONFIG_BYTES + 1), "<submitted>")


def test_recursive_alias(tmp_path: Path) -> None:
    err = _load_error(tmp_path, ONE_TASK.encode() + b"env:\n  env_kwargs: &loop\n    again: *loop\n")
    assert "refused: an alias refers to a node that contains it (a recursive document)" in str(err)
    err = _load_error(tmp_path, b"&a [*a]\n")
    assert "recursive document" in str(err)


def test_deep_nesting(tmp_path: Path) -> None:
    err = _load_error(tmp_path, b"x: " + b"[" * 10_000 + b"]" * 10_000 + b"\n")
    assert f"refused: nested deeper than {MAX_DEPTH} levels" in str(err)
    chain = b"".join(b"a%d: &a%d [*a%d]\n" % (i, i, i - 1) for i in range(1, 200))
    err = _load_error(tmp_path, b"a0: &a0 []\n" + chain)
    assert "nested deeper than" in str(err)


def test_huge_integer_literal(tmp_path: Path) -> None:
    err = _load_error(tmp_path, ONE_TASK.encode() + b"seed: " + b"9" * 100_000 + b"\n")
    assert "not valid YAML" in str(err) or "seed: expected a value in" in str(err)


BOMB = (ONE_TASK + "env:\n  env_kwargs:\n    a0: &a0 [x, x, x, x, x, x, x, x, x, x]\n"
        + "".join(f"    a{i}: &a{i} [*a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, "
                  f"*a{i - 1}, *a{i - 1}, *a{i - 1}]\n" for i in range(1, 12)))


def test_alias_bomb_is_refused_in_bounded_memory(tmp_path: Path) -> None:
    """10^12 strings if expanded; the loader refuses it without expanding, in a process whose address
    space is capped at 1 GiB, through the CLI that every command shares (``dpnet check``)."""
    path = tmp_path / "bomb.yaml"
    path.write_text(BOMB)
    assert len(BOMB) < 2000

    def cap() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (1 << 30, 1 << 30))

    t0 = time.monotonic()
    out = subprocess.run([sys.executable, "-m", "deploy.cli", "check", str(path)], capture_output=True, text=True,
                         timeout=120, preexec_fn=cap, cwd=Path(__file__).resolve().parents[2])
    assert out.returncode == 2, out.stderr
    assert out.stderr.strip() == (f"dpnet: error: {path}: <top level>: refused: aliases expand the document "
                                  "beyond 1,000,000 nodes")
    assert time.monotonic() - t0 < 60


def test_small_aliases_are_still_fine() -> None:
    cfg = parse_config("env:\n  env_kwargs: &kw {reward_win: 2}\n"
                       "tasks:\n  - {id: MiniHack-Room-Random-5x5-v0, env_kwargs: *kw}\n")
    assert cfg.tasks[0].env_kwargs == {"reward_win": 2}


@pytest.mark.parametrize("text, where", [
    (ONE_TASK + "seed: 1\nname: a\nseed: 7\n", "line 4, column 1: duplicate key 'seed' (first on line 2)"),
    (ONE_TASK + "model:\n  core: {kind: lstm, kind: none, hidden: 64}\n",
     "line 3, column 22: duplicate key 'kind' (first on line 3)"),
    (ONE_TASK + "model: {arch: cnn}\nseed: 2\nmodel: {arch: dpnet-cnn}\n", "line 4, column 1: duplicate key 'model'"),
])
def test_a_key_written_twice_in_one_mapping_is_refused_with_its_line(text: str, where: str) -> None:
    """PyYAML keeps the last of two equal keys silently: a second `model:` block pasted into a file replaced
    the first unseen, and `{kind: lstm, kind: none, hidden: 64}` was reported as a misplaced hidden."""
    with pytest.raises(ConfigError) as info:
        parse_config(text, "d.yaml")
    assert str(info.value).startswith("d.yaml: <top level>: not valid YAML at ") and where in str(info.value)


def test_equal_keys_in_different_mappings_and_merge_overrides_are_kept() -> None:
    cfg = parse_config("tasks: [{id: MiniHack-Room-Random-5x5-v0, name: a}, {id: MiniHack-Room-Dark-5x5-v0, name: b}]\n"
                       "learner: &l {batch_size: 8, max_policy_lag: 4}\n"
                       "actors: {count: 1}\n")
    assert [t.label for t in cfg.tasks] == ["a", "b"] and cfg.learner.batch_size == 8
    from curricula.source import load_yaml

    assert load_yaml("base: &b {x: 1, y: 2}\nd:\n  <<: *b\n  x: 3\n", "m.yaml")["d"] == {"x": 3, "y": 2}
