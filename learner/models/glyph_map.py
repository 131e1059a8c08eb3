"""The ``glyph-map`` observation on the model side: its layout, its ``glyph_map:`` keys and its encoders.

The layout of the MiniHack/NLE baseline model's input (``actors.envs.observations``, preset
``glyph-map``) as one flat integer vector, in this order (row-major parts)::

    map      H x W glyph ids (21 x 79)            -> the arch's conv trunk (plain convs, or the DPNet stack)
    crop     h x w glyph ids (9 x 9)              -> the crop encoder: valid 3x3 convs, flattened
    blstats  B fixed-point values (27, 1.0=8192)  -> /8192 -> the blstats MLP

One embedding table (``embedding_dim``) serves the map and the crop, as in NLE's ``NetHackNet``. The
map feature goes through the arch's convolutions (optionally max-pooled by ``map_pool``), is flattened
and concatenated with the crop code and the blstats code; the arch's ``hidden`` MLP runs on that.
``learner.models`` may not import ``actors``, so the sizes are repeated here (``map``, ``crop``,
``blstats`` keys, defaulting to the preset's); a flat integer observation of another length is a
config error naming the expected one. The tests check these defaults against the preset's constants.

Keys of the ``glyph_map:`` sub-block of ``cnn`` and ``dpnet-cnn`` (defaults in brackets):
    map [[21, 79]], crop [[9, 9]], blstats [27]   the layout (must add up to the observation's length).
    crop_channels [[16, 16]]   output channels of the crop encoder's valid 3x3 convolutions (9x9 -> 5x5).
    crop_out [null]            a last 1x1 convolution of the crop encoder to this many channels (null: none).
    blstats_hidden [[32, 32]]  widths of the blstats MLP (activation after each layer).
    map_pool [null]            [kernel, stride] of a max-pool on the map trunk's output before the flatten.
    map_input_pool [null]      [kernel, stride] of a max-pool on the embedded map before the trunk: the map
                               trunk then runs on a coarser grid (e.g. [3, 3]: 21x79 -> 7x26, 9x fewer
                               positions), which is what makes the map affordable on a CPU.
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from learner.models.errors import ModelConfigError
# the glyph_map block's parsing is torch-free (config loading needs it); re-exported here, its old home
from learner.models.settings import (BLSTATS_ONE, BLSTATS_SIZE, CROP_SHAPE, MAP_SHAPE, GlyphMapConfig,  # noqa: F401
                                     parse_glyph_map)

def glyph_map_layout(obs_space: gym.spaces.Box, cfg: GlyphMapConfig | None, arch: str) -> GlyphMapConfig | None:
    """The glyph-map layout of ``obs_space`` (a flat integer vector), or None for any other observation.

    Raises:
        ModelConfigError: a ``glyph_map:`` block with a non-glyph-map observation, or a flat integer
            observation whose length is not the layout's.
    """
    dtype, shape = np.dtype(obs_space.dtype), tuple(obs_space.shape)
    flat_ids = len(shape) == 1 and np.issubdtype(dtype, np.integer) and dtype != np.uint8
    if not flat_ids:
        if cfg is not None:
            raise ModelConfigError(f"model.glyph_map: {arch} got a glyph_map block but the observation {shape} "
                                   f"{dtype.name} is not a flat glyph-map vector (env.observation: glyph-map)")
        return None
    layout = cfg if cfg is not None else GlyphMapConfig()
    if shape[0] != layout.size:
        raise ModelConfigError(f"model.glyph_map: a flat integer observation of {shape[0]} values is not the "
                               f"glyph-map layout map {list(layout.map)} + crop {list(layout.crop)} + blstats "
                               f"{layout.blstats} = {layout.size} values")
    return layout


class GlyphMapInput(nn.Module):
    """Packed glyph-map observation -> (embedded map ``[N, E, H, W]``, side code ``[N, side_dim]``).

    The side code is the crop encoder's flattened output followed by the blstats MLP's. ``out_shape``
    is the map feature's shape (what the arch's conv trunk reads), like ``ObservationInput.out_shape``.
    """

    def __init__(self, layout: GlyphMapConfig, embedding_dim: int, num_embeddings: int,
                 activation: type[nn.Module]) -> None:
        super().__init__()
        self.layout = layout
        (h, w), (ch, cw) = layout.map, layout.crop
        self.map_end, self.crop_end = h * w, h * w + ch * cw
        self.embed = nn.Embedding(num_embeddings, embedding_dim)
        pre = layout.map_input_pool
        self.pre_pool: nn.Module = nn.Identity() if pre is None else nn.MaxPool2d(pre[0], pre[1])
        ph, pw = (h, w) if pre is None else ((h - pre[0]) // pre[1] + 1, (w - pre[0]) // pre[1] + 1)
        if ph < 1 or pw < 1:
            raise ModelConfigError(f"model.glyph_map.map_input_pool: {list(pre)} leaves nothing of the "
                                   f"{list(layout.map)} map")
        self.out_shape = (embedding_dim, ph, pw)
        crop: list[nn.Module] = []
        c = embedding_dim
        for out in layout.crop_channels:
            crop += [nn.Conv2d(c, out, 3), activation()]
            c = out
        if layout.crop_out is not None:
            crop += [nn.Conv2d(c, layout.crop_out, 1), activation()]
            c = layout.crop_out
        crop.append(nn.Flatten())
        self.crop_encoder = nn.Sequential(*crop)
        self.crop_dim = c * (ch - 2 * len(layout.crop_channels)) * (cw - 2 * len(layout.crop_channels))
        bl: list[nn.Module] = []
        d = layout.blstats
        for width in layout.blstats_hidden:
            bl += [nn.Linear(d, width), activation()]
            d = width
        self.blstats_encoder = nn.Sequential(*bl)
        self.blstats_dim = d
        self.side_dim = self.crop_dim + self.blstats_dim

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The embedded map (NCHW) and the side code of a batch ``[N, size]``."""
        n = obs.shape[0]
        (h, w), (ch, cw) = self.layout.map, self.layout.crop
        emb = self.embed(obs[:, :self.crop_end].long())  # [N, H*W + h*w, E]: one lookup for map and crop
        grid = self.pre_pool(emb[:, :self.map_end].reshape(n, h, w, -1).permute(0, 3, 1, 2).contiguous())
        crop = emb[:, self.map_end:].reshape(n, ch, cw, -1).permute(0, 3, 1, 2).contiguous()
        blstats = obs[:, self.crop_end:].float() / BLSTATS_ONE
        return grid, torch.cat([self.crop_encoder(crop), self.blstats_encoder(blstats)], dim=1)


