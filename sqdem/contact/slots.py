"""The contact table: one slot per touching pair, sized to the contacts, not to the pairs.

The narrow phase (contact.pairloop) works through the pair list in DETECT_CHUNKS fixed
chunks, in parallel; chunk c writes the records of its touching pairs into its own run of
slots, [base[c], base[c] + fill[c]), in pair order. How many pairs of a chunk touch is
known only afterwards, so each chunk's run is sized from last step's count
(SLOT_GROWTH, SLOT_SLACK). A chunk whose run is full stops before its next pair and says
where (resume[c]); the table then grows that run and the chunk goes on from there. Pairs
are independent, so a resumed chunk gives exactly what an uninterrupted one would, and
the result does not depend on the thread count. Finally ``compact`` closes the gaps
between the runs: slots [0, m) hold the contacts in pair order, ``slot_of[k]`` is pair k's
slot (-1: apart).

Per slot: the record (overlap (m), normal i -> j, contact point (m), normal force (N)),
the pair index, and the force loop's loads (force on j (N), the law's moment on j (N m)),
which the gather turns into each particle's force and torque.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit

from ..neighbor import PAIR_INDEX

#: the narrow phase works in this many chunks of the pair list (a fixed number, so that
#: the result does not depend on the thread count)
DETECT_CHUNKS = 16

#: columns of a slot's record
RECORD_OVERLAP = 0  # m
RECORD_NORMAL = 1  # 3 columns, unit, i -> j
RECORD_POINT = 4  # 3 columns, m
RECORD_FORCE = 7  # the normal force (N), written by the force loop
RECORD_WIDTH = 8
#: the geometry the narrow phase writes: the first GEOMETRY_WIDTH columns
GEOMETRY_WIDTH = 7
#: columns of a slot's loads: the contact force on j (N), then the law's moment on j (N m)
LOAD_FORCE = 0
LOAD_MOMENT = 3
LOAD_WIDTH = 6

#: a chunk's run of slots is sized to this factor of last step's contacts in it, plus
#: SLOT_SLACK slots: contacts come and go slowly (the drum benchmark makes 0.03 % of its
#: contacts per step, the beds 0.01 %), so a run rarely fills; one that does doubles (plus
#: the slack) and its chunk resumes
SLOT_GROWTH = 1.1
SLOT_SLACK = 4
#: the table is reallocated smaller when it holds more than this factor of the slots asked for
#: (a table that grew from a first guess keeps at most this; 1.5 kept the sphere bed's at
#: 1.59 slots per contact, 1.25 brings it to 1.12; contacts fluctuate by a few per cent
#: from step to step, so it rarely reallocates)
SLOT_SHRINK = 1.25
#: contacts per listed pair assumed where nothing is known yet (a first step): about a
#: dense bed's (0.4-0.5 in the benchmarks), so a first step rarely resumes
FIRST_GUESS = 0.5

#: what the narrow-phase kernel reads and writes of the table
SlotArrays = namedtuple("SlotArrays", ["records", "pair", "base", "fill", "resume", "slot_of"])


def chunk_bounds(n_pairs: int) -> np.ndarray:
    """Pair index where each chunk starts, and n_pairs: (DETECT_CHUNKS + 1,) int64."""
    return np.arange(DETECT_CHUNKS + 1, dtype=np.int64) * n_pairs // DETECT_CHUNKS


@njit(cache=True, error_model="numpy", inline="always")
def chunk_run(n_pairs, c, slot_base, fill, resume):
    """Chunk c's work in a detection pass: (its first pair to do, its end, its run's first
    slot and capacity, the slots filled so far)."""
    return resume[c], (c + 1) * n_pairs // DETECT_CHUNKS, slot_base[c], slot_base[c + 1] - slot_base[c], fill[c]


@njit(cache=True, error_model="numpy", inline="always")
def put(records, slot_pair, slot_of, base, filled, k, record):
    """Pair k's contact (record[:GEOMETRY_WIDTH]) into the next slot of its chunk's run
    (base + filled; slot_of[k] = filled until compact); returns the slot."""
    slot = base + filled
    for col in range(GEOMETRY_WIDTH):
        records[slot, col] = record[col]
    slot_pair[slot] = k
    slot_of[k] = filled
    return slot


@njit(cache=True, error_model="numpy")
def _compact(records, pair, loads, base, fill, slot_of, bounds):
    """Close the gaps between the chunks' runs (in ascending order: a run only moves down)
    and make slot_of absolute; returns the number of contacts."""
    start = 0
    for c in range(fill.shape[0]):
        b = base[c]
        if b != start:
            for t in range(fill[c]):
                for col in range(RECORD_WIDTH):
                    records[start + t, col] = records[b + t, col]
                for col in range(LOAD_WIDTH):
                    loads[start + t, col] = loads[b + t, col]
                pair[start + t] = pair[b + t]
        if start != 0:
            for k in range(bounds[c], bounds[c + 1]):
                if slot_of[k] >= 0:
                    slot_of[k] += start
        start += fill[c]
    return start


class ContactSlots:
    """The contact table of a pair list (see the module docstring)."""

    def __init__(self) -> None:
        self.records = np.empty((0, RECORD_WIDTH))
        self.loads = np.empty((0, LOAD_WIDTH))
        self.pair = np.empty(0, dtype=PAIR_INDEX)
        self.slot_of = np.empty(0, dtype=np.int32)
        self.base = np.zeros(DETECT_CHUNKS + 1, dtype=np.int64)
        self.fill = np.zeros(DETECT_CHUNKS, dtype=np.int64)
        self.resume = np.zeros(DETECT_CHUNKS, dtype=np.int64)
        self.bounds = chunk_bounds(0)
        #: contacts after compact (slots [0, m))
        self.m = 0
        self._n_pairs = 0
        #: detection passes resumed after a run filled (diagnostics)
        self.regrowths = 0

    def start(self, n_pairs: int) -> None:
        """Lay out the runs for a detection over n_pairs pairs: each chunk's run from its
        contacts last step (or, over a new pair list, its share of last step's contacts)."""
        bounds = chunk_bounds(n_pairs)
        pairs = np.diff(bounds)
        if n_pairs == self._n_pairs:
            expected = self.fill.astype(float)
        else:
            expected = pairs * (self.m / self._n_pairs if self._n_pairs else FIRST_GUESS)
        self._layout(np.minimum(pairs, np.ceil(SLOT_GROWTH * expected).astype(np.int64) + SLOT_SLACK))
        if len(self.slot_of) != n_pairs:
            self.slot_of = np.empty(n_pairs, dtype=np.int32)
        self.bounds, self._n_pairs, self.m = bounds, n_pairs, 0
        self.fill[:] = 0
        self.resume[:] = bounds[:-1]

    def _layout(self, capacity: np.ndarray, keep: bool = False) -> None:
        """Runs of ``capacity`` slots per chunk; with ``keep``, each chunk's filled slots move
        to its new run."""
        base = np.zeros(DETECT_CHUNKS + 1, dtype=np.int64)
        np.cumsum(capacity, out=base[1:])
        total = int(base[-1])
        if total > len(self.records) or total * SLOT_SHRINK < len(self.records) or keep:
            old_records, old_loads, old_pair, old_base = self.records, self.loads, self.pair, self.base
            self.records = np.empty((total, RECORD_WIDTH))
            self.loads = np.empty((total, LOAD_WIDTH))
            self.pair = np.empty(total, dtype=PAIR_INDEX)
            if keep:
                for c in range(DETECT_CHUNKS):
                    f, a, b = int(self.fill[c]), int(old_base[c]), int(base[c])
                    self.records[b : b + f] = old_records[a : a + f]
                    self.loads[b : b + f] = old_loads[a : a + f]
                    self.pair[b : b + f] = old_pair[a : a + f]
        self.base = base

    def fill_by(self, n_pairs: int, detection_pass) -> int:
        """Detect over n_pairs pairs into the table: ``detection_pass(self)`` runs a
        chunked kernel over the table's arrays (it reads them from ``self`` at each call:
        growing a run replaces them), again while a chunk stopped with its run full;
        then compact. Returns the number of contacts."""
        self.start(n_pairs)
        detection_pass(self)
        while self.grow_full():  # a chunk whose run of slots filled resumes in a larger one
            detection_pass(self)
        return self.compact()

    def arrays(self) -> SlotArrays:
        return SlotArrays(self.records, self.pair, self.base, self.fill, self.resume, self.slot_of)

    def grow_full(self) -> bool:
        """After a detection pass: grow the runs of the chunks that stopped full (doubled,
        plus the slack, at most their pairs); False when every chunk has finished."""
        stopped = self.resume < self.bounds[1:]
        if not stopped.any():
            return False
        capacity = np.diff(self.base)
        pairs = np.diff(self.bounds)
        grown = np.maximum(2 * capacity[stopped] + SLOT_SLACK, capacity[stopped] + 1)  # (a stopped chunk has
        capacity[stopped] = np.minimum(pairs[stopped], grown)  # more pairs than slots: it always progresses)
        self._layout(capacity, keep=True)
        self.regrowths += 1
        return True

    def compact(self) -> int:
        """Slots [0, m) hold the contacts in pair order (records and, where the sphere loop
        wrote them already, loads); slot_of their slots. Returns m."""
        self.m = int(_compact(self.records, self.pair, self.loads, self.base, self.fill, self.slot_of, self.bounds))
        return self.m

    def forget(self) -> None:
        """No contacts (the particles changed since the detection)."""
        self.m = 0

    def nbytes(self) -> int:
        return sum(a.nbytes for a in (self.records, self.loads, self.pair, self.slot_of))


@njit(cache=True, error_model="numpy")
def deepest_slot(m, records, pair, pairs_i, pairs_j, semi_axes):
    """The deepest of the table's first m contacts relative to the particles' size: (its
    overlap over the smaller of the two particles' smallest semi-axes, its slot), or
    (0, -1); pairs_i, pairs_j: the pair list's rows, semi_axes (rows, 3) m. About 3 ns a
    contact: cheap enough for every step (sqdem.health)."""
    worst, at = 0.0, -1
    for k in range(m):
        p = pair[k]
        i, j = pairs_i[p], pairs_j[p]
        size = min(semi_axes[i, 0], semi_axes[i, 1], semi_axes[i, 2], semi_axes[j, 0], semi_axes[j, 1], semi_axes[j, 2])
        r = records[k, RECORD_OVERLAP] / size
        if r > worst:
            worst, at = r, k
    return worst, at


@njit(cache=True, error_model="numpy")
def deepest_single(overlap, rows, semi_axes):
    """As deepest_slot for contacts of one particle each (walls): overlap (m) and row per
    contact; returns (the largest overlap over the particle's smallest semi-axis, its
    contact) or (0, -1)."""
    worst, at = 0.0, -1
    for k in range(overlap.shape[0]):
        i = rows[k]
        r = overlap[k] / min(semi_axes[i, 0], semi_axes[i, 1], semi_axes[i, 2])
        if r > worst:
            worst, at = r, k
    return worst, at
