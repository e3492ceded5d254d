"""The per-step pair loop: the narrow phase over a neighbour list, in parallel, with
per-pair warm starts and statistics; and ``overlapping``, the same test for insertion."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .._jit import kernel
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
from .support import is_sphere

# --- the per-step pair loop ---------------------------------------------------------------
# per-pair flag bits
FLAG_FALLBACK = 1
FLAG_REJECTED_SPHERE = 2
FLAG_REJECTED_OBB = 4
FLAG_UNCONVERGED = 8  # even the fallback hit its evaluation cap (never seen in tests)
#: detect_pairs works in this many chunks of the pair list (one scratch array and one row
#: of counts each; a fixed number, so the result does not depend on the thread count)
DETECT_CHUNKS = 16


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


def _detect_pairs(pairs_i, pairs_j, x, q, semi_axes, blockiness, radius, history, valid, out, touching, iterations,
                  flags, counts, step, keys):  # fmt: skip
    """Narrow phase over a pair list (rows into the store). Per pair k: touching[k],
    out[k, :7] (overlap, normal, point, as superquadric_pair's first 7; written only
    where touching), Newton iterations[k] and FLAG_* bits flags[k] (skipped when these
    two arrays are empty, as in the step loop); history[k, :3] is the warm start of kind
    valid[k] (WARM_*), overwritten by this step's normal or separating direction (and
    valid[k] by its kind), and
    history[k, 3:] the contact's state, zeroed when the pair is apart. ``step`` staggers
    the full verification of persisting contacts (VERIFY_INTERVAL), with each pair's phase
    from its ids ``keys[k]`` (contact.history.pair_keys; the pair's index where empty).
    counts (DETECT_CHUNKS, N_COUNTS) int64 receives the statistics of each chunk."""
    n = pairs_i.shape[0]
    per_pair = iterations.shape[0] >= n and flags.shape[0] >= n
    for c in prange(DETECT_CHUNKS):
        scratch = np.empty((15, 4))
        record = np.empty(13)
        for col in range(N_COUNTS):
            counts[c, col] = 0
        for k in range(c * n // DETECT_CHUNKS, (c + 1) * n // DETECT_CHUNKS):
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
            touching[k] = hit
            was_touching = valid[k] == WARM_NORMAL
            valid[k] = WARM_NORMAL if hit else (WARM_SEPARATING if status == SEPARATED else WARM_NONE)
            if per_pair:
                iterations[k] = it
                flags[k] = (FLAG_FALLBACK if fallback else 0) | (FLAG_REJECTED_SPHERE if rej_sphere else 0) | (
                    FLAG_REJECTED_OBB if rej_obb else 0) | (FLAG_UNCONVERGED if unconverged else 0)  # fmt: skip
            if hit:
                counts[c, 0] += 1
                for col in range(7):
                    out[k, col] = record[col]
            else:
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


detect_pairs = kernel(_detect_pairs)


@njit(cache=True, error_model="numpy")
def compact_contacts(touching, pairs_i, pairs_j, ids, out):
    """The touching entries of a pair loop's results, in one pass: (pair indices k, rows
    i and j, ids i and j, records (m, 7) = overlap, normal, point from out[k, :7])."""
    m = 0
    for k in range(touching.shape[0]):
        m += touching[k]
    index = np.empty(m, dtype=np.int64)
    rows_i = np.empty(m, dtype=np.int64)
    rows_j = np.empty(m, dtype=np.int64)
    ids_i = np.empty(m, dtype=ids.dtype)
    ids_j = np.empty(m, dtype=ids.dtype)
    records = np.empty((m, 7))
    c = 0
    for k in range(touching.shape[0]):
        if touching[k]:
            i, j = pairs_i[k], pairs_j[k]
            index[c], rows_i[c], rows_j[c], ids_i[c], ids_j[c] = k, i, j, ids[i], ids[j]
            for col in range(7):
                records[c, col] = out[k, col]
            c += 1
    return index, rows_i, rows_j, ids_i, ids_j, records


def overlapping(rows_i, rows_j, x, q, semi_axes, blockiness, radius) -> np.ndarray:
    """Whether each pair of rows (i, j) overlaps (the pair loop's exact test, cold-started,
    without statistics or state): the test insertion asks. x (n, 3) m, q (n, 4), semi_axes
    (n, 3) m, blockiness (n, 2), radius (n,) bounding radii (m)."""
    m = len(rows_i)
    touching = np.empty(m, dtype=np.bool_)
    if m == 0:
        return touching
    no_per_pair = np.empty(0, dtype=np.int32), np.empty(0, dtype=np.int8)
    detect_pairs(m, np.asarray(rows_i, dtype=np.int64), np.asarray(rows_j, dtype=np.int64), x, q, semi_axes,
                 blockiness, radius, np.zeros((m, 3)), np.zeros(m, dtype=np.int8), np.empty((m, 7)), touching,
                 *no_per_pair, np.empty((DETECT_CHUNKS, N_COUNTS), dtype=np.int64), 0,
                 np.empty(0, dtype=np.int64))  # fmt: skip
    return touching
