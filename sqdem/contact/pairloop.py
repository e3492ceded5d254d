"""The per-step pair loop: the narrow phase over a neighbour list, in parallel, with
per-pair warm starts and statistics; and ``overlapping``, the same test for insertion."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .._jit import kernel
from ..neighbor import PAIR_INDEX
from .history import PairHistory
from .laws.records import STATE_RADIUS, STATE_WIDTH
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
               "contacts_made", "contacts_broken", "followed", "kept_apart", "full_solves",
               "bounded_apart")  # (narrow.PATH_BOUNDED_APART)  # fmt: skip
N_COUNTS = len(COUNT_NAMES)
_NO_KEYS = np.empty(0, dtype=np.int64)
_NO_ITERATIONS = np.empty(0, dtype=np.int32)
_NO_FLAGS = np.empty(0, dtype=np.int8)

# --- the motion bound ----------------------------------------------------------------------
# A pair found apart with a separating direction n, g(n) = -m < 0, stays apart while its two
# bodies have moved less than m in all: g(n) changes by at most the motion of the centres
# plus that of the body points the rotations carry (|h(R'^T n) - h(R^T n)| <= ||R' - R|| r),
# and the particles' ``travel`` (sqdem.integrate) bounds exactly that. So the pair keeps,
# in its history's BUDGET column, travel_i + travel_j + m at that evaluation, and is apart
# without any evaluation while travel_i + travel_j stays below it (PATH_BOUNDED_APART).
# Travel counts the integrator's motion only: what moves the surfaces otherwise (growth,
# Simulation.scale_particles; a box's strain, scale_box) drops every budget first
# (ContactPipeline.forget_separations).
#: the history column of the budget (m): a contact's held radius, unused while apart
BUDGET = PairHistory.STATE + STATE_RADIUS
#: relative round-off taken off the margin m, of the pair's size and coordinates (m): g is
#: a few operations on values of that size, each good to 2^-53; the periodic shift of a
#: ghost and the wrap of a coordinate round at that size too
MARGIN_ROUNDOFF = 1e-13
#: relative round-off taken off the budget: the sums of travel it is compared with
BUDGET_ROUNDOFF = 1e-14


@njit(cache=True, error_model="numpy", inline="always")
def budget(g, travel_i, travel_j, xi, xj, ri, rj):
    """The travel budget (m) of a pair found apart along a direction with g (m, <= 0), or
    0 (none) where the margin is within round-off; xi, xj its centres (m), ri, rj its bounding
    radii (m)."""
    size = ri + rj
    for d in range(3):
        size += abs(xi[d]) + abs(xj[d])
    margin = -g - MARGIN_ROUNDOFF * size
    total = travel_i + travel_j
    if margin <= 0.0 or not total < math.inf:  # (infinite travel: the bound is off)
        return 0.0
    return (total + margin) * (1.0 - BUDGET_ROUNDOFF)


def _detect_pairs(pairs_i, pairs_j, x, q, semi_axes, blockiness, radius, travel, history, valid, iterations, flags,
                  counts, step, keys, records, slot_pair, slot_base, fill, resume, slot_of):  # fmt: skip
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
    apart but for the motion bound's budget (BUDGET; travel (n,) m: the particles' travel,
    sqdem.integrate). ``step`` staggers the full verification of persisting contacts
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
            if valid[k] == WARM_SEPARATING and travel[i] + travel[j] < history[k, BUDGET]:
                # still apart by the motion bound: nothing to evaluate, nothing changes
                slot_of[k] = -1
                if per_pair:
                    iterations[k] = 0
                    flags[k] = 0
                counts[c, 11] += 1
                continue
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
                if not was_touching:
                    history[k, BUDGET] = 0.0  # (a budget until now: a new contact's state starts at 0)
            else:
                slot_of[k] = -1
                for col in range(3, history.shape[1]):
                    history[k, col] = 0.0  # a pair that separates forgets its contact state
                if status == SEPARATED:
                    history[k, BUDGET] = budget(record[0], travel[i], travel[j], (x[i, 0], x[i, 1], x[i, 2]),
                                                (x[j, 0], x[j, 1], x[j, 2]), radius[i], radius[j])  # fmt: skip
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


def detect(pairs_i, pairs_j, x, q, semi_axes, blockiness, radius, travel, history, valid, slots: ContactSlots,
           step: int = 0, keys=_NO_KEYS, iterations=_NO_ITERATIONS, flags=_NO_FLAGS) -> np.ndarray:  # fmt: skip
    """The narrow phase over a pair list into the contact table ``slots`` (compacted:
    slots [0, slots.m) hold the contacts in pair order); the arguments as detect_pairs'.
    Returns the statistics (N_COUNTS,) int64 (COUNT_NAMES)."""
    n = len(pairs_i)
    width = PairHistory.STATE + STATE_WIDTH
    if history.shape != (n, width) or len(travel) < len(x):
        raise ValueError(f"history must be ({n}, {width}) (warm start and contact state) and travel one per row of"
                         f" x; got {history.shape} and {len(travel)} for {len(x)} rows")  # fmt: skip
    counts = np.zeros((DETECT_CHUNKS, N_COUNTS), dtype=np.int64)
    slots.fill_by(n, lambda table: detect_pairs(n, pairs_i, pairs_j, x, q, semi_axes, blockiness, radius, travel,
                                                history, valid, iterations, flags, counts, step, keys,
                                                *table.arrays()))  # fmt: skip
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
           radius, np.zeros(len(x)), np.zeros((m, PairHistory.STATE + STATE_WIDTH)), np.zeros(m, dtype=np.int8),
           slots)  # fmt: skip
    return slots.slot_of >= 0
