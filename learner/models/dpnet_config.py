"""The ``model:`` keys of DPNet-MLP and DPNet-CNN, validated into frozen dataclasses.

Every error names the key path and what was expected (``model.gating: expected 'full' or 'light',
got 'x'``); config loading runs these parsers (``learner.models.parse_model_config``), so a bad YAML block
fails at load, not at run start.

Keys shared by both architectures (defaults in brackets):
    gating ['full']            'full' (eq. 2-4: a gate per branch) or 'light' (eq. 8-10: one gate per layer).
    span [2]                   N, the number of shortcut branches into each feature; 0 removes every branch
                               (shortcuts and self-dilation), leaving the plain backbone.
    shortcuts [true]           include the shortcut branches S_{i-n,n}, n = 1..N.
    self_dilation [true]       include the self-dilation branches S_{i-1,0}.
    backbone_gating [true]     include the backbone gates G^b_i (Table 2 "B-Gating").
    branch_gating [true]       include the branch gates G^r (full) or H^r (light) (Table 2 "A-Gating").
    proc_layers [3 MLP, 2 CNN] layers (linear or conv) of a processing module S.
    proc_hidden [null]         hidden width of processing modules; null = the target feature's width/channels.
    gate_layers [2]            linear layers of a gating module (the last one followed by a sigmoid).
    gate_hidden [64 MLP, 32 CNN] hidden width of gates: one int, or one int per branched layer (the gates
                               whose output modulates feature F_i use entry i-1).
    init.proc_scale [0.01]     the last layer of every processing module starts at this multiple of
                               PyTorch's default init (bias 0), so branch outputs start near zero.
    init.gate_scale [0.01]     the same for the last layer of every gate, so gates start near their bias.
    init.backbone_gate [0.99]  initial output of backbone gates (the last bias is its logit).
    init.branch_gate [0.01]    initial output of branch gates.
    init.backbone ['kaiming']  the backbone path's weights (backbone layers, encoders, the CNN's MLP tail):
                               'kaiming' (He normal, zero bias: keeps the signal through 6+ layers) or
                               'default' (PyTorch's init, as the plain baselines use).
    activation ['relu']        relu, elu, tanh or silu, used in every hidden layer.
    shared_trunk [false]       one trunk with policy and value heads instead of two identical networks.
    init_log_std [0.0]         initial state-independent log-std of a Gaussian head.
    policy_head_gain [default] orthogonal init gain of the policy head (zero bias); null: PyTorch's
                               init; default: 0.01 for a Gaussian head, PyTorch's init for a categorical.
    value_head_gain [default]  the same for the value head; default: 0 (zeros) for a Gaussian head.
    core [{kind: none}]        {kind: lstm, hidden: H}: an LSTM per trunk between its feature and the heads
                               (learner.models.core); growth keeps it (not a branch key).

dpnet-mlp only:
    hidden [[256, 256]]        widths of the branched policy-block layers F_1..F_L.
    encoders [none]            list of {name, start, size, hidden: [...], out?}: an MLP per slice
                               [start, start+size) of the vector a trunk reads (the observation, or what
                               actor_obs / critic_obs select); the codes and the unencoded rest form F_0.
                               Both trunks take the same encoders, so every slice must fit both inputs.
    actor_obs [null]           the observation values the policy trunk reads: null (all), N (the first N)
                               or a list of non-overlapping [start, end) ranges, in order (as the plain
                               mlp; learner.models.obs_ranges). Needs shared_trunk: false.
    critic_obs [null]          the same for the critic trunk: an asymmetric critic reads privileged values
                               the policy does not (the quadruped's privileged_obs: actor_obs [[0, 921]],
                               critic_obs [[0, 936]]). Growth keeps both (not branch keys).

dpnet-cnn only:
    channels [[32, 32, 32]]    output channels of each branched CNN block F_1..F_L.
    block_convs [2]            'same'-padded convolutions per block, each followed by the activation.
    kernel [3]                 convolution kernel size (odd).
    pool [null]                [kernel, stride] of a max-pool after the first convolution of block 1.
    hidden [[512]]             widths of the unbranched MLP after the flattened F_L.
    embedding_dim [16]         glyph embedding size (integer [H, W] observations only).
    num_embeddings [5977]      glyph vocabulary size (nle's MAX_GLYPH + 1).
    glyph_map [null]           the encoders of a ``glyph-map`` observation (learner.models.glyph_map): the
                               branched blocks run on the full map; crop and blstats have plain encoders.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from learner.models.errors import ModelConfigError
from learner.models.keys import KeyReader
from learner.models.obs_ranges import ObsRanges, check_obs_trunks, obs_size, parse_obs_ranges
from learner.models.settings import NO_CORE, CoreConfig, GlyphMapConfig, check_head_gain, parse_glyph_map, read_core

__all__ = ["KeyReader"]  # re-exported: it lived here before learner.models.keys

GATINGS = ("full", "light")
ACTIVATIONS = ("relu", "elu", "tanh", "silu")


@dataclass(frozen=True)
class InitConfig:
    """Initial scales (Sec. 3.2: processing outputs near 0, backbone gates near 1, branch gates near 0)."""

    proc_scale: float = 0.01
    gate_scale: float = 0.01
    backbone_gate: float = 0.99
    branch_gate: float = 0.01
    backbone: str = "kaiming"


@dataclass(frozen=True)
class BranchConfig:
    """Which auxiliary branches and gates a DPNet stack has, and their sizes (see the module docstring)."""

    gating: str = "full"
    span: int = 2
    shortcuts: bool = True
    self_dilation: bool = True
    backbone_gating: bool = True
    branch_gating: bool = True
    proc_layers: int = 3
    proc_hidden: int | None = None
    gate_layers: int = 2
    gate_hidden: tuple[int, ...] = (64,)
    init: InitConfig = InitConfig()

    @property
    def has_shortcuts(self) -> bool:
        """Shortcut branches exist (span > 0 and the switch is on)."""
        return self.span > 0 and self.shortcuts

    @property
    def has_self_dilation(self) -> bool:
        """Self-dilation branches exist (span > 0 and the switch is on)."""
        return self.span > 0 and self.self_dilation

    def gate_width(self, target: int) -> int:
        """Hidden width of the gates that modulate feature ``F_target`` (1-based)."""
        if len(self.gate_hidden) == 1:
            return self.gate_hidden[0]
        return self.gate_hidden[target - 1]


def read_init(value: Any, path: str) -> InitConfig:
    """Parse the ``init:`` sub-mapping."""
    reader = KeyReader(value if value is not None else {}, path)
    reader.used.discard("arch")
    d = InitConfig()
    positive = (lambda x: x >= 0.0, "a number >= 0")
    unit = (lambda x: 0.0 < x < 1.0, "a number strictly between 0 and 1")
    out = InitConfig(
        proc_scale=reader.number("proc_scale", d.proc_scale, *positive),
        gate_scale=reader.number("gate_scale", d.gate_scale, *positive),
        backbone_gate=reader.number("backbone_gate", d.backbone_gate, *unit),
        branch_gate=reader.number("branch_gate", d.branch_gate, *unit),
        backbone=reader.choice("backbone", d.backbone, ("kaiming", "default")),
    )
    reader.finish()
    return out


def read_branches(reader: KeyReader, num_layers: int, proc_layers: int, gate_hidden: int) -> BranchConfig:
    """Parse the keys shared by both DPNet architectures; ``num_layers`` is the number of branched layers."""
    cfg = BranchConfig(
        gating=reader.choice("gating", "full", GATINGS),
        span=reader.integer("span", 2, minimum=0),  # type: ignore[arg-type]
        shortcuts=reader.boolean("shortcuts", True),
        self_dilation=reader.boolean("self_dilation", True),
        backbone_gating=reader.boolean("backbone_gating", True),
        branch_gating=reader.boolean("branch_gating", True),
        proc_layers=reader.integer("proc_layers", proc_layers, minimum=1),  # type: ignore[arg-type]
        proc_hidden=reader.integer("proc_hidden", None, minimum=1),
        gate_layers=reader.integer("gate_layers", 2, minimum=1),  # type: ignore[arg-type]
        gate_hidden=reader.int_list("gate_hidden", [gate_hidden], allow_int=True),
        init=read_init(reader.raw("init", None), reader.key("init")),
    )
    if len(cfg.gate_hidden) not in (1, num_layers):
        raise ModelConfigError(f"{reader.key('gate_hidden')}: expected one integer or {num_layers} "
                               f"(one per branched layer), got {list(cfg.gate_hidden)}")
    return cfg


@dataclass(frozen=True)
class EncoderConfig:
    """An MLP that encodes the slice ``obs[start:start+size]`` (Appendix B: scandots, past joints)."""

    name: str
    start: int
    size: int
    hidden: tuple[int, ...]
    out: int | None = None

    @property
    def out_dim(self) -> int:
        """Width of the encoding."""
        return self.out if self.out is not None else self.hidden[-1]


def read_encoders(value: Any, path: str) -> tuple[EncoderConfig, ...]:
    """Parse ``encoders:`` (a list of {name, start, size, hidden, out?}); slices must not overlap."""
    if value is None:
        return ()
    if not isinstance(value, (list, tuple)):
        raise ModelConfigError(f"{path}: expected a list of encoders, got {value!r}")
    out: list[EncoderConfig] = []
    for k, item in enumerate(value):
        r = KeyReader(item, f"{path}[{k}]")
        r.used.discard("arch")
        for key in ("name", "start", "size", "hidden"):
            if key not in item:
                raise ModelConfigError(f"{r.key(key)}: required key missing")
        name = r.raw("name", None)
        if not isinstance(name, str) or not name:
            raise ModelConfigError(f"{r.key('name')}: expected a non-empty string, got {name!r}")
        out.append(EncoderConfig(name=name, start=int(r.integer("start", 0, minimum=0)),  # type: ignore[arg-type]
                                 size=int(r.integer("size", 1, minimum=1)),  # type: ignore[arg-type]
                                 hidden=r.int_list("hidden", []), out=r.integer("out", None, minimum=1)))
        r.finish()
    spans = sorted((e.start, e.start + e.size, e.name) for e in out)
    for (a0, a1, an), (b0, _, bn) in zip(spans, spans[1:]):
        if b0 < a1:
            raise ModelConfigError(f"{path}: encoders {an!r} and {bn!r} overlap ([{a0},{a1}) and [{b0},...))")
    return tuple(out)


@dataclass(frozen=True)
class MLPConfig:
    """DPNet-MLP: optional slice encoders, then a branched MLP policy block (Appendix B)."""

    hidden: tuple[int, ...]
    encoders: tuple[EncoderConfig, ...]
    activation: str
    shared_trunk: bool
    init_log_std: float
    policy_head_gain: float | str | None
    value_head_gain: float | str | None
    branches: BranchConfig
    core: CoreConfig = NO_CORE
    actor_obs: ObsRanges = None  # the values each trunk reads (None: all); learner.models.obs_ranges
    critic_obs: ObsRanges = None


@dataclass(frozen=True)
class CNNConfig:
    """DPNet-CNN: input adapter, branched CNN blocks, an unbranched MLP tail (Appendix D, Fig. S5)."""

    embedding_dim: int
    num_embeddings: int
    channels: tuple[int, ...]
    block_convs: int
    kernel: int
    pool: tuple[int, int] | None
    hidden: tuple[int, ...]
    activation: str
    shared_trunk: bool
    init_log_std: float
    policy_head_gain: float | str | None
    value_head_gain: float | str | None
    branches: BranchConfig
    core: CoreConfig = NO_CORE
    glyph_map: GlyphMapConfig | None = None


def _common(reader: KeyReader) -> dict[str, Any]:
    return {
        "activation": reader.choice("activation", "relu", ACTIVATIONS),
        "shared_trunk": reader.boolean("shared_trunk", False),
        "init_log_std": reader.number("init_log_std", 0.0, math.isfinite, "a finite number"),
        "policy_head_gain": _head_gain(reader, "policy_head_gain"),
        "value_head_gain": _head_gain(reader, "value_head_gain"),
        "core": read_core(reader),
    }


def _head_gain(reader: KeyReader, key: str) -> float | str | None:
    """A head's init gain (see ``learner.models.base.check_head_gain``)."""
    return check_head_gain(reader.raw(key, "default"), reader.key(key))


