from pixelpilot.replay.buffer import Batch, ReplayBuffer, ReplaySettings
from pixelpilot.replay.sum_tree import SumTree

__all__ = ["Batch", "ReplayBuffer", "ReplaySettings", "SumTree"]
