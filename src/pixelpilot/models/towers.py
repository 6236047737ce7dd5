"""Image towers (conv encoders) by name: one per sensor key of an observation.

| name          | source                          | body                                                |
|---------------|---------------------------------|-----------------------------------------------------|
| nature        | paper 002 Table 1 (Mnih 2015)   | conv 8x8/4 32, 4x4/2 64, 3x3/1 64, FC 512 (1)       |
| strided       | paper 000 Table 2, Fig. 5       | 4 conv 16/32/64/128 (3x3, stride 2), FC 128         |
| conv_pool     | paper 001 section 2.2           | 2 x [Conv -> ReLU -> MaxPool -> Dropout], FC        |
| two_branch    | paper 004 section II.A.d        | one conv tower per sensor (64 filters, k 8/4/3), FC |
| conv          | the config's ``layers``         | [filters, kernel, stride(, padding(, pool))] each   |
| mlp           | vector observations             | hidden layers (default 256x256)                     |

Towers are named by what they are; the name a paper's world first gave one is an alias
(``ALIASES``: ``illumination`` is ``strided``, ``navigation`` is ``conv_pool``), so the paper configs
and older runs keep building the same network.

``name: "package.module:factory"`` plugs in a user's own tower: ``factory(space, cfg)`` returns an
``nn.Module`` that maps a float batch ``[B, C, H, W]`` in [0, 1] (or ``[B, ...]`` vectors) to
features ``[B, F]``; a wrong shape or an import that fails is a one-line config error.

(1) Paper 002 Table 1 lists 49x49x32, 24x24x64, 22x22x64 for a 200x200 input: that needs padding 1
    on the second conv, which the Nature DQN does not have. ``network.conv_padding`` picks it:
    [0, 0, 0] (default, Mnih et al. 2015: 84 -> 20 -> 9 -> 7) or [0, 1, 0] (paper 002).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from pixelpilot.config import EncoderConfig
from pixelpilot.core.errors import ConfigError


class ImageInput(nn.Module):
    """uint8 [B,(K,)C,H,W] -> float [B,K*C,H,W] in [0, 1]; with ``channels_last`` the batch is laid out
    NHWC in memory (``torch.channels_last``, the same values and shape), so every conv after it runs
    oneDNN's NHWC kernels. Those sum in another order than the NCHW ones: the Q-values differ in the
    last bits, which is why it is a config key (``network.channels_last``) and off by default."""

    def __init__(self, channels_last: bool = False):
        super().__init__()
        self.channels_last = channels_last

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() == 5:
            x = x.flatten(1, 2)
        if self.channels_last:  # on the uint8 batch: a quarter of the bytes a float one would move
            x = x.contiguous(memory_format=torch.channels_last)
        return x.float().div_(255.0) if x.dtype == torch.uint8 else x.float()


def _out_dim(body: nn.Module, shape: tuple[int, ...]) -> torch.Size:
    with torch.no_grad():
        return body(torch.zeros(1, *shape)).shape


def _conv_stack(c: int, h: int, w: int, layers: list[list[int]], cfg: EncoderConfig, where: str,
                dropout: float | None = None) -> nn.Module:
    """Conv (+LayerNorm) + ReLU (+MaxPool, +Dropout) per layer; checks that the image survives each."""
    mods: list[nn.Module] = []
    for i, (f, k, s, *rest) in enumerate(layers):
        pad = rest[0] if rest else 0
        pool = rest[1] if len(rest) > 1 else 1
        h2, w2 = (h + 2 * pad - k) // s + 1, (w + 2 * pad - k) // s + 1
        h2, w2 = h2 // pool, w2 // pool
        if h2 < 1 or w2 < 1:
            raise ConfigError(f"{where}: conv layer {i} ([{f}, {k}, {s}{''.join(f', {x}' for x in rest)}]) "
                              f"shrinks the {h}x{w} input to nothing; use a smaller kernel or stride, padding, "
                              "or fewer layers")
        mods.append(nn.Conv2d(c, f, k, stride=s, padding=pad))
        if cfg.layer_norm:
            mods.append(nn.GroupNorm(1, f))  # LayerNorm over (C, H, W) of each map
        mods.append(nn.ReLU())
        if pool > 1:
            mods.append(nn.MaxPool2d(pool))
        if dropout:
            mods.append(nn.Dropout(dropout))
        c, h, w = f, h2, w2
    return nn.Sequential(*mods, nn.Flatten())


def nature_tower(c, h, w, cfg: EncoderConfig, where: str) -> nn.Module:
    f, pad = cfg.filters or [32, 64, 64], cfg.conv_padding or [0, 0, 0]
    if len(f) != 3 or len(pad) != 3:
        raise ConfigError(f"{where}: the {cfg.name} network has 3 conv layers; give 3 filters/conv_padding values")
    return _conv_stack(c, h, w, [[f[0], 8, 4, pad[0]], [f[1], 4, 2, pad[1]], [f[2], 3, 1, pad[2]]], cfg, where)


def two_branch_tower(c, h, w, cfg: EncoderConfig, where: str) -> nn.Module:
    # Paper 004 section II.A.d: three conv layers of 64 filters with kernels 8, 4 and 3 per sensor.
    # Strides are not given: 4, 2, 1 as in the Nature DQN they follow.
    if cfg.filters is None:
        cfg = cfg.model_copy(update={"filters": [64, 64, 64]})
    return nature_tower(c, h, w, cfg, where)


def strided_tower(c, h, w, cfg: EncoderConfig, where: str) -> nn.Module:
    # Paper 000 states 4 conv layers with 16/32/64/128 filters and one FC layer of 128 nodes; kernel
    # sizes and strides are not given: 3x3 stride 2 halves the resolution each layer (224 -> 14).
    return _conv_stack(c, h, w, [[n, 3, 2, 1] for n in cfg.filters or [16, 32, 64, 128]], cfg, where)


def conv_pool_tower(c, h, w, cfg: EncoderConfig, where: str) -> nn.Module:
    # Paper 001 section 2.2: the module Conv2d -> ReLU -> MaxPool2D -> Dropout, stacked twice.
    # Filter counts and kernel sizes are not given: 32 and 64 filters, 3x3 kernels, 2x2 pooling.
    return _conv_stack(c, h, w, [[n, 3, 1, 1, 2] for n in cfg.filters or [32, 64]], cfg, where,
                       dropout=cfg.dropout)


def conv_tower(c, h, w, cfg: EncoderConfig, where: str) -> nn.Module:
    if not cfg.layers:
        raise ConfigError(f"{where}: name conv needs layers, e.g. layers: [[16, 3, 1]] ([filters, kernel, stride])")
    return _conv_stack(c, h, w, cfg.layers, cfg, where)


TowerFn = Callable[[int, int, int, EncoderConfig, str], nn.Module]

# name -> (image tower, default FC width or None for "no FC beyond the tower")
TOWERS: dict[str, tuple[TowerFn | None, int | None]] = {
    "nature": (nature_tower, 512),
    "strided": (strided_tower, 128),
    "conv_pool": (conv_pool_tower, 128),
    "two_branch": (two_branch_tower, 512),
    "conv": (conv_tower, 128),
    "mlp": (None, None),
}

# a paper's name for a tower -> the tower's structural name
ALIASES: dict[str, str] = {"illumination": "strided", "navigation": "conv_pool"}


def tower_name(name: str) -> str:
    """The structural name of ``name`` (itself unless it is an alias)."""
    return ALIASES.get(name, name)


def _plugin(name: str, where: str) -> Callable:
    module, _, attr = name.partition(":")
    try:
        factory = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise ConfigError(f"{where}: cannot import the network plug-in {name!r} ({exc}); give an importable "
                          "'package.module:factory'") from None
    if not callable(factory):
        raise ConfigError(f"{where}: {name!r} is not callable; give a class or function that builds an nn.Module")
    return factory


def plugin_tower(space: gym.spaces.Box, shape: tuple[int, ...], cfg: EncoderConfig, where: str) -> nn.Module:
    factory = _plugin(cfg.name, where)
    try:
        module = factory(space, cfg)
        out = _out_dim(module, shape)
    except Exception as exc:  # a user's code: whatever it raises is a config problem of theirs
        raise ConfigError(f"{where}: the plug-in {cfg.name!r} failed to build or run on a {tuple(shape)} input "
                          f"({type(exc).__name__}: {exc}); fix the plug-in or its settings") from None
    if not isinstance(module, nn.Module) or len(out) != 2:
        got = "not an nn.Module" if not isinstance(module, nn.Module) else f"output shape {tuple(out)}"
        raise ConfigError(f"{where}: the plug-in {cfg.name!r} gives {got}; it must be an nn.Module returning "
                          "[batch, features]")
    return nn.Sequential(module)


def default_fc(name: str) -> int | None:
    name = tower_name(name)
    return TOWERS[name][1] if name in TOWERS else None


def is_image(space: gym.spaces.Space) -> bool:
    return isinstance(space, gym.spaces.Box) and space.dtype == np.uint8 and len(space.shape) in (3, 4)


def image_chw(space: gym.spaces.Box) -> tuple[int, int, int]:
    """(C, H, W); a stacked (K, C, H, W) observation is folded into K*C channels."""
    shape = space.shape
    if len(shape) == 4:
        return shape[0] * shape[1], shape[2], shape[3]
    return shape[0], shape[1], shape[2]


def build_tower(space: gym.spaces.Space, cfg: EncoderConfig, where: str) -> tuple[nn.Module, int]:
    """The tower for one observation key and its feature width (ImageInput first for images)."""
    if ":" in cfg.name:
        shape = image_chw(space) if is_image(space) else tuple(space.shape)
        tower = plugin_tower(space, shape, cfg, where)
        body = nn.Sequential(ImageInput(cfg.channels_last), tower) if is_image(space) else tower
        return body, int(_out_dim(tower, shape)[1])
    if tower_name(cfg.name) not in TOWERS:
        raise ConfigError(f"{where}: unknown network {cfg.name!r}; choose one of: {', '.join(sorted(TOWERS))} "
                          "or a plug-in 'package.module:factory'")
    fn = TOWERS[tower_name(cfg.name)][0]
    if is_image(space):
        if fn is None:
            raise ConfigError(f"{where}: 'mlp' takes vector observations but this one is an image; use nature, "
                              "strided, conv_pool, two_branch or conv")
        c, h, w = image_chw(space)
        tower = fn(c, h, w, cfg, where)
        return nn.Sequential(ImageInput(cfg.channels_last), tower), int(np.prod(_out_dim(tower, (c, h, w))[1:]))
    if isinstance(space, gym.spaces.Box):
        return nn.Flatten(), int(np.prod(space.shape))
    raise ConfigError(f"{where}: space {space} is not supported; pixelpilot networks take Box images "
                      "(uint8, CHW) or Box vectors")


__all__ = ["ALIASES", "TOWERS", "ImageInput", "build_tower", "default_fc", "image_chw", "is_image", "tower_name"]
