"""Broad phase: multi-level cell binning and a Verlet pair list with skin.

A pair (i, j) is listed when the bounding spheres, grown by the skin, overlap:
|x_i - x_j| < R_i + R_j + skin (R the circumscribed radius, the corrected eq. 5). The
list stays valid until some particle has moved more than skin/2 since it was built
(bounding spheres do not care about rotation).

Binning is multi-level, so polydispersity does not make the search quadratic: particles
are grouped into levels by radius (each level spans a factor of 2), each level has its
own grid with cells of 2 R_max(level) + skin, and a particle searches each level at or
above its own (same level: higher row index only) over the cells its grown sphere can
reach. The cost is linear in the number of particles for any size distribution with a
bounded number of levels (at most MAX_LEVELS; wider distributions share the last level).
(The idea is LAMMPS' / LIGGGHTS' "neigh_modify multi".)

Rows [0, n_local) are owned particles, rows after them ghosts (periodic images or
copies from other subdomains). Pairs of two ghosts are never listed; a local-ghost pair
is listed only when the local particle's id is smaller than the ghost's, so that a pair
across a periodic boundary (seen twice, once from each side) is listed exactly once.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

MAX_LEVELS = 6
#: dtype of the pair list's row indices and of the incidence entries 2 k + side: 32 bits
#: halve the list's memory; they hold up to MAX_PAIRS pairs (build raises beyond)
PAIR_INDEX = np.int32
MAX_PAIRS = (np.iinfo(PAIR_INDEX).max - 1) // 2


@njit(cache=True, error_model="numpy")
def _max_displacement_sq(n, x, x_build):
    m = 0.0
    for i in range(n):
        d = 0.0
        for k in range(3):
            t = x[i, k] - x_build[i, k]
            d += t * t
        if d > m:
            m = d
    return m


@njit(cache=True, error_model="numpy")
def _bin_level(x, members, lo, cell, dims, order_out, start_out):
    """Counting sort of the rows ``members`` into the cells of one level's grid.
    start_out has prod(dims) + 1 entries; order_out the rows sorted by cell."""
    ncell = dims[0] * dims[1] * dims[2]
    counts = np.zeros(ncell + 1, dtype=np.int64)
    cid = np.empty(members.shape[0], dtype=np.int64)
    for k in range(members.shape[0]):
        i = members[k]
        c = 0
        for d in range(3):
            t = int((x[i, d] - lo[d]) / cell)
            t = min(max(t, 0), dims[d] - 1)
            c = c * dims[d] + t
        cid[k] = c
        counts[c + 1] += 1
    for c in range(ncell):
        counts[c + 1] += counts[c]
    start_out[:] = counts
    fill = counts[:-1].copy()
    for k in range(members.shape[0]):
        order_out[fill[cid[k]]] = members[k]
        fill[cid[k]] += 1


@njit(cache=True, error_model="numpy")
def _scan_pairs(i, x, radius, ids, level, n_local, skin, lo, n_levels, cells, dims_all, starts, start_off, orders,
                order_off, rmax_level, out_j, write):  # fmt: skip
    """Visit the candidates of row i; write them to out_j when ``write``; return count."""
    count = 0
    li = level[i]
    i_local = i < n_local
    for lb in range(li, n_levels):
        cell = cells[lb]
        reach = radius[i] + rmax_level[lb] + skin
        d1, d2 = dims_all[lb, 1], dims_all[lb, 2]
        a0, a1 = _cell_range(x[i, 0], reach, lo[0], cell, dims_all[lb, 0])
        b0, b1 = _cell_range(x[i, 1], reach, lo[1], cell, d1)
        g0, g1 = _cell_range(x[i, 2], reach, lo[2], cell, d2)
        for a in range(a0, a1 + 1):
            for b in range(b0, b1 + 1):
                for c in range(g0, g1 + 1):
                    cidx = (a * d1 + b) * d2 + c
                    s0 = starts[start_off[lb] + cidx]
                    s1 = starts[start_off[lb] + cidx + 1]
                    for s in range(s0, s1):
                        j = orders[order_off[lb] + s]
                        if lb == li and j <= i:
                            continue
                        j_local = j < n_local
                        if not i_local and not j_local:
                            continue
                        if i_local != j_local:
                            # across a boundary: keep it where the local id is smaller
                            if i_local and ids[i] > ids[j]:
                                continue
                            if j_local and ids[j] > ids[i]:
                                continue
                        cut = radius[i] + radius[j] + skin
                        r2 = 0.0
                        for d in range(3):
                            t = x[i, d] - x[j, d]
                            r2 += t * t
                        if r2 < cut * cut:
                            if write:
                                out_j[count] = j
                            count += 1
    return count


@njit(cache=True, error_model="numpy", inline="always")
def _cell_range(xi, reach, lo, cell, dims):
    c0 = min(max(int(math.floor((xi - reach - lo) / cell)), 0), dims - 1)
    c1 = min(max(int(math.floor((xi + reach - lo) / cell)), 0), dims - 1)
    return c0, c1


@njit(cache=True, error_model="numpy", parallel=True)
def _build_pairs(x, radius, ids, level, n_local, n_total, skin, lo, n_levels, cells, dims_all, starts, start_off,
                 orders, order_off, rmax_level):  # fmt: skip
    counts = np.zeros(n_total + 1, dtype=np.int64)
    dummy = np.empty(0, dtype=PAIR_INDEX)
    for i in prange(n_total):
        counts[i + 1] = _scan_pairs(i, x, radius, ids, level, n_local, skin, lo, n_levels, cells, dims_all, starts,
                                    start_off, orders, order_off, rmax_level, dummy, False)  # fmt: skip
    for i in range(n_total):
        counts[i + 1] += counts[i]
    total = counts[n_total]
    pi = np.empty(total, dtype=PAIR_INDEX)
    pj = np.empty(total, dtype=PAIR_INDEX)
    for i in prange(n_total):
        lo_k = counts[i]
        hi_k = counts[i + 1]
        if hi_k > lo_k:
            _scan_pairs(i, x, radius, ids, level, n_local, skin, lo, n_levels, cells, dims_all, starts, start_off,
                        orders, order_off, rmax_level, pj[lo_k:hi_k], True)  # fmt: skip
            for k in range(lo_k, hi_k):
                pi[k] = i
    return pi, pj


@njit(cache=True, error_model="numpy")
def _incidence(n_rows, pairs_i, pairs_j):
    """For each row, the pairs it is in: entries[offsets[r]:offsets[r + 1]] = 2 k + side
    (side 0: the row is pair k's i, 1: its j), in ascending k (a counting sort)."""
    offsets = np.zeros(n_rows + 1, dtype=np.int64)
    for k in range(pairs_i.shape[0]):
        offsets[pairs_i[k] + 1] += 1
        offsets[pairs_j[k] + 1] += 1
    for r in range(n_rows):
        offsets[r + 1] += offsets[r]
    fill = offsets[:-1].copy()
    entries = np.empty(2 * pairs_i.shape[0], dtype=PAIR_INDEX)
    for k in range(pairs_i.shape[0]):
        entries[fill[pairs_i[k]]] = 2 * k
        fill[pairs_i[k]] += 1
        entries[fill[pairs_j[k]]] = 2 * k + 1
        fill[pairs_j[k]] += 1
    return offsets, entries


class NeighborList:
    """Verlet pair list over a ParticleStore's locals and ghosts (see module docstring).

    skin : m, > 0. After :meth:`build`, ``pairs_i``, ``pairs_j`` hold row indices.
    """

    def __init__(self, skin: float) -> None:
        skin = float(skin)
        if not math.isfinite(skin) or skin <= 0.0:
            raise ValueError(f"neighbor skin = {skin!r} is out of range: it must be finite and > 0 (m)")
        self.skin = skin
        self.pairs_i = np.empty(0, dtype=PAIR_INDEX)
        self.pairs_j = np.empty(0, dtype=PAIR_INDEX)
        self._x_build = np.empty((0, 3))
        self.builds = 0
        # per row (locals and ghosts): the pairs it is in (see _incidence), so that forces
        # can be gathered per particle in parallel without races
        self.offsets = np.zeros(1, dtype=np.int64)
        self.entries = np.empty(0, dtype=PAIR_INDEX)

    def snapshot(self) -> dict[str, np.ndarray]:
        """The pair list and the positions it was built at (for checkpoints)."""
        return {"skin": np.array([self.skin]), "pairs_i": self.pairs_i.copy(), "pairs_j": self.pairs_j.copy(),
                "x_build": self._x_build.copy(), "builds": np.array([self.builds], dtype=np.int64)}  # fmt: skip

    @classmethod
    def from_snapshot(cls, snap: dict[str, np.ndarray], n_rows: int) -> NeighborList:
        """The list a snapshot holds, over a store of n_rows rows (locals and ghosts)."""
        nb = cls(float(snap["skin"][0]))
        nb.pairs_i, nb.pairs_j = snap["pairs_i"].astype(PAIR_INDEX), snap["pairs_j"].astype(PAIR_INDEX)
        nb._x_build = snap["x_build"].copy()
        nb.builds = int(snap["builds"][0])
        nb.offsets, nb.entries = _incidence(int(n_rows), nb.pairs_i, nb.pairs_j)
        return nb

    def needs_rebuild(self, store) -> bool:
        """True when some local particle moved more than skin/2 since the last build."""
        n = store.n_local
        if self._x_build.shape[0] != n:
            return True
        return _max_displacement_sq(n, store.full("x"), self._x_build) > (0.5 * self.skin) ** 2

    def build(self, store) -> None:
        n_total, n_local = store.n_total, store.n_local
        self._x_build = store.array("x").copy()
        self.builds += 1
        if n_total == 0:
            self.pairs_i = self.pairs_j = np.empty(0, dtype=PAIR_INDEX)
            self.offsets, self.entries = _incidence(0, self.pairs_i, self.pairs_j)
            return
        x = store.array("x", ghosts=True)
        radius = store.array("bounding_radius", ghosts=True)
        r_max = float(radius.max())
        # levels: [r_max/2, r_max] -> 0, [r_max/4, r_max/2) -> 1, ...
        level = np.minimum(np.floor(np.log2(r_max / radius)).astype(np.int64), MAX_LEVELS - 1)
        used = np.unique(level)
        remap = np.full(MAX_LEVELS, -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        level = remap[level]
        n_levels = len(used)
        lo = x.min(axis=0) - 1e-9
        extent = np.maximum(x.max(axis=0) + 1e-9 - lo, 1e-300)
        cells = np.empty(n_levels)
        rmax_level = np.empty(n_levels)
        dims_all = np.empty((n_levels, 3), dtype=np.int64)
        members_by_level = []
        for lv in range(n_levels):
            members = np.flatnonzero(level == lv)
            members_by_level.append(members)
            rmax_level[lv] = radius[members].max()
            cell = 2.0 * rmax_level[lv] + self.skin
            # keep the grid no larger than ~ 8 cells per member (sparse boxes)
            while np.prod(np.maximum(np.ceil(extent / cell), 1)) > 8 * len(members) + 27:
                cell *= 1.5
            cells[lv] = cell
            dims_all[lv] = np.maximum(np.ceil(extent / cell).astype(np.int64), 1)
        start_off = np.zeros(n_levels + 1, dtype=np.int64)
        order_off = np.zeros(n_levels + 1, dtype=np.int64)
        for lv in range(n_levels):
            start_off[lv + 1] = start_off[lv] + int(np.prod(dims_all[lv])) + 1
            order_off[lv + 1] = order_off[lv] + len(members_by_level[lv])
        starts = np.empty(start_off[-1], dtype=np.int64)
        orders = np.empty(order_off[-1], dtype=np.int64)
        for lv in range(n_levels):
            _bin_level(x, members_by_level[lv], lo, cells[lv], dims_all[lv], orders[order_off[lv] : order_off[lv + 1]],
                       starts[start_off[lv] : start_off[lv + 1]])  # fmt: skip
        self.pairs_i, self.pairs_j = _build_pairs(
            x, radius, store.array("id", ghosts=True), level, n_local, n_total, self.skin, lo, n_levels, cells,
            dims_all, starts, start_off, orders, order_off, rmax_level,
        )  # fmt: skip
        if len(self.pairs_i) > MAX_PAIRS:
            n = len(self.pairs_i)
            raise ValueError(f"the pair list has {n} pairs, more than the {MAX_PAIRS} that 32-bit indices hold "
                             "(neighbor.PAIR_INDEX): use a smaller neighbor_skin or more MPI ranks")  # fmt: skip
        self.offsets, self.entries = _incidence(n_total, self.pairs_i, self.pairs_j)
