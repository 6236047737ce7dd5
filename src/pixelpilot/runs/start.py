"""What every run sets before it starts: torch's thread count and the seeds of the global generators.

Training, evaluation and attack grids call these the same way, so a run re-evaluated later draws
and computes as it did when it was trained.
"""

from __future__ import annotations

import os
import random

import numpy as np
import torch


def auto_threads() -> int:
    """Half the cores this process may run on (``train.torch_threads: 0``): the other half steps the envs."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count() or 1
    return max(1, cores // 2)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


__all__ = ["auto_threads", "seed_everything"]
