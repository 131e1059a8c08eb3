"""Building blocks of a DPNet: gating modules, processing modules and backbone layers.

* A **gating module** is an MLP whose last layer is followed by a sigmoid (Sec. 3.2). On a feature map
  it first averages over the spatial dimensions and its output is one gate per channel, broadcast over
  height and width (Appendix D: "two MLP layers followed by a sigmoid" on a CNN feature).
* A **processing module** S maps a source feature to the shape of its target: an MLP (Appendix B:
  three layers, hidden width = target width) or a stack of convolutions (Appendix D: two), whose
  first layer changes channels and, with a stride, the spatial size.
* Initialisation (Sec. 3.2): the last layer of a processing module is scaled by ``init.proc_scale``
  with zero bias, so S outputs start near zero; the last layer of a gate is scaled by
  ``init.gate_scale`` and its bias is the logit of the wanted initial output (near one for backbone
  gates, near zero for branch gates).
"""
from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import nn

_ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "elu": nn.ELU, "tanh": nn.Tanh, "silu": nn.SiLU}


def make_activation(name: str) -> nn.Module:
    """A fresh activation module called ``name`` (validated by the config parser)."""
    return _ACTIVATIONS[name]()


def last_layer(module: nn.Module) -> nn.Linear | nn.Conv2d:
    """The last linear or convolution layer of ``module`` (whose output the module returns)."""
    layers = [m for m in module.modules() if isinstance(m, (nn.Linear, nn.Conv2d))]
    if not layers:
        raise ValueError("module has no linear or convolution layer")
    return layers[-1]


@torch.no_grad()
def default_init(module: nn.Module) -> nn.Module:
    """PyTorch's default initialisation (``reset_parameters``) for every linear/conv layer of ``module``."""
    for m in module.modules():
        if isinstance(m, (nn.Linear, nn.Conv2d)):
            m.reset_parameters()
    return module


def he_init(module: nn.Module) -> nn.Module:
    """Kaiming-normal (fan-in, ReLU gain) weights and zero biases for every linear/conv layer of ``module``.

    Why: PyTorch's default initialisation shrinks the signal by about sqrt(6) per ReLU layer, so a
    DPNet-CNN of 6+ convolutions starts with outputs that barely depend on the input (the policy
    logits' spread across observations was ~4e-4) and its gradients vanish: it did not learn. Used for
    the backbone path (backbone layers and blocks, encoders, the CNN's MLP tail); processing and gating
    modules keep PyTorch's default with the paper's initialisation of their last layer (outputs near
    zero, gates near one / zero), which is what the growth bound assumes.
    """
    for m in module.modules():
        if isinstance(m, (nn.Linear, nn.Conv2d)):
            nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
            if m.bias is not None:
                nn.init.zeros_(m.bias)
    return module


@torch.no_grad()
def init_last_layer(module: nn.Module, weight_scale: float, bias: float) -> None:
    """Scale the last layer's default-initialised weights by ``weight_scale`` and set its bias."""
    layer = last_layer(module)
    layer.weight.mul_(weight_scale)
    if layer.bias is not None:
        layer.bias.fill_(bias)


def logit(p: float) -> float:
    """Inverse sigmoid: the pre-activation that makes a sigmoid output ``p``."""
    return math.log(p / (1.0 - p))


def mlp(widths: Sequence[int], activation: str, final_activation: bool) -> nn.Sequential:
    """Linear layers through ``widths`` with activations between them (and after the last if asked)."""
    layers: list[nn.Module] = []
    for k, (a, b) in enumerate(zip(widths[:-1], widths[1:])):
        layers.append(nn.Linear(a, b))
        if final_activation or k < len(widths) - 2:
            layers.append(make_activation(activation))
    return nn.Sequential(*layers)


