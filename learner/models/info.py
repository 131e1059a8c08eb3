"""``dpnet model-info``: parameter count, FLOPs per forward pass and per-layer structure of a model.

The paper compares architectures at equal parameter count and FLOPs (about 9.5M, Sec. 4.3), so this
prints both for a ``model:`` block, and the same for the plain backbone of that block (span 0, no
gates) as the reference.

FLOPs are counted by ``torch.utils.flop_counter.FlopCounterMode`` for one sample (batch 1) of the
whole actor-critic forward (actor and critic trunks; a recurrent core's one step): it counts matrix multiplications and
convolutions as 2 FLOPs per multiply-add, and nothing for element-wise ops, pooling, embeddings or
activations. We print FLOPs and multiply-adds (MACs = FLOPs / 2); papers that say "FLOPs" often mean MACs.

Model YAML files may carry an ``example_spaces:`` block next to ``model:`` so the file is
self-describing::

    example_spaces:
      observation: {shape: [3, 84, 84], dtype: uint8}
      action: {discrete: 8}          # or {continuous: 12}
"""
from __future__ import annotations

import argparse
from typing import Any, Mapping, Sequence

import gymnasium as gym
import numpy as np
import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from learner.models.errors import ModelConfigError
from learner.models.obs_ranges import describe_obs
from learner.models.obs_select import ObsSelect


def count_params(module: nn.Module | None) -> int:
    """Number of parameters of ``module`` (0 for None)."""
    return 0 if module is None else sum(p.numel() for p in module.parameters())


def example_obs(obs_space: gym.spaces.Box, batch: int = 1) -> torch.Tensor:
    """A batch of valid observations (the space's low bound, clipped to the dtype) for counting."""
    low = np.broadcast_to(np.asarray(obs_space.low), obs_space.shape)
    low = np.where(np.isfinite(low), low, 0).astype(obs_space.dtype)
    return torch.as_tensor(np.repeat(low[None], batch, axis=0))


def forward_flops(model: nn.Module, obs_space: gym.spaces.Box) -> int:
    """FLOPs of one forward pass of ``model`` on one sample (2 per multiply-add)."""
    was_training = model.training
    model.eval()
    counter = FlopCounterMode(display=False)
    with torch.no_grad(), counter:
        if getattr(model, "recurrent", False):  # one step of the core from the zero state
            model.forward_sequence(example_obs(obs_space).unsqueeze(0))
        else:
            model(example_obs(obs_space))
    model.train(was_training)
    return int(counter.get_total_flops())


def plain_config(config: Mapping[str, Any]) -> dict[str, Any]:
    """The plain backbone of a DPNet block: the same block with span 0 and no backbone gates."""
    return {**dict(config), "span": 0, "backbone_gating": False}


def _fmt(n: int) -> str:
    return f"{n:,} ({n / 1e6:.3f}M)"


def _stack_lines(stack: Any) -> list[str]:
    shapes = stack.shapes
    lines = [f"  F_0 {list(shapes[0])}"]
    for i in range(1, stack.num_layers + 1):
        parts = [f"B_{i} {count_params(stack.backbone[i - 1]):,}"]
        if len(stack.backbone_gates):
            parts.append(f"G^b_{i} {count_params(stack.backbone_gates[i - 1]):,}")
        if len(stack.dilations):
            sd = f"S_{i - 1},0 {count_params(stack.dilations[i - 1]):,}"
            if len(stack.dilation_gates):
                sd += f" (+G^r {count_params(stack.dilation_gates[i - 1]):,})"
            parts.append(sd)
        for n in stack.incoming(i):
            key = f"{i - n}_{n}"
            sc = f"S_{i - n},{n} (from F_{i - n}) {count_params(stack.shortcuts[key]):,}"
            if key in stack.shortcut_gates:
                sc += f" (+G^r {count_params(stack.shortcut_gates[key]):,})"
            parts.append(sc)
        if len(stack.layer_gates):
            parts.append(f"H^r_{i} {count_params(stack.layer_gates[i - 1]):,}")
        lines.append(f"  F_{i} {list(shapes[i])}: " + ", ".join(parts))
    return lines


def _groups(trunk: nn.Module) -> dict[str, int]:
    stack = trunk.stack  # type: ignore[attr-defined]
    return {
        "input/encoders": count_params(getattr(trunk, "encoders", None)) + count_params(getattr(trunk, "input", None)),
        "backbone": count_params(stack.backbone) + count_params(getattr(trunk, "tail", None)),
        "processing": count_params(stack.dilations) + count_params(stack.shortcuts),
        "gates": sum(count_params(m) for m in (stack.backbone_gates, stack.dilation_gates,
                                               stack.shortcut_gates, stack.layer_gates)),
    }


