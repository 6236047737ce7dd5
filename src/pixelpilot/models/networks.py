"""Q-networks, selected by name, each with an optional dueling head.

Observations arrive as uint8 CHW images (or dicts of them, or float vectors); image inputs are
divided by 255 inside the network, so replay and envs keep the compact uint8 form.

| name          | source                          | body                                                |
|---------------|---------------------------------|-----------------------------------------------------|
| nature        | paper 002 Table 1 (Mnih 2015)   | conv 8x8/4 32, 4x4/2 64, 3x3/1 64, FC 512 (1)       |
| illumination  | paper 000 Table 2, Fig. 5       | 4 conv 16/32/64/128 (3x3, stride 2), FC 128         |
| navigation    | paper 001 section 2.2           | 2 x [Conv -> ReLU -> MaxPool -> Dropout], FC        |
| two_branch    | paper 004 section II.A.d        | one conv tower per sensor (64 filters, k 8/4/3), FC |
| mlp           | vector observations             | hidden layers (default 256x256)                     |

(1) Paper 002 Table 1 lists 49x49x32, 24x24x64, 22x22x64 for a 200x200 input: that needs padding 1
    on the second conv, which the Nature DQN does not have. ``network.conv_padding`` picks it:
    [0, 0, 0] (default, Mnih et al. 2015: 84 -> 20 -> 9 -> 7) or [0, 1, 0] (paper 002).
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from pixelpilot.config import NetworkConfig
from pixelpilot.core.errors import ConfigError


def _is_image(space: gym.spaces.Space) -> bool:
    return isinstance(space, gym.spaces.Box) and space.dtype == np.uint8 and len(space.shape) in (3, 4)


def _image_channels(space: gym.spaces.Box) -> tuple[int, int, int]:
    """(C, H, W); a stacked (K, C, H, W) observation is folded into K*C channels."""
    shape = space.shape
    if len(shape) == 4:
        return shape[0] * shape[1], shape[2], shape[3]
    return shape[0], shape[1], shape[2]


class ImageInput(nn.Module):
    """uint8 [B,(K,)C,H,W] -> float [B,K*C,H,W] in [0, 1]."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() == 5:
            x = x.flatten(1, 2)
        return x.float().div_(255.0) if x.dtype == torch.uint8 else x.float()


def _conv_out(body: nn.Module, c: int, h: int, w: int) -> int:
    with torch.no_grad():
        return int(np.prod(body(torch.zeros(1, c, h, w)).shape[1:]))


def _three_conv_tower(c: int, h: int, w: int, filters: list[int], pad: list[int], what: str
                      ) -> tuple[nn.Module, int]:
    """Conv 8x8/4, 4x4/2, 3x3/1 with ReLUs (Mnih et al. 2015), flattened."""
    if len(filters) != 3 or len(pad) != 3:
        raise ConfigError(f"network.filters/conv_padding: {what} has 3 conv layers; give 3 values")
    body = nn.Sequential(
        nn.Conv2d(c, filters[0], 8, stride=4, padding=pad[0]), nn.ReLU(),
        nn.Conv2d(filters[0], filters[1], 4, stride=2, padding=pad[1]), nn.ReLU(),
        nn.Conv2d(filters[1], filters[2], 3, stride=1, padding=pad[2]), nn.ReLU(),
        nn.Flatten(),
    )
    return body, _conv_out(body, c, h, w)


def nature_tower(c: int, h: int, w: int, cfg: NetworkConfig) -> tuple[nn.Module, int]:
    return _three_conv_tower(c, h, w, cfg.filters or [32, 64, 64], cfg.conv_padding or [0, 0, 0],
                             "the nature network")


def illumination_tower(c: int, h: int, w: int, cfg: NetworkConfig) -> tuple[nn.Module, int]:
    # Paper 000 states 4 conv layers with 16/32/64/128 filters and one FC layer of 128 nodes; kernel
    # sizes and strides are not given: 3x3 stride 2 halves the resolution each layer (224 -> 14).
    f = cfg.filters or [16, 32, 64, 128]
    layers: list[nn.Module] = []
    prev = c
    for n in f:
        layers += [nn.Conv2d(prev, n, 3, stride=2, padding=1), nn.ReLU()]
        prev = n
    body = nn.Sequential(*layers, nn.Flatten())
    return body, _conv_out(body, c, h, w)


def navigation_tower(c: int, h: int, w: int, cfg: NetworkConfig) -> tuple[nn.Module, int]:
    # Paper 001 section 2.2: the module Conv2d -> ReLU -> MaxPool2D -> Dropout, stacked twice.
    # Filter counts and kernel sizes are not given: 32 and 64 filters, 3x3 kernels, 2x2 pooling.
    f = cfg.filters or [32, 64]
    layers: list[nn.Module] = []
    prev = c
    for n in f:
        layers += [nn.Conv2d(prev, n, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2), nn.Dropout(cfg.dropout)]
        prev = n
    body = nn.Sequential(*layers, nn.Flatten())
    return body, _conv_out(body, c, h, w)


