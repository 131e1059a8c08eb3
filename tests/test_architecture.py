"""The architecture rules of docs/ARCHITECTURE.md, checked on the source: who may import whom, module size.

Every ``import`` and ``from ... import`` statement of every module in our packages is read with ``ast``
(imports inside functions count too: a lazy import is still a dependency). A rule names, for the
modules under one prefix, the prefixes of ours they may import; anything of ours outside those is a
violation. Relative imports are resolved against the importing module.
"""
from __future__ import annotations

import ast
from pathlib import Path
from typing import Iterator

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("protocol", "actors", "learner", "curricula", "deploy")
MAX_MODULE_LINES = 400

# (modules under this prefix, the prefixes of ours they may import); the most specific prefix wins.
RULES: dict[str, tuple[str, ...]] = {
    "protocol": ("protocol",),
    "actors.envs": ("actors.envs",),  # the environment layer: nothing of the actor loop, nothing else of ours
    "actors": ("actors", "protocol", "learner.models"),
    "learner.models": ("learner.models",),  # the networks: what actors and learner share
    "learner": ("learner", "protocol", "curricula", "actors.envs"),
    "curricula": ("curricula", "actors.envs", "learner.models"),
    "deploy": PACKAGES,
}


def rule_for(module: str) -> tuple[str, tuple[str, ...]]:
    """The most specific rule whose prefix covers ``module``."""
    best = max((p for p in RULES if module == p or module.startswith(p + ".")), key=len)
    return best, RULES[best]


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def imported_modules(source: str, module: str, is_package: bool) -> Iterator[tuple[int, str]]:
    """``(line, imported module)`` for every import in ``source`` (relative imports resolved)."""
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if is_package else module.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            yield node.lineno, name
            for alias in node.names:  # `from learner import service` imports learner.service
                yield node.lineno, f"{name}.{alias.name}"


def violations(source: str, module: str, is_package: bool = False) -> list[str]:
    """The imports of ``source`` (module ``module``) that its rule forbids, as readable lines."""
    prefix, allowed = rule_for(module)
    out = []
    for line, name in imported_modules(source, module, is_package):
        if name.split(".")[0] not in PACKAGES:
            continue  # not ours
        if not any(_within(name, a) for a in allowed):
            out.append(f"{module}:{line} imports {name} (modules under {prefix} may import only {', '.join(allowed)})")
    return sorted(set(out))


def our_modules() -> Iterator[tuple[Path, str, bool]]:
    """``(path, dotted name, is package __init__)`` of every module in our packages."""
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            rel = path.relative_to(REPO).with_suffix("")
            parts = list(rel.parts)
            is_pkg = parts[-1] == "__init__"
            if is_pkg:
                parts = parts[:-1]
            yield path, ".".join(parts), is_pkg


def test_every_package_keeps_its_import_rules() -> None:
    found = []
    for path, module, is_pkg in our_modules():
        found += violations(path.read_text(encoding="utf-8"), module, is_pkg)
    assert not found, "import rules broken:\n" + "\n".join(found)


def test_every_module_is_small() -> None:
    big = [f"{p.relative_to(REPO)}: {n} lines" for p, _m, _k in our_modules()
           if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_MODULE_LINES]
    assert not big, f"modules over {MAX_MODULE_LINES} lines:\n" + "\n".join(big)


@pytest.mark.parametrize("module, source", [
    ("protocol.codec", "from learner.models import build_model"),
    ("protocol.codec", "import actors"),
    ("actors.envs.minihack", "from actors.policy import ActorPolicy"),
    ("actors.envs.quadruped.batch", "from ...vector import LockstepEnvs"),  # relative: actors.vector
    ("actors.actor", "from learner.run.state import Run"),
    ("actors.actor", "def f():\n    from curricula.schema import RunConfig\n"),  # a lazy import counts
    ("learner.service", "from actors.actor import Actor"),
    ("learner.run.state", "import deploy.cli"),
    ("learner.models.plain", "from learner.algo.losses import LossConfig"),
    ("curricula.schema", "from learner.algo.losses import LossConfig"),
    ("curricula.loader", "from learner import service"),
    ("curricula.controller", "from actors.vector import LockstepEnvs"),
])
def test_a_forbidden_import_is_caught(module: str, source: str) -> None:
    assert violations(source, module), f"{module}: {source!r} should break a rule"


@pytest.mark.parametrize("module, source", [
    ("protocol.codec", "from protocol.messages import Kind\nimport numpy"),
    ("actors.actor", "from learner.models import build_model\nfrom protocol.trajectory import Trajectory"),
    ("actors.actor", "from actors.envs.tasks import spaces_from_meta"),
    ("learner.run.state", "from actors.envs.tasks import describe_task_set\nfrom curricula.controller import Controller"),
    ("curricula.loader", "from actors.envs.minihack import registered_minihack_ids\nfrom learner.models import parse"),
    ("deploy.cli", "from learner.service import LearnerService\nfrom actors.actor import Actor"),
])
def test_an_allowed_import_passes(module: str, source: str) -> None:
    assert violations(source, module) == []
