"""The ``model:`` block, parsed once into a typed, frozen :class:`ModelConfig`.

:func:`parse_model_config` checks everything that does not depend on the observation space: the
architecture, every key of it (unknown keys with a did-you-mean hint, types, bounds, cross-key rules)
and the observation-normalisation keys. Config loading (``curricula.loader``) calls it, so a wrong
model key fails at load with the file and key path; ``build_model`` then only adds the checks that
need the spaces (a CNN needs an image, ``actor_obs`` must fit the observation, ...).

A :class:`ModelConfig` keeps the block as written (:meth:`ModelConfig.to_mapping` gives it back as
plain data for the wire and checkpoints) and the typed settings of its architecture in ``spec``. It
also reads like a read-only mapping of that block (``cfg["span"]``, ``dict(cfg)``), so code that
passes a model block along need not care which form it holds.
"""
from __future__ import annotations

import difflib
import importlib
import math
from dataclasses import dataclass
from typing import Any, Iterator, Mapping, Union

from learner.models.errors import ModelConfigError

# arch -> ("module:parser", "module:builder"); imported lazily so that importing learner.models stays cheap.
ARCHS: dict[str, tuple[str, str]] = {
    "cnn": ("learner.models.plain_config:parse_plain_cnn", "learner.models.plain:build_cnn"),
    "mlp": ("learner.models.plain_config:parse_plain_mlp", "learner.models.plain:build_mlp"),
    "dpnet-mlp": ("learner.models.dpnet_config:parse_mlp", "learner.models.dpnet:build_dpnet_mlp"),
    "dpnet-cnn": ("learner.models.config:_parse_dpnet_cnn", "learner.models.dpnet:build_dpnet_cnn"),
}
DPNET_ARCHS = ("dpnet-mlp", "dpnet-cnn")
NORMALIZE_KEYS = ("normalize_obs", "normalize_clip")
GROW_KEYS = ("gating", "span", "shortcuts", "self_dilation", "backbone_gating", "branch_gating", "proc_layers",
             "proc_hidden", "gate_layers", "gate_hidden", "init")
"""The keys a growth may change: the auxiliary branches and gates (``BranchConfig``), not the backbone."""


def available_archs() -> list[str]:
    """The architecture names a ``model:`` block may give."""
    return sorted(ARCHS)


def load_function(spec: str) -> Any:
    """The function ``"module:name"`` names (the registry's lazy import)."""
    module, func = spec.split(":")
    return getattr(importlib.import_module(module), func)


def _parse_dpnet_cnn(params: Mapping[str, Any], path: str) -> Any:
    from learner.models.dpnet_config import parse_cnn
    from learner.models.settings import NUM_GLYPHS

    return parse_cnn(params, NUM_GLYPHS, path)


def _freeze(value: Any) -> Any:
    """YAML data made immutable: lists -> tuples, mappings -> sorted tuples of items in a ``_Frozen``."""
    if isinstance(value, Mapping):
        return _Frozen(tuple((str(k), _freeze(v)) for k, v in value.items()))
    if isinstance(value, (list, tuple)):
        return tuple(_freeze(v) for v in value)
    return value


def _thaw(value: Any) -> Any:
    """Plain YAML data (dicts and lists) again, a fresh copy."""
    if isinstance(value, _Frozen):
        return {k: _thaw(v) for k, v in value.items}
    if isinstance(value, tuple):
        return [_thaw(v) for v in value]
    return value


@dataclass(frozen=True)
class _Frozen:
    """An immutable nested mapping (kept in key order as written)."""

    items: tuple[tuple[str, Any], ...]