class Gate(nn.Module):
    """A gating module: ``sigmoid(MLP(x))``, spatially pooled first when ``x`` is a feature map.

    Output ``[N, out]`` for vector inputs, ``[N, out, 1, 1]`` for feature maps, values in (0, 1).
    """

    def __init__(self, in_dim: int, out_dim: int, hidden: int, layers: int, activation: str,
                 init_value: float, init_scale: float, spatial: bool) -> None:
        super().__init__()
        self.spatial = spatial
        self.depth = layers
        self.net = mlp([in_dim] + [hidden] * (layers - 1) + [out_dim], activation, final_activation=False)
        init_last_layer(self.net, init_scale, logit(init_value))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Gate values for ``x``."""
        z = x.mean(dim=(-2, -1)) if self.spatial else x
        g = torch.sigmoid(self.net(z))
        return g[..., None, None] if self.spatial else g


class ProcessingMLP(nn.Module):
    """A processing module on vectors: ``layers`` linear layers ``in -> hidden ... -> out``."""

    def __init__(self, in_dim: int, out_dim: int, hidden: int, layers: int, activation: str,
                 init_scale: float) -> None:
        super().__init__()
        self.depth = layers
        self.net = mlp([in_dim] + [hidden] * (layers - 1) + [out_dim], activation, final_activation=False)
        init_last_layer(self.net, init_scale, 0.0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The processed feature."""
        return self.net(x)


def stride_for(src: int, dst: int) -> int | None:
    """The stride ``s`` with ``ceil(src / s) == dst`` ('same'-padded conv), or None if there is none."""
    for s in range(1, src + 1):
        if -(-src // s) == dst:
            return s
    return None


class ProcessingConv(nn.Module):
    """A processing module on feature maps: ``layers`` 'same'-padded convolutions.

    The first convolution maps ``in_ch -> hidden`` channels with ``stride`` (to shrink 84x84 to 42x42,
    say); the others keep the size; the last outputs ``out_ch`` channels.
    """

    def __init__(self, in_ch: int, out_ch: int, hidden: int, layers: int, kernel: int, stride: int,
                 activation: str, init_scale: float) -> None:
        super().__init__()
        self.depth = layers
        chans = [in_ch] + [hidden] * (layers - 1) + [out_ch]
        mods: list[nn.Module] = []
        for k, (a, b) in enumerate(zip(chans[:-1], chans[1:])):
            mods.append(nn.Conv2d(a, b, kernel, stride=stride if k == 0 else 1, padding=kernel // 2))
            if k < layers - 1:
                mods.append(make_activation(activation))
        self.net = nn.Sequential(*mods)
        init_last_layer(self.net, init_scale, 0.0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The processed feature map."""
        return self.net(x)


class LinearLayer(nn.Module):
    """A backbone layer of DPNet-MLP: ``activation(W x + b)`` (depth 1 in Appendix F)."""

    def __init__(self, in_dim: int, out_dim: int, activation: str) -> None:
        super().__init__()
        self.depth = 1
        self.linear = he_init(nn.Linear(in_dim, out_dim))
        self.act = make_activation(activation)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The layer's output feature."""
        return self.act(self.linear(x))


class ConvBlock(nn.Module):
    """A backbone CNN block of DPNet-CNN (depth 1 in Appendix F, whatever its number of convolutions).

    ``convs`` 'same'-padded convolutions, each followed by the activation; with ``pool`` = (k, s) a
    max-pool with padding k // 2 sits after the first convolution ("between the CNN layers" of
    CNNBlock_1, Appendix D), turning 84x84 into 42x42 for (3, 2).
    """

    def __init__(self, in_ch: int, out_ch: int, convs: int, kernel: int, activation: str,
                 pool: tuple[int, int] | None) -> None:
        super().__init__()
        self.depth = 1
        mods: list[nn.Module] = []
        for k in range(convs):
            mods += [nn.Conv2d(in_ch if k == 0 else out_ch, out_ch, kernel, padding=kernel // 2),
                     make_activation(activation)]
            if k == 0 and pool is not None:
                mods.append(nn.MaxPool2d(pool[0], pool[1], padding=pool[0] // 2))
        self.net = he_init(nn.Sequential(*mods))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The block's output feature map."""
        return self.net(x)