def parse_mlp(params: Mapping[str, Any], path: str = "model") -> MLPConfig:
    """Validate a ``dpnet-mlp`` block found at key path ``path`` (named in errors)."""
    r = KeyReader(params, path)
    hidden = r.int_list("hidden", [256, 256])
    cfg = MLPConfig(hidden=hidden, encoders=read_encoders(r.raw("encoders", None), r.key("encoders")),
                    branches=read_branches(r, len(hidden), proc_layers=3, gate_hidden=64),
                    actor_obs=parse_obs_ranges(r.raw("actor_obs", None), r.key("actor_obs")),
                    critic_obs=parse_obs_ranges(r.raw("critic_obs", None), r.key("critic_obs")), **_common(r))
    r.finish()
    check_obs_trunks(cfg.actor_obs, cfg.critic_obs, cfg.shared_trunk, path)
    for key in ("actor_obs", "critic_obs"):
        ranges = getattr(cfg, key)
        if ranges is not None:  # otherwise the observation size is known at build only (SliceEncoders)
            check_encoders_fit(cfg.encoders, obs_size(ranges, 0), f"{path}.{key}", path)
    return cfg


def check_encoders_fit(encoders: tuple[EncoderConfig, ...], size: int, reads: str, path: str = "model") -> None:
    """Raise unless every encoder slice lies inside the ``size`` values a trunk reads (``reads``: what
    selects them, named in the error)."""
    for k, enc in enumerate(encoders):
        if enc.start + enc.size > size:
            raise ModelConfigError(f"{path}.encoders[{k}]: slice [{enc.start}, {enc.start + enc.size}) of "
                                   f"{enc.name!r} does not fit the {size} values {reads} selects (encoder "
                                   "slices index into each trunk's selected vector)")


