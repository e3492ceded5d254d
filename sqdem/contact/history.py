"""Per-pair data kept across steps and neighbour-list rebuilds (warm-start normals now,
tangential springs later), keyed by the pair's two particle ids."""

from __future__ import annotations

import numpy as np


def pair_keys(ids_i: np.ndarray, ids_j: np.ndarray) -> np.ndarray:
    """Order-independent int64 key of each pair of ids (ids < 2^31)."""
    lo = np.minimum(ids_i, ids_j).astype(np.int64)
    hi = np.maximum(ids_i, ids_j).astype(np.int64)
    return (lo << 32) | hi


class PairHistory:
    """Rows of ``width`` doubles per listed pair, carried over when the list is rebuilt.

    Vectors are stored oriented from the pair's lower id to its higher id, so that a
    pair listed as (j, i) after a rebuild reads the same physical vector.
    """

    def __init__(self, width: int) -> None:
        self.width = width
        self.keys = np.empty(0, dtype=np.int64)
        self.data = np.empty((0, width))
        self.valid = np.empty(0, dtype=np.bool_)
        self.sign = np.empty(0)

    def rebuild(self, ids_i: np.ndarray, ids_j: np.ndarray) -> None:
        """Map the stored rows onto a new pair list (ids of each pair's two rows)."""
        keys = pair_keys(ids_i, ids_j)
        sign = np.where(ids_i < ids_j, 1.0, -1.0)
        data = np.zeros((len(keys), self.width))
        valid = np.zeros(len(keys), dtype=np.bool_)
        if len(self.keys) and len(keys):
            order = np.argsort(self.keys)
            pos = np.searchsorted(self.keys[order], keys)
            pos = np.minimum(pos, len(order) - 1)
            hit = self.keys[order][pos] == keys
            src = order[pos[hit]]
            # stored oriented lower -> higher id: undo the old sign, apply the new one
            data[hit] = self.data[src] * (self.sign[src] * sign[hit])[:, None]
            valid[hit] = self.valid[src]
        self.keys, self.data, self.valid, self.sign = keys, data, valid, sign
