"""A sum tree over priorities: O(log N) updates and proportional sampling, vectorised with numpy."""

from __future__ import annotations

import numpy as np


class SumTree:
    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        size = 1
        while size < self.capacity:
            size *= 2
        self.leaves = size
        self.tree = np.zeros(2 * size, dtype=np.float64)  # tree[1] is the root, leaves at [size, 2size)

    @property
    def total(self) -> float:
        return float(self.tree[1])

    def get(self, idx: np.ndarray) -> np.ndarray:
        return self.tree[np.asarray(idx) + self.leaves]

    def update(self, idx: np.ndarray, values: np.ndarray) -> None:
        idx = np.asarray(idx, dtype=np.int64).ravel()
        values = np.broadcast_to(np.asarray(values, dtype=np.float64), idx.shape)
        if idx.size == 0:
            return
        if np.any(values < 0) or not np.all(np.isfinite(values)):
            raise ValueError("priorities must be finite and >= 0")
        pos = idx + self.leaves
        self.tree[pos] = values  # with duplicate indices the last value wins
        pos = np.unique(pos >> 1)
        while pos[0] >= 1:
            self.tree[pos] = self.tree[2 * pos] + self.tree[2 * pos + 1]
            if pos[0] == 1:
                break
            pos = np.unique(pos >> 1)

    def find(self, mass: np.ndarray) -> np.ndarray:
        """Leaf index whose cumulative-priority interval contains each ``mass`` in [0, total)."""
        mass = np.array(mass, dtype=np.float64, copy=True)
        node = np.ones(mass.shape, dtype=np.int64)
        while node[0] < self.leaves if node.size else False:
            left = 2 * node
            left_sum = self.tree[left]
            go_right = mass >= left_sum
            # Guard against floating-point drift sending us into an empty right subtree.
            go_right &= self.tree[left + 1] > 0
            mass = np.where(go_right, mass - left_sum, mass)
            node = np.where(go_right, left + 1, left)
        return node - self.leaves

    def sample_stratified(self, batch_size: int, rng: np.random.Generator) -> np.ndarray:
        """One sample from each of ``batch_size`` equal slices of the total mass."""
        total = self.total
        if total <= 0:
            raise ValueError("cannot sample from an empty sum tree")
        bounds = np.arange(batch_size, dtype=np.float64) * (total / batch_size)
        mass = bounds + rng.random(batch_size) * (total / batch_size)
        return self.find(np.minimum(mass, np.nextafter(total, 0)))