def parse_cnn(params: Mapping[str, Any], num_glyphs: int, path: str = "model") -> CNNConfig:
    """Validate a ``dpnet-cnn`` block found at key path ``path`` (``num_glyphs``: the default vocabulary)."""
    r = KeyReader(params, path)
    channels = r.int_list("channels", [32, 32, 32])
    pool = r.raw("pool", None)
    if pool is not None and not (isinstance(pool, (list, tuple)) and len(pool) == 2
                                 and all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in pool)):
        raise ModelConfigError(f"{r.key('pool')}: expected null or [kernel, stride], got {pool!r}")
    kernel = r.integer("kernel", 3, minimum=1)
    if kernel % 2 == 0:  # type: ignore[operator]
        raise ModelConfigError(f"{r.key('kernel')}: expected an odd kernel size ('same' padding), got {kernel}")
    cfg = CNNConfig(
        embedding_dim=r.integer("embedding_dim", 16, minimum=1),  # type: ignore[arg-type]
        num_embeddings=r.integer("num_embeddings", num_glyphs, minimum=1),  # type: ignore[arg-type]
        channels=channels,
        block_convs=r.integer("block_convs", 2, minimum=1),  # type: ignore[arg-type]
        kernel=kernel,  # type: ignore[arg-type]
        pool=None if pool is None else (int(pool[0]), int(pool[1])),
        hidden=r.int_list("hidden", [512], allow_empty=True),
        branches=read_branches(r, len(channels), proc_layers=2, gate_hidden=32),
        glyph_map=parse_glyph_map(r.raw("glyph_map", None), r.key("glyph_map")),
        **_common(r),
    )
    r.finish()
    return cfg
