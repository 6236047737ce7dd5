from pixelpilot.replay.buffer import Batch, ReplayBuffer
from pixelpilot.replay.sum_tree import SumTree

__all__ = ["Batch", "ReplayBuffer", "SumTree"]