def map_reducer(layout: GlyphMapConfig) -> nn.Module:
    """The map trunk's output -> a flat vector: the optional ``map_pool`` max-pool, then a flatten."""
    pool = layout.map_pool
    mods: list[nn.Module] = [] if pool is None else [nn.MaxPool2d(pool[0], pool[1], padding=pool[0] // 2)]
    return nn.Sequential(*mods, nn.Flatten())


class PlainGlyphMapTrunk(nn.Module):
    """The plain CNN on a glyph-map: convs over the embedded map, flatten, concat side code, MLP."""

    def __init__(self, adapter: GlyphMapInput, convs: nn.Module, mlp: nn.Module, out_dim: int) -> None:
        super().__init__()
        self.adapter, self.convs, self.mlp, self.out_dim = adapter, convs, mlp, out_dim
        self.reduce = map_reducer(adapter.layout)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        grid, side = self.adapter(obs)
        return self.mlp(torch.cat([self.reduce(self.convs(grid)), side], dim=1))


def plain_conv_layers(c: int, p: dict[str, Any], act: type[nn.Module]) -> list[nn.Module]:
    """The plain ``cnn`` convolutions from ``c`` input channels (``p``: the merged ``cnn`` keys): conv + activation
    per ``channels`` entry, ``pool`` after conv 1."""
    layers: list[nn.Module] = []
    for i, out in enumerate(p["channels"]):
        layers += [nn.Conv2d(c, int(out), int(p["kernel"]), int(p["stride"]), int(p["padding"])), act()]
        if i == 0 and p["pool"]:
            layers.append(nn.MaxPool2d(int(p["pool"][0]), int(p["pool"][1])))
        c = int(out)
    return layers


def build_plain_trunk(layout: GlyphMapConfig, p: dict[str, Any], act: type[nn.Module]) -> PlainGlyphMapTrunk:
    """The plain ``cnn`` trunk for a glyph-map (``p``: the merged ``cnn`` keys; ``pool`` after conv 1)."""
    adapter = GlyphMapInput(layout, int(p["embedding_dim"]), int(p["num_embeddings"]), act)
    convs = nn.Sequential(*plain_conv_layers(adapter.out_shape[0], p, act))
    try:
        with torch.no_grad():
            flat = map_reducer(layout)(convs(torch.zeros(1, *adapter.out_shape))).shape[-1]
    except RuntimeError as exc:  # a kernel larger than what is left of the map
        raise ModelConfigError(f"model.channels: the convolutions and pools do not fit the {list(layout.map)} "
                               f"map ({exc})") from None
    d = flat + adapter.side_dim
    mlp: list[nn.Module] = []
    for width in p["hidden"]:
        mlp += [nn.Linear(d, int(width)), act()]
        d = int(width)
    return PlainGlyphMapTrunk(adapter, convs, nn.Sequential(*mlp), d)
