"""Per-contact data kept across steps and neighbour-list rebuilds (warm-start normals,
tangential springs), keyed by the two particle ids (or a particle id and a wall)."""

from __future__ import annotations

import numpy as np
from numba import njit

from .laws.records import (
    ROCKING_ACCELERATION,
    ROCKING_RATE,
    STATE_MODEL,
    STATE_PATCH_SCALE,
    STATE_RADIUS,
    STATE_ROCKING,
    STATE_TWIST,
    STATE_WIDTH,
)


def pair_keys(ids_i: np.ndarray, ids_j: np.ndarray) -> np.ndarray:
    """Order-independent int64 key of each pair of ids (ids < 2^31)."""
    lo = np.minimum(ids_i, ids_j).astype(np.int64)
    hi = np.maximum(ids_i, ids_j).astype(np.int64)
    return (lo << 32) | hi


def match_keys(old_keys: np.ndarray, new_keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each new key: whether it is among the old keys, and (where it is) its index
    there. Returns (hit mask over new_keys, old indices of the hits)."""
    if not len(old_keys) or not len(new_keys):
        return np.zeros(len(new_keys), dtype=np.bool_), np.empty(0, dtype=np.int64)
    order = np.argsort(old_keys)
    pos = np.minimum(np.searchsorted(old_keys[order], new_keys), len(order) - 1)
    hit = old_keys[order][pos] == new_keys
    return hit, order[pos[hit]]


@njit(cache=True, error_model="numpy")
def _match_by_normal(sorted_keys, order, old_normals, new_keys, new_normals, min_cos, source):
    for k in range(new_keys.shape[0]):
        key = new_keys[k]
        j = np.searchsorted(sorted_keys, key)
        best, best_cos = -1, -2.0
        while j < sorted_keys.shape[0] and sorted_keys[j] == key:
            o = order[j]
            cosine = 0.0
            for col in range(3):
                cosine += old_normals[o, col] * new_normals[k, col]
            if cosine != cosine:  # no normal kept (an old checkpoint): any
                cosine = 1.0
            if cosine > best_cos:
                best, best_cos = o, cosine
            j += 1
        if best >= 0 and best_cos >= min_cos[key & 0xFFFFFFFF]:
            source[k] = best


def match_wall_contacts(old_keys: np.ndarray, old_normals: np.ndarray, new_keys: np.ndarray,
                        new_normals: np.ndarray, min_cos: np.ndarray) -> np.ndarray:  # fmt: skip
    """For each new wall contact (key (particle id << 32) | wall, unit normal): the index
    of last step's contact it continues, or -1. A particle may touch a mesh wall at
    several places (several contacts of one key): a contact continues the old one of its
    key with the nearest normal, if the cosine is at least min_cos[wall] (planes and
    cylinders, one contact per key: -2, any)."""
    source = np.full(len(new_keys), -1, dtype=np.int64)
    if len(old_keys) and len(new_keys):
        order = np.argsort(old_keys, kind="stable")
        _match_by_normal(old_keys[order], order, np.ascontiguousarray(old_normals), new_keys,
                         np.ascontiguousarray(new_normals), min_cos, source)  # fmt: skip
    return source


def widened(rows: np.ndarray, width: int, what: str = "contact state") -> np.ndarray:
    """A copy of checkpointed per-contact rows, widened with zero columns to ``width``: the
    rows of a checkpoint written before a state column was added (the patch model's twist,
    its rocking record, the held model) read as contacts without that state."""
    rows = np.asarray(rows, dtype=float)
    if rows.ndim != 2 or rows.shape[1] > width:
        raise ValueError(f"checkpoint {what} has shape {rows.shape}; expected (n, {width}) or fewer columns")
    return np.pad(rows, ((0, 0), (0, width - rows.shape[1])))


class PairHistory:
    """Rows of ``width`` doubles per listed pair, carried over when the list is rebuilt.

    Vectors are stored oriented from the pair's lower id to its higher id, so that a
    pair listed as (j, i) after a rebuild reads the same physical vector; the columns in
    ``scalar_columns`` (e.g. a radius) are carried over unchanged.
    """

    #: the pair list's history: the warm start (columns WARM to WARM + 2: last step's normal or
    #: separating direction, sqdem.contact.narrow.WARM_*), then the contact law's state
    #: (columns STATE on: contact.laws.STATE_*)
    WARM = 0
    STATE = 3

    @classmethod
    def for_pairs(cls) -> PairHistory:
        """The history of the pair list: the warm-start direction and the contact law's
        state; the held radius, the twist's moment (about the normal i -> j, of
        omega_i - omega_j: both flip with the listing), the rocking record's mean
        squares, the held model and its energy's scale are scalars, not flipped."""
        scalars = (STATE_RADIUS, STATE_TWIST, STATE_ROCKING + ROCKING_ACCELERATION, STATE_ROCKING + ROCKING_RATE,
                   STATE_MODEL, STATE_PATCH_SCALE)  # fmt: skip
        return cls(cls.STATE + STATE_WIDTH, scalar_columns=tuple(cls.STATE + column for column in scalars))

    def __init__(self, width: int, scalar_columns: tuple[int, ...] = ()) -> None:
        self.width = width
        self._flips = np.ones(width)
        self._flips[list(scalar_columns)] = 0.0
        self.keys = np.empty(0, dtype=np.int64)
        self.data = np.empty((0, width))
        self.valid = np.empty(0, dtype=np.int8)  # kind of warm start (contact.narrow.WARM_*)
        self.sign = np.empty(0, dtype=np.int8)  # +1 where the pair is listed lower id first, else -1

    def rebuild(self, ids_i: np.ndarray, ids_j: np.ndarray) -> None:
        """Map the stored rows onto a new pair list (ids of each pair's two rows)."""
        keys = pair_keys(ids_i, ids_j)
        sign = np.where(ids_i < ids_j, 1, -1).astype(np.int8)
        data = np.zeros((len(keys), self.width))
        valid = np.zeros(len(keys), dtype=np.int8)
        hit, src = match_keys(self.keys, keys)
        # stored in the old listing's orientation: undo the old sign, apply the new one
        flip = (self.sign[src] * sign[hit])[:, None]
        data[hit] = self.data[src] * np.where(self._flips > 0.0, flip, 1.0)
        valid[hit] = self.valid[src]
        self.keys, self.data, self.valid, self.sign = keys, data, valid, sign

    def table(self) -> tuple[np.ndarray, np.ndarray]:
        """(keys, rows) for migration with the particles (sqdem.comm.GhostComm.migrate): each
        row is the data, the warm-start kind and the listing sign, as doubles."""
        return self.keys, np.column_stack([self.data, self.valid, self.sign]).reshape(-1, self.width + 2)

    def set_table(self, keys: np.ndarray, rows: np.ndarray) -> None:
        """Replace the stored rows by a :meth:`table` (mapped onto the pair list by the next rebuild)."""
        self.keys, self.data = keys.astype(np.int64), np.ascontiguousarray(rows[:, : self.width])
        self.valid, self.sign = rows[:, self.width].astype(np.int8), rows[:, self.width + 1].astype(np.int8)

    def snapshot(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name).copy() for name in ("keys", "data", "valid", "sign")}

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        self.keys, self.data = snap["keys"].astype(np.int64), widened(snap["data"], self.width, "pair history")
        self.valid, self.sign = snap["valid"].astype(np.int8), snap["sign"].astype(np.int8)
