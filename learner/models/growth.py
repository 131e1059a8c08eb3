"""Growth: turn a trained plain backbone into a DPNet with the same backbone weights.

The paper trains a plain MLP in the first stage and adds the auxiliary branches at the start of the
second (Sec. 4, Appendix B). Here a plain network is a DPNet config with ``span: 0`` and
``backbone_gating: false`` (exactly a plain MLP or CNN); :func:`grow_dpnet` builds the grown config
and copies every tensor the two networks share (encoders, input embedding, backbone layers, MLP tail,
heads, log-std), leaving the new branches and gates at their initialisation. What each trunk reads
(``actor_obs`` / ``critic_obs``, e.g. an asymmetric critic's privileged values) carries over unchanged:
a growth that changes it is refused.

Why the outputs barely move: at init the new backbone gates multiply each branched feature by about
``g_b = init.backbone_gate``, and every branch adds a processing output of about ``s = init.proc_scale``
times its default size, gated by about ``g_r = init.branch_gate`` (the lightweight self-dilation branch
of eq. 8 is ungated, so it adds about ``s``). In the limit (``s = init.gate_scale = 0``, ``g_b -> 1``) the
grown network computes exactly the plain one. The bound we claim, computed by
:func:`growth_deviation_bound` and checked by ``tests/learner/test_growth.py`` on random networks of two
weight scales, both gating variants, MLP and CNN::

    max |y_grown - y_plain| <= 2 * ((1 - g_b^L) + L * beta) * max |y_plain|    (per output, over a batch)
    beta = s * (a_0 + k * a_r)      k = min(N, L), the most shortcuts into one layer

with ``a_0`` the self-dilation gate (g_r when gated, 1 when not, 0 without self-dilation), ``a_r`` the
shortcut gate (g_r, or 1 without branch gating) and L the number of branched layers. The bracket is
the first-order change; the factor 2 covers the layers' biases and activations, which keep a gate-scaled
input from scaling the output exactly, and the size of default-initialised processing outputs (at most
about their input's). It is a first-order estimate with a margin, not a worst case: very large weights
amplify the change further. Defaults (g_b = 0.99, g_r = s = 0.01), L = 5, N = 3: 0.20 for the
lightweight variant (half of it the ungated self-dilation), 0.10 for the full one; measured deviations
reach about half of it. Move ``init.backbone_gate`` towards 1 and ``init.proc_scale`` towards 0 for a
tighter match (at the price of slower-starting gates and branches).

The caller rebuilds the optimizer: the grown model's parameters are new tensors.
"""
from __future__ import annotations

from typing import Any, Mapping

import torch

from learner.models.dpnet_model import DPNetActorCritic
from learner.models.errors import ModelConfigError
from learner.models.obs_ranges import OBS_KEYS, parse_obs_ranges

# Submodules of a DPNet stack that growth may add (everything else must come from the plain network).
BRANCH_PARTS = ("backbone_gates", "dilations", "dilation_gates", "shortcuts", "shortcut_gates", "layer_gates")


def is_branch_key(name: str) -> bool:
    """Whether state-dict key ``name`` belongs to an auxiliary branch or gate of a DPNet stack."""
    parts = name.split(".")
    return any(parts[k] == "stack" and parts[k + 1] in BRANCH_PARTS for k in range(len(parts) - 1))


def grow_dpnet(plain_model: DPNetActorCritic, grown_config: Mapping[str, Any]) -> DPNetActorCritic:
    """A DPNet built from ``plain_model.config`` updated with ``grown_config``, carrying the plain weights.

    Args:
        plain_model: a DPNet actor-critic (normally ``span: 0, backbone_gating: false``) built by
            ``build_model``; it is not modified.
        grown_config: keys of the grown ``model:`` block (a full block or only the changed keys, e.g.
            ``{span: 3, gating: light, backbone_gating: true}``). The backbone keys must not change.

    Raises:
        ModelConfigError: if the grown network's backbone, encoders or heads differ in shape from the
            plain network's, or the architecture changes.
    """
    # Imported here: learner.models imports this package's builders lazily.
    from learner.models import build_model

    if not isinstance(plain_model, DPNetActorCritic):
        raise ModelConfigError(f"grow: expected a dpnet-mlp or dpnet-cnn model, got {type(plain_model).__name__}")
    merged = {**plain_model.config, **dict(grown_config)}
    if merged["arch"] != plain_model.config["arch"]:
        raise ModelConfigError(f"grow.arch: cannot grow {plain_model.config['arch']!r} into {merged['arch']!r}")
    for key in OBS_KEYS:  # what each trunk reads carries over: the copied first layers depend on it
        before, after = (parse_obs_ranges(c.get(key), f"grow.{key}") for c in (plain_model.config, merged))
        if before != after:
            raise ModelConfigError(f"grow.{key}: growth keeps what each trunk reads; the plain network has "
                                   f"{plain_model.config.get(key)!r}, the grown config {merged.get(key)!r}")
    grown = build_model(merged, plain_model.obs_space, plain_model.action_space)
    assert isinstance(grown, DPNetActorCritic)
    src, dst = plain_model.state_dict(), grown.state_dict()
    for key, value in src.items():
        if key not in dst:
            raise ModelConfigError(f"grow: the grown network has no {key!r} (did the config drop a part of it?)")
        if dst[key].shape != value.shape:
            raise ModelConfigError(f"grow: {key!r} has shape {tuple(value.shape)} in the plain network but "
                                   f"{tuple(dst[key].shape)} in the grown one; keep the backbone keys unchanged")
    new = [k for k in dst if k not in src and not is_branch_key(k)]
    if new:
        raise ModelConfigError(f"grow: the grown network adds non-branch tensors {new[:3]}; only branches may be added")
    with torch.no_grad():
        grown.load_state_dict({**dst, **src})
    return grown.train(plain_model.training)


def growth_deviation_bound(grown: DPNetActorCritic) -> float:
    """The relative output change at growth claimed in the module docstring, for ``grown``'s config."""
    stack = grown.actor_trunk.stack  # type: ignore[union-attr]
    cfg = stack.cfg
    init, L = cfg.init, stack.num_layers
    g_b = init.backbone_gate if cfg.backbone_gating else 1.0
    a_0 = 0.0
    if cfg.has_self_dilation:
        a_0 = init.branch_gate if (cfg.branch_gating and cfg.gating == "full") else 1.0
    a_r = init.branch_gate if cfg.branch_gating else 1.0
    k = min(cfg.span, L) if cfg.has_shortcuts else 0
    beta = init.proc_scale * (a_0 + k * a_r)
    return 2.0 * ((1.0 - g_b ** L) + L * beta)
