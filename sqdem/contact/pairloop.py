"""The per-step pair loop: the narrow phase over a neighbour list, in parallel, with
per-pair warm starts and statistics; and ``overlapping``, the same test for insertion."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .._jit import kernel
from ..neighbor import PAIR_INDEX
from .narrow import (
    APART,
    PATH_BOUNDING_SPHERE,
    PATH_BOXES,
    PATH_FOLLOWED,
    PATH_KEPT_APART,
    PATH_SOLVED,
    PATH_SPHERES,
    SEPARATED,
    TOUCHING,
    VERIFY_INTERVAL,
    WARM_NONE,
    WARM_NORMAL,
    WARM_SEPARATING,
    sphere_contact,
    superquadric_pair,
)
from .slots import DETECT_CHUNKS, ContactSlots, chunk_run, put
from .support import is_sphere

# --- the per-step pair loop ---------------------------------------------------------------
# per-pair flag bits
FLAG_FALLBACK = 1
FLAG_REJECTED_SPHERE = 2
FLAG_REJECTED_OBB = 4
FLAG_UNCONVERGED = 8  # even the fallback hit its evaluation cap (never seen in tests)


@njit(cache=True, error_model="numpy", inline="always")
def stagger(keys, k):
    """Phase of pair (or wall contact) k in the checks made every VERIFY_INTERVAL steps:
    the sum of the two ids in its key ``(id_a << 32) | id_b``, so that the schedule is the
    same whatever the listing order (serial and MPI runs agree); k where keys is empty."""
    if keys.shape[0] > k:
        return (keys[k] >> 32) + (keys[k] & 0xFFFFFFFF)
    return k


#: columns of detect_pairs' counts (the pipeline adds them to the run's statistics by these names)
COUNT_NAMES = ("contacts", "newton_iterations", "rejected_bounding_sphere", "rejected_obb", "fallbacks", "unconverged",
               "contacts_made", "contacts_broken", "followed", "kept_apart", "full_solves")  # fmt: skip
N_COUNTS = len(COUNT_NAMES)
_NO_KEYS = np.empty(0, dtype=np.int64)
_NO_ITERATIONS = np.empty(0, dtype=np.int32)
_NO_FLAGS = np.empty(0, dtype=np.int8)


def _detect_pairs(pairs_i, pairs_j, x, q, semi_axes, blockiness, radius, history, valid, iterations, flags, counts,
                  step, keys, records, slot_pair, slot_base, fill, resume, slot_of):  # fmt: skip
    """Narrow phase over a pair list (rows into the store), chunk by chunk (contact.slots):
    each touching pair k gets a slot of the table (records, slot_pair, slot_base, fill,
    resume, slot_of: slots.SlotArrays' fields, as arrays: written through a record's
    fields, Numba 0.68's threaded variant dropped the writes) holding its record (overlap,
    normal, point) and its index, and slot_of[k] its place in its chunk's run (-1: apart).
    A chunk starts at resume[c] and stops when its run is full (resume[c]: the next pair)
    or at its end. Newton iterations[k] and FLAG_* bits flags[k] are kept
    where these two arrays are not empty; history[k, :3] is the warm start of kind
    valid[k] (WARM_*), overwritten by this step's normal or separating direction (and
    valid[k] by its kind), and history[k, 3:] the contact's state, zeroed when the pair is
    apart. ``step`` staggers the full verification of persisting contacts
    (VERIFY_INTERVAL), with each pair's phase from its ids ``keys[k]``
    (contact.history.pair_keys; the pair's index where empty). counts (DETECT_CHUNKS,
    N_COUNTS) int64 accumulates the statistics of each chunk."""
    n = pairs_i.shape[0]
    per_pair = iterations.shape[0] >= n and flags.shape[0] >= n
    for c in prange(DETECT_CHUNKS):
        scratch = np.empty((15, 4))
        record = np.empty(13)
        first, end, base, capacity, filled = chunk_run(n, c, slot_base, fill, resume)
        stop = end
        for k in range(first, end):
            if filled == capacity:  # the run is full: resume here in a larger one
                stop = k
                break
            i = pairs_i[k]
            j = pairs_j[k]
            si = (semi_axes[i, 0], semi_axes[i, 1], semi_axes[i, 2], blockiness[i, 0], blockiness[i, 1])
            sj = (semi_axes[j, 0], semi_axes[j, 1], semi_axes[j, 2], blockiness[j, 0], blockiness[j, 1])
            if is_sphere(si) and is_sphere(sj):
                # spheres without the general routine (tuples, not array views: see below)
                it, fallback, unconverged = 0, False, False
                hit, rejected = sphere_contact((x[i, 0], x[i, 1], x[i, 2]), (x[j, 0], x[j, 1], x[j, 2]), si[0], sj[0],
                                               record)  # fmt: skip
                path = PATH_BOUNDING_SPHERE if rejected else PATH_SPHERES
                status = TOUCHING if hit else APART
                if hit:
                    history[k, 0] = record[1]
                    history[k, 1] = record[2]
                    history[k, 2] = record[3]
            else:
                # positions, orientations and the warm start as tuples, not array views: the
                # support functions are called many times per pair, and a view argument costs
                # reference counting at every call (measured: 725 vs 411 ns per g evaluation)
                status, it, fallback, unconverged, path, wx, wy, wz = superquadric_pair(
                    (x[i, 0], x[i, 1], x[i, 2]), (q[i, 0], q[i, 1], q[i, 2], q[i, 3]), si, radius[i],
                    (x[j, 0], x[j, 1], x[j, 2]), (q[j, 0], q[j, 1], q[j, 2], q[j, 3]), sj, radius[j],
                    (history[k, 0], history[k, 1], history[k, 2]), valid[k], scratch, record,
                    (stagger(keys, k) + step) % VERIFY_INTERVAL == 0,
                )  # fmt: skip
                hit = status == TOUCHING
                if hit or status == SEPARATED:  # next step's warm start
                    history[k, 0] = wx
                    history[k, 1] = wy
                    history[k, 2] = wz
            rej_sphere, rej_obb = path == PATH_BOUNDING_SPHERE, path == PATH_BOXES
            was_touching = valid[k] == WARM_NORMAL
            valid[k] = WARM_NORMAL if hit else (WARM_SEPARATING if status == SEPARATED else WARM_NONE)
            if per_pair:
                iterations[k] = it
                flags[k] = (FLAG_FALLBACK if fallback else 0) | (FLAG_REJECTED_SPHERE if rej_sphere else 0) | (
                    FLAG_REJECTED_OBB if rej_obb else 0) | (FLAG_UNCONVERGED if unconverged else 0)  # fmt: skip
            if hit:
                counts[c, 0] += 1
                put(records, slot_pair, slot_of, base, filled, k, record)
                filled += 1
            else:
                slot_of[k] = -1
                for col in range(3, history.shape[1]):
                    history[k, col] = 0.0  # a pair that separates forgets its contact state
            counts[c, 1] += it
            counts[c, 2] += rej_sphere
            counts[c, 3] += rej_obb
            counts[c, 4] += fallback
            counts[c, 5] += unconverged
            counts[c, 6] += hit and not was_touching
            counts[c, 7] += was_touching and not hit
            counts[c, 8] += path == PATH_FOLLOWED
            counts[c, 9] += path == PATH_KEPT_APART
            counts[c, 10] += path == PATH_SOLVED
        fill[c] = filled
        resume[c] = stop


detect_pairs = kernel(_detect_pairs)


def detect(pairs_i, pairs_j, x, q, semi_axes, blockiness, radius, history, valid, slots: ContactSlots, step: int = 0,
           keys=_NO_KEYS, iterations=_NO_ITERATIONS, flags=_NO_FLAGS) -> np.ndarray:  # fmt: skip
    """The narrow phase over a pair list into the contact table ``slots`` (compacted:
    slots [0, slots.m) hold the contacts in pair order); the arguments as detect_pairs'.
    Returns the statistics (N_COUNTS,) int64 (COUNT_NAMES)."""
    n = len(pairs_i)
    counts = np.zeros((DETECT_CHUNKS, N_COUNTS), dtype=np.int64)
    slots.fill_by(n, lambda table: detect_pairs(n, pairs_i, pairs_j, x, q, semi_axes, blockiness, radius, history,
                                                valid, iterations, flags, counts, step, keys, *table.arrays()))
    return counts.sum(axis=0)


def overlapping(rows_i, rows_j, x, q, semi_axes, blockiness, radius) -> np.ndarray:
    """Whether each pair of rows (i, j) overlaps (the pair loop's exact test, cold-started,
    without statistics or state): the test insertion asks. x (n, 3) m, q (n, 4), semi_axes
    (n, 3) m, blockiness (n, 2), radius (n,) bounding radii (m)."""
    m = len(rows_i)
    if m == 0:
        return np.empty(0, dtype=np.bool_)
    slots = ContactSlots()
    detect(np.asarray(rows_i, dtype=PAIR_INDEX), np.asarray(rows_j, dtype=PAIR_INDEX), x, q, semi_axes, blockiness,
           radius, np.zeros((m, 3)), np.zeros(m, dtype=np.int8), slots)  # fmt: skip
    return slots.slot_of >= 0
