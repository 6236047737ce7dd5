"""Q-networks: an encoder (one tower per sensor key, then an FC layer) and a linear or dueling head.

Observations arrive as uint8 CHW images (or dicts of them, or float vectors); images are divided by
255 inside the network, so replay and envs keep the compact uint8 form. ``network.name`` picks the
tower of every image key (see :mod:`pixelpilot.models.towers`); ``network.encoders`` gives a sensor
key a tower of its own (``{camera: nature, lidar: {name: conv, layers: [[32, 5, 2]]}}``).
"""

from __future__ import annotations

import gymnasium as gym
import torch
from torch import nn

from pixelpilot.core import batch as B
from pixelpilot.config import NetworkConfig
from pixelpilot.core.errors import ConfigError
from pixelpilot.models.towers import build_tower, default_fc, is_image


def _mlp(n_in: int, sizes: list[int], layer_norm: bool) -> tuple[nn.Module, int]:
    layers: list[nn.Module] = []
    for n in sizes:
        layers += [nn.Linear(n_in, n), *([nn.LayerNorm(n)] if layer_norm else []), nn.ReLU()]
        n_in = n
    return nn.Sequential(*layers), n_in


class Encoder(nn.Module):
    """Maps one observation (tensor) or a dict of them to a feature vector.

    Each key gets its own tower (``two_branch`` is this with one conv tower per sensor); vector keys
    are flattened. The FC layer (or the MLP, for ``mlp``) is applied to the concatenation.
    """

    def __init__(self, space: gym.Space, cfg: NetworkConfig):
        super().__init__()
        self.is_dict = isinstance(space, gym.spaces.Dict)
        spaces = dict(space.spaces) if self.is_dict else {"": space}
        unknown = sorted(set(cfg.encoders) - set(spaces))
        if unknown:
            have = ", ".join(sorted(spaces)) if self.is_dict else "one unnamed observation"
            raise ConfigError(f"network.encoders.{unknown[0]}: the env has no sensor {unknown[0]!r} (it has {have}); "
                              "fix or remove the key")
        self.keys = list(spaces)
        self.image_keys = [k for k, s in spaces.items() if is_image(s)]
        self.towers = nn.ModuleDict()
        n_feat = 0
        for key, sub in spaces.items():
            own = key in cfg.encoders
            where = f"network.encoders.{key}" if own else "network"
            enc = cfg.encoder_for(key)
            tower, n = build_tower(sub, enc, where)
            if own and not is_image(sub) and ":" not in enc.name:   # a vector key named here (a plug-in
                # builds its own tower): only an MLP reads a vector
                if enc.name != "mlp":
                    raise ConfigError(f"{where}: {key!r} is a vector {tuple(sub.shape)}, not an image, so "
                                      f"{enc.name!r} cannot read it; use mlp (e.g. {{name: mlp, hidden_sizes: [64]}}), a "
                                      "plug-in 'package.module:factory' or remove the key")
                mlp, n = _mlp(n, enc.hidden_sizes, enc.layer_norm)
                tower = nn.Sequential(tower, mlp)
            self.towers[key or "obs"] = tower
            n_feat += n
        if cfg.name == "mlp":
            self.fc, self.out_dim = _mlp(n_feat, cfg.hidden_sizes, cfg.layer_norm)
        elif cfg.fc_size or default_fc(cfg.name):
            width = cfg.fc_size or default_fc(cfg.name)
            self.fc = nn.Sequential(nn.Linear(n_feat, width), *([nn.LayerNorm(width)] if cfg.layer_norm else []),
                                    nn.ReLU())
            self.out_dim = width
        else:  # a plug-in without fc_size: its features go to the head
            self.fc, self.out_dim = nn.Identity(), n_feat

    def forward(self, obs: torch.Tensor | dict[str, torch.Tensor]) -> torch.Tensor:
        if self.is_dict:
            x = torch.cat([self.towers[k](obs[k] if k in self.image_keys else obs[k].float()) for k in self.keys],
                          dim=1)
        else:
            x = self.towers["obs"](obs if self.image_keys else obs.float())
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
    net = QNetwork(space, int(action_space.n), cfg, dueling=dueling)
    net.eval()  # a shape check: no dropout draws from torch's RNG
    with torch.no_grad():
        out = net(B.map_obs(torch.as_tensor, B.expand(space.sample())))
    net.train()
    if tuple(out.shape) != (1, int(action_space.n)):
        raise ConfigError(f"network: the Q-network gives shape {tuple(out.shape)} for one observation, not "
                          f"(1, {int(action_space.n)}); fix the network settings or the plug-in")
    return net


__all__ = ["DuelingHead", "Encoder", "QNetwork", "build_q_network"]
