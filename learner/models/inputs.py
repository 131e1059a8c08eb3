"""The observation adapter in front of every model trunk (plain CNN / MLP and DPNet-CNN).

:class:`ObservationInput` turns a Box observation into float features: integer glyph ids ``[H, W]``
(MiniHack, values 0..5976) are embedded to ``[E, H, W]``; uint8 pixels are divided by 255; float
observations pass through. Image features come out in channels-last memory format (NCHW shape, NHWC
strides), which the CPU convolutions of every trunk run fastest on. A CNN trunk names its architecture
(``cnn_arch``): then the shape must be ``[H, W]`` glyph ids or a ``[C, H, W]`` map, so a wrong environment
fails at build time with a config error that names the arch.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from torch import nn
from torch._C._functorch import is_functorch_wrapped_tensor

from learner.models.errors import ModelConfigError
from learner.models.settings import NUM_GLYPHS  # noqa: F401  (torch-free; re-exported, its old home)


IMAGE_MEMORY_FORMAT: torch.memory_format = torch.channels_last
"""Memory format of image features: channels-last, which CPU convolutions run fastest on
(``benchmarks/learner_formats.py`` measures it against ``torch.contiguous_format``, plain NCHW)."""


class ObservationInput(nn.Module):
    """Observation -> float features (glyph embedding, pixel scaling, or pass-through).

    ``kind`` is ``"glyphs"``, ``"pixels"`` or ``"float"``; ``out_shape`` the per-sample output shape.
    """

    def __init__(self, obs_space: gym.spaces.Box, embedding_dim: int, num_embeddings: int = NUM_GLYPHS,
                 cnn_arch: str | None = None) -> None:
        super().__init__()
        dtype, shape = np.dtype(obs_space.dtype), tuple(int(s) for s in obs_space.shape)
        if np.issubdtype(dtype, np.integer) and dtype != np.uint8:
            if cnn_arch is not None and len(shape) != 2:
                raise ModelConfigError(f"model: glyph observations must be [H, W], got shape {shape}")
            self.kind = "glyphs"
            self.embed = nn.Embedding(num_embeddings, embedding_dim)
            self.out_shape: tuple[int, ...] = (embedding_dim, *shape)
        else:
            if cnn_arch is not None and len(shape) != 3:
                raise ModelConfigError(f"model: {cnn_arch} needs [C, H, W] images or [H, W] glyph ids, got {shape}")
            self.kind = "pixels" if dtype == np.uint8 else "float"
            self.out_shape = shape

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """The float features (for images: the feature map F_0, NCHW)."""
        if self.kind == "glyphs":
            # the [N, H, W, E] embedding seen as NCHW already has channels-last strides: no copy
            return _in_image_format(self.embed(obs.long()).movedim(-1, -3))
        if self.kind == "pixels":
            return _in_image_format(obs.float() / 255.0)
        return obs.float()


def _in_image_format(x: torch.Tensor) -> torch.Tensor:
    """A batch of feature maps ``[N, C, H, W]`` in :data:`IMAGE_MEMORY_FORMAT`.

    Inside ``torch.func.vmap`` (EWC's per-state Fisher) a memory format other than NCHW cannot be asked
    for ("NYI: querying is_contiguous inside of vmap"); there, and for a tensor that is not 4-d, ``x`` is
    returned as it is: the values are the same in every format."""
    if IMAGE_MEMORY_FORMAT is torch.contiguous_format:
        return x.contiguous()
    if x.dim() != 4:
        return x
    try:
        return x.contiguous(memory_format=IMAGE_MEMORY_FORMAT)
    except RuntimeError:
        if is_functorch_wrapped_tensor(x):  # under vmap: the only place this is expected to fail
            return x
        raise


def head_for(action_space: gym.Space) -> tuple[str, int]:
    """``("categorical", A)`` for ``Discrete(A)``, ``("gaussian", A)`` for a 1-d ``Box``: the policy head
    a model puts on top of its trunk for ``action_space``."""
    if isinstance(action_space, gym.spaces.Discrete):
        return "categorical", int(action_space.n)
    if isinstance(action_space, gym.spaces.Box) and len(action_space.shape) == 1:
        return "gaussian", int(action_space.shape[0])
    raise ModelConfigError(f"model: unsupported action space {action_space}; expected Discrete or a 1-d Box")