@dataclass(frozen=True, eq=False)
class ModelConfig(Mapping[str, Any]):
    """A validated ``model:`` block.

    Attributes:
        arch: the architecture (a key of :data:`ARCHS`).
        spec: the architecture's typed settings (``MLPConfig``, ``CNNConfig``, ``PlainCNNConfig`` or
            ``PlainMLPConfig``), every default spelled out.
        normalize_obs: wrap the network in running observation normalisation (float observations only).
        normalize_clip: clip normalised observations to ``[-c, c]``.
        block: the block as written, frozen (what :meth:`to_mapping` returns as plain data).
    """

    arch: str
    spec: Any
    normalize_obs: bool
    normalize_clip: float
    block: _Frozen

    @classmethod
    def from_config(cls, value: Any, path: str = "model") -> "ModelConfig":
        """:func:`parse_model_config` (the hook ``curricula.validate`` calls for a ``model:`` field)."""
        return parse_model_config(value, path)

    def to_mapping(self) -> dict[str, Any]:
        """The block as plain data (a fresh dict of lists and dicts), e.g. for the wire and checkpoints."""
        return _thaw(self.block)

    @property
    def core(self) -> Any:
        """The recurrent core (a :class:`learner.models.core.CoreConfig`; ``kind: none`` without one)."""
        from learner.models.settings import NO_CORE

        return getattr(self.spec, "core", NO_CORE)

    @property
    def recurrent(self) -> bool:
        """Whether the model has a recurrent core (``model.core.kind`` other than none)."""
        return bool(self.core.recurrent)

    def arch_params(self) -> dict[str, Any]:
        """The keys of the architecture itself (without ``arch`` and the normalisation keys)."""
        return {k: v for k, v in self.to_mapping().items() if k != "arch" and k not in NORMALIZE_KEYS}

    def grown(self, changes: Mapping[str, Any], path: str = "grow_model") -> "ModelConfig":
        """This DPNet block with the branch keys ``changes`` (a growth stage's) merged over it.

        Raises:
            ModelConfigError: naming ``path`` if this is not a DPNet, ``changes`` touches a backbone key
                (growth keeps the backbone's weights), or the merged block is invalid.
        """
        if self.arch not in DPNET_ARCHS:
            raise ModelConfigError(f"{path}: growth needs a model of arch {' or '.join(DPNET_ARCHS)}, "
                                   f"got {self.arch!r}")
        if not isinstance(changes, Mapping):
            raise ModelConfigError(f"{path}: expected a mapping, got {changes!r}")
        for key in changes:
            if key not in GROW_KEYS:
                near = difflib.get_close_matches(str(key), GROW_KEYS, n=1, cutoff=0.8)
                hint = f" (did you mean {near[0]!r}?)" if near else ""
                raise ModelConfigError(f"{path}.{key}: not a branch key{hint}; growth keeps the backbone and its "
                                       f"weights, so only these keys may change: {list(GROW_KEYS)}")
        # errors name the grown block by ``path``: its keys are this block's with the changes over them
        return parse_model_config({**self.to_mapping(), **{k: _thaw(_freeze(v)) for k, v in changes.items()}}, path)

    # -- the read-only mapping view of the block -------------------------------------------------------
    def __getitem__(self, key: str) -> Any:
        for k, v in self.block.items:
            if k == key:
                return _thaw(v)
        raise KeyError(key)

    def __iter__(self) -> Iterator[str]:
        return iter([k for k, _ in self.block.items])

    def __len__(self) -> int:
        return len(self.block.items)

    def __eq__(self, other: object) -> bool:
        if isinstance(other, ModelConfig):
            return self.to_mapping() == other.to_mapping()
        if isinstance(other, Mapping):
            return self.to_mapping() == _thaw(_freeze(other))
        return NotImplemented

    def __hash__(self) -> int:
        return hash(self.block)

    def __repr__(self) -> str:
        return f"ModelConfig({self.to_mapping()!r})"


def parse_model_config(value: Union[Mapping[str, Any], ModelConfig], path: str = "model") -> ModelConfig:
    """Validate a ``model:`` block (found at key path ``path``) into a :class:`ModelConfig`.

    Raises:
        ModelConfigError: ``"<key path>: <problem>"`` for a missing or unknown ``arch``, an unknown key
            (with the closest valid one suggested) or a bad value.
    """
    if isinstance(value, ModelConfig):
        return value
    if not isinstance(value, Mapping) or "arch" not in value:
        raise ModelConfigError(f"{path}: expected a mapping with an 'arch' key")
    arch = value["arch"]
    if not isinstance(arch, str) or arch not in ARCHS:
        raise ModelConfigError(f"{path}.arch: unknown architecture {arch!r}; expected one of {available_archs()}")
    normalize = value.get("normalize_obs", False)
    if not isinstance(normalize, bool):
        raise ModelConfigError(f"{path}.normalize_obs: expected true or false, got {normalize!r}")
    clip = value.get("normalize_clip", 10.0)
    if isinstance(clip, bool) or not isinstance(clip, (int, float)) or not 0 < clip < math.inf:
        raise ModelConfigError(f"{path}.normalize_clip: expected a positive number, got {clip!r}")
    params = {k: v for k, v in value.items() if k != "arch" and k not in NORMALIZE_KEYS}
    spec = load_function(ARCHS[arch][0])(params, path)
    return ModelConfig(arch=str(arch), spec=spec, normalize_obs=normalize, normalize_clip=float(clip),
                       block=_freeze(dict(value)))