def _glyph_map_input(trunk: nn.Module) -> Any:
    """The trunk's ``GlyphMapInput`` (DPNet: ``input``, plain: ``adapter``), or None."""
    adapter = getattr(trunk, "input", None) if hasattr(trunk, "input") else getattr(trunk, "adapter", None)
    return adapter if getattr(adapter, "layout", None) is not None else None


def _glyph_map_lines(trunk: nn.Module) -> list[str]:
    """Per-part parameters of a trunk on a ``glyph-map`` observation, naming where DPNet's branches are."""
    adapter = _glyph_map_input(trunk)
    stack = getattr(trunk, "stack", None)
    if stack is not None:
        branches = count_params(stack) - count_params(stack.backbone)
        where = (f"map trunk (branched: DPNet's shortcuts, self-dilation and gates live here) "
                 f"{count_params(stack):,} (backbone {count_params(stack.backbone):,}, branches and gates "
                 f"{branches:,})")
        tail = count_params(getattr(trunk, "tail", None))
    else:
        where = f"map trunk (plain convs) {count_params(getattr(trunk, 'convs', None)):,}"
        tail = count_params(getattr(trunk, "mlp", None))
    layout = adapter.layout  # type: ignore[union-attr]
    return [f"glyph-map input: map {list(layout.map)} + crop {list(layout.crop)} + blstats {layout.blstats}; "
            f"per trunk: {where}, crop encoder {count_params(adapter.crop_encoder):,}, blstats encoder "
            f"{count_params(adapter.blstats_encoder):,}, embedding (map and crop) {count_params(adapter.embed):,}, "
            f"merged MLP {tail:,}"]


def describe(config: Mapping[str, Any], obs_space: gym.spaces.Box, action_space: gym.Space) -> str:
    """Text report of the model ``config`` builds: parameters, FLOPs per forward, per-layer structure."""
    from learner.models import build_model

    model = build_model(config, obs_space, action_space)
    lines = [f"arch {config['arch']}: obs {tuple(obs_space.shape)} {np.dtype(obs_space.dtype).name}, "
             f"{model.head} head with {model.num_actions} actions"]
    flops = forward_flops(model, obs_space)
    lines.append(f"parameters: {_fmt(count_params(model))}")
    lines.append(f"FLOPs per forward (1 sample, actor + critic): {_fmt(flops)}; multiply-adds {_fmt(flops // 2)}")
    actor, critic = getattr(model, "actor_trunk", None), getattr(model, "critic_trunk", None)
    lines += _input_lines(model, obs_space)
    if actor is not None and _glyph_map_input(actor) is not None:
        lines += _glyph_map_lines(actor)
    lines += _core_lines(model)
    if actor is not None and hasattr(actor, "stack"):
        heads = (count_params(model) - count_params(actor) - count_params(critic)
                 - count_params(getattr(model, "actor_core", None)) - count_params(getattr(model, "critic_core", None)))
        lines.append(f"  actor trunk {count_params(actor):,}, critic trunk "
                     f"{'shared' if critic is None else f'{count_params(critic):,}'}, heads {heads:,}")
        same_inputs = critic is None or critic.stack.shapes[0] == actor.stack.shapes[0]
        groups = (("per trunk", actor),) if same_inputs else (("actor trunk", actor), ("critic trunk", critic))
        for name, trunk in groups:
            lines.append(f"  {name}: " + ", ".join(f"{k} {v:,}" for k, v in _groups(trunk).items()))
        plain = build_model(plain_config(config), obs_space, action_space)
        lines.append(f"plain backbone (span 0, no gates): parameters {_fmt(count_params(plain))}, "
                     f"FLOPs {_fmt(forward_flops(plain, obs_space))}")
        lines.append(f"structure of {'one trunk' if same_inputs else 'the actor trunk'} (parameters per module; "
                     "F_i shapes without batch):")
        lines += _stack_lines(actor.stack)
        if not same_inputs:
            lines.append(f"  critic trunk: F_0 {list(critic.stack.shapes[0])} (it reads other inputs), so B_1 and "
                         "the branches from F_0 are wider; the rest as above")
        tail = getattr(actor, "tail", None)
        if tail is not None:
            lines.append(f"  tail {[m.out_features for m in tail if isinstance(m, nn.Linear)]}: {count_params(tail):,}")
        lines.append(f"  heads: policy {model.policy_head.in_features}->{model.num_actions}, value "
                     f"{model.value_head.in_features}->1")
    return "\n".join(lines)


def _trunk_reads(model: nn.Module, role: str, obs_space: gym.spaces.Box) -> str:
    """What the ``role`` (actor, critic) trunk of ``model`` reads: its ``actor_obs`` / ``critic_obs``."""
    select = getattr(model, f"{role}_select", None)  # DPNet: before the trunk; plain MLP: inside it
    if select is None:
        trunk = getattr(model, f"{role}_trunk")
        select = next((m for m in trunk.modules() if isinstance(m, ObsSelect)), None)
    if select is not None:
        return describe_obs(select.ranges)
    shape = tuple(obs_space.shape)
    return describe_obs(None, shape[0]) if len(shape) == 1 else f"the whole {list(shape)} observation"