def two_branch_tower(c: int, h: int, w: int, cfg: NetworkConfig) -> tuple[nn.Module, int]:
    # Paper 004 section II.A.d: three conv layers of 64 filters with kernels 8, 4 and 3 per sensor.
    # Strides are not given: 4, 2, 1 as in the Nature DQN they follow.
    return _three_conv_tower(c, h, w, cfg.filters or [64, 64, 64], cfg.conv_padding or [0, 0, 0],
                             "each two_branch tower")


TowerFn = Callable[[int, int, int, NetworkConfig], tuple[nn.Module, int]]

# name -> (image tower, default FC width or None for "no FC beyond the tower")
NETWORKS: dict[str, tuple[TowerFn | None, int | None]] = {
    "nature": (nature_tower, 512),
    "illumination": (illumination_tower, 128),
    "navigation": (navigation_tower, 128),
    "two_branch": (two_branch_tower, 512),
    "mlp": (None, None),
}


def _mlp(n_in: int, sizes: list[int]) -> tuple[nn.Module, int]:
    layers: list[nn.Module] = []
    for n in sizes:
        layers += [nn.Linear(n_in, n), nn.ReLU()]
        n_in = n
    return nn.Sequential(*layers), n_in


class Encoder(nn.Module):
    """Maps one observation (tensor) or a dict of them to a feature vector.

    Each image key gets its own conv tower (``two_branch`` is this with one tower per sensor);
    vector keys are flattened and concatenated. The FC layer is applied to the concatenation.
    """

    def __init__(self, space: gym.Space, cfg: NetworkConfig):
        super().__init__()
        if cfg.name not in NETWORKS:
            raise ConfigError(f"network.name: unknown network {cfg.name!r}; choose one of: "
                              f"{', '.join(sorted(NETWORKS))}")
        tower_fn, fc_default = NETWORKS[cfg.name]
        spaces = dict(space.spaces) if isinstance(space, gym.spaces.Dict) else {"": space}
        self.keys = list(spaces)
        self.is_dict = isinstance(space, gym.spaces.Dict)
        self.towers = nn.ModuleDict()
        self.image_keys: list[str] = []
        n_feat = 0
        for key, sub in spaces.items():
            name = key or "obs"
            if _is_image(sub):
                if tower_fn is None:
                    raise ConfigError(f"network.name: 'mlp' takes vector observations but '{name}' is an "
                                      "image; use nature, illumination, navigation or two_branch")
                c, h, w = _image_channels(sub)
                tower, n = tower_fn(c, h, w, cfg)
                self.towers[name] = nn.Sequential(ImageInput(), tower)
                self.image_keys.append(key)
            elif isinstance(sub, gym.spaces.Box):
                n = int(np.prod(sub.shape))
                self.towers[name] = nn.Flatten()
            else:
                raise ConfigError(f"observation '{name}' has space {sub}; pixelpilot networks take Box "
                                  "images (uint8, CHW) or Box vectors")
            n_feat += n
        if tower_fn is None:
            self.fc, n_out = _mlp(n_feat, cfg.hidden_sizes)
        else:
            width = cfg.fc_size or fc_default
            self.fc = nn.Sequential(nn.Linear(n_feat, width), nn.ReLU())
            n_out = width
        self.out_dim = n_out

    def forward(self, obs: torch.Tensor | dict[str, torch.Tensor]) -> torch.Tensor:
        if self.is_dict:
            feats = [self.towers[k or "obs"](obs[k].float() if k not in self.image_keys else obs[k])
                     for k in self.keys]
            x = torch.cat(feats, dim=1)
        else:
            x = obs if self.image_keys else obs.float()
            x = self.towers["obs"](x)
        return self.fc(x)


class DuelingHead(nn.Module):
    """Q = V + A - mean(A): the mean-subtracted form keeps V and A identifiable (Wang et al. 2016)."""

    def __init__(self, n_in: int, n_actions: int, hidden: int | None = None):
        super().__init__()
        if hidden:
            self.value = nn.Sequential(nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, 1))
            self.advantage = nn.Sequential(nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, n_actions))
        else:
            self.value = nn.Linear(n_in, 1)
            self.advantage = nn.Linear(n_in, n_actions)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        v, a = self.value(x), self.advantage(x)
        return v + a - a.mean(dim=1, keepdim=True)


class QNetwork(nn.Module):
    def __init__(self, space: gym.Space, n_actions: int, cfg: NetworkConfig, dueling: bool = False):
        super().__init__()
        self.encoder = Encoder(space, cfg)
        self.n_actions = n_actions
        self.head = (DuelingHead(self.encoder.out_dim, n_actions, cfg.dueling_hidden) if dueling
                     else nn.Linear(self.encoder.out_dim, n_actions))

    def forward(self, obs: torch.Tensor | dict[str, torch.Tensor]) -> torch.Tensor:
        return self.head(self.encoder(obs))


def build_q_network(space: gym.Space, action_space: gym.Space, cfg: NetworkConfig,
                    dueling: bool = False) -> QNetwork:
    if not isinstance(action_space, gym.spaces.Discrete):
        raise ConfigError(f"DQN needs a Discrete action space, got {action_space}; pick a discrete env")
    return QNetwork(space, int(action_space.n), cfg, dueling=dueling)


def count_parameters(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())


__all__ = ["NETWORKS", "DuelingHead", "Encoder", "QNetwork", "build_q_network", "count_parameters"]
