"""Q-networks by name: image towers per sensor key (``towers``) and the Q-network around them."""

from pixelpilot.models.q_network import DuelingHead, Encoder, QNetwork, build_q_network
from pixelpilot.models.symmetric import GroupAveraged
from pixelpilot.models.towers import TOWERS

__all__ = ["TOWERS", "DuelingHead", "GroupAveraged", "Encoder", "QNetwork", "build_q_network"]