def _input_lines(model: nn.Module, obs_space: gym.spaces.Box) -> list[str]:
    """Which observation values each trunk reads (``model.actor_obs`` / ``critic_obs``)."""
    inner = getattr(model, "inner", model)  # observation normalisation wraps the network
    if getattr(inner, "actor_trunk", None) is None:
        return []
    actor = _trunk_reads(inner, "actor", obs_space)
    if getattr(inner, "critic_trunk", None) is None:
        return [f"inputs: one shared trunk reads {actor}"]
    return [f"inputs: actor trunk reads {actor}; critic trunk reads {_trunk_reads(inner, 'critic', obs_space)}"]


def _core_lines(model: nn.Module) -> list[str]:
    """The recurrent core(s) of ``model`` (``model.core``) and their parameters."""
    inner = getattr(model, "inner", model)  # observation normalisation wraps the network
    actor, critic = getattr(inner, "actor_core", None), getattr(inner, "critic_core", None)
    if actor is None:
        return ["core: none (feed-forward)"]
    per = "one per trunk (actor, critic)" if critic is not None else "one, shared by both heads"
    parts = f"actor {count_params(actor):,}" + (f", critic {count_params(critic):,}" if critic is not None else "")
    shapes = ", ".join(f"{k} {list(v)}" for k, v in model.core_shapes().items())  # type: ignore[operator]
    return [f"core: lstm {actor.in_dim}->{actor.hidden}, {per}: parameters {parts}; state per env: {shapes}"]


def spaces_from_spec(spec: Mapping[str, Any]) -> tuple[gym.spaces.Box, gym.Space]:
    """Observation and action spaces from an ``example_spaces:`` mapping (see the module docstring)."""
    try:
        obs, act = spec["observation"], spec["action"]
        shape, dtype = tuple(int(s) for s in obs["shape"]), np.dtype(obs.get("dtype", "float32"))
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelConfigError(f"example_spaces: expected observation {{shape, dtype}} and action, got {spec!r}") from exc
    if np.issubdtype(dtype, np.integer):
        info = np.iinfo(dtype)
        high = 5976 if dtype != np.uint8 else info.max
        obs_space = gym.spaces.Box(0, high, shape, dtype)
    else:
        obs_space = gym.spaces.Box(-np.inf, np.inf, shape, dtype)
    if "discrete" in act:
        return obs_space, gym.spaces.Discrete(int(act["discrete"]))
    if "continuous" in act:
        n = int(act["continuous"])
        return obs_space, gym.spaces.Box(-1.0, 1.0, (n,), np.float32)
    raise ModelConfigError(f"example_spaces.action: expected {{discrete: A}} or {{continuous: A}}, got {act!r}")


def model_info_main(argv: Sequence[str] | None = None) -> str:
    """``dpnet model-info CONFIG [--obs-shape ...] [--obs-dtype ...] [--discrete A | --continuous A]``.

    Reads ``model:`` (and ``example_spaces:`` unless the flags give the spaces) from the YAML file and
    returns the report text for the CLI to print.
    """
    import yaml

    parser = argparse.ArgumentParser(prog="dpnet model-info", description=__doc__.splitlines()[0])
    parser.add_argument("config", help="YAML file with a top-level model: block")
    parser.add_argument("--obs-shape", type=lambda s: [int(v) for v in s.split(",")], help="e.g. 3,84,84")
    parser.add_argument("--obs-dtype", default=None, help="uint8 (pixels), int16 (glyph ids) or float32")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--discrete", type=int, help="number of actions of a categorical head")
    group.add_argument("--continuous", type=int, help="action dimension of a Gaussian head")
    args = parser.parse_args(argv)
    with open(args.config, encoding="utf-8") as fh:
        doc = yaml.safe_load(fh) or {}
    if not isinstance(doc, Mapping) or not isinstance(doc.get("model"), Mapping):
        raise ModelConfigError(f"{args.config}: expected a top-level 'model:' mapping")
    spec = dict(doc.get("example_spaces") or {})
    obs = dict(spec.get("observation") or {})
    if args.obs_shape:
        obs["shape"] = args.obs_shape
    if args.obs_dtype:
        obs["dtype"] = args.obs_dtype
    spec["observation"] = obs
    if args.discrete is not None:
        spec["action"] = {"discrete": args.discrete}
    elif args.continuous is not None:
        spec["action"] = {"continuous": args.continuous}
    obs_space, action_space = spaces_from_spec(spec)
    return f"{args.config}\n" + describe(doc["model"], obs_space, action_space)
