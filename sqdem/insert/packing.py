"""Random sequential packing without overlaps (exact: pairs whose bounding spheres
overlap go to the superquadric contact test), its templates' sequence and random streams."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from ..contact.pairloop import overlapping
from ..rotation import axis_angle_to_quat, quat_multiply, random_quaternions
from ..shape import Superquadric
from .regions import Box, Region, _check_region, _check_rng, _count


class InsertionError(ValueError):
    """The requested particles do not fit (see :func:`pack`). Attributes: ``requested``,
    ``placed``, ``solid_fraction`` (sum of requested particle volumes / region volume)."""

    def __init__(self, message: str, requested: int = 0, placed: int = 0, solid_fraction: float = float("nan")):
        super().__init__(message)
        self.requested = requested
        self.placed = placed
        self.solid_fraction = solid_fraction


# ---------------------------------------------------------------------------------------
# Results and existing particles
# ---------------------------------------------------------------------------------------
@dataclass
class Inserted:
    """Particles to insert: ``positions`` (n, 3) m, ``orientations`` (n, 4) unit
    quaternions (scalar first, body -> world), ``template`` (n,) indices into
    ``templates``, ``velocities`` (n, 3) m/s."""

    positions: np.ndarray
    orientations: np.ndarray
    template: np.ndarray
    templates: tuple[Superquadric, ...] = field(default=())
    velocities: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.velocities is None:
            self.velocities = np.zeros_like(self.positions)

    def __len__(self) -> int:
        return len(self.positions)

    @property
    def shapes(self) -> list[Superquadric]:
        """The shape of each particle."""
        return [self.templates[t] for t in self.template]


class Orientation:
    """How inserted particles are oriented (body -> world unit quaternions, scalar first).

    ``Orientation.of(spec)`` accepts:
      - ``"random"``: uniform on SO(3) (the Haar measure; the default);
      - ``"identity"`` or a unit quaternion (4 numbers): every particle the same (aligned);
      - ``{"axis": (x, y, z)}``, optionally with ``"quaternion": q``: q (default the
        identity) followed by a turn by a uniform random angle about the world axis (all
        particles share that axis: cylinders standing, tablets lying flat in any yaw).

    The overlap test of :func:`pack` and :class:`~sqdem.insert.Pour` is done on these final
    orientations."""

    def __init__(self, kind: str, quaternion: np.ndarray, axis: np.ndarray | None = None) -> None:
        self.kind, self.quaternion, self.axis = kind, quaternion, axis

    @classmethod
    def of(cls, spec: Any) -> Orientation:
        if isinstance(spec, Orientation):
            return spec
        if isinstance(spec, str):
            if spec == "random":
                return cls("random", np.array([1.0, 0.0, 0.0, 0.0]))
            if spec == "identity":
                return cls("fixed", np.array([1.0, 0.0, 0.0, 0.0]))
            raise ValueError(f"orientation = {spec!r} is out of range: it must be 'random', 'identity', a unit "
                             "quaternion (4 numbers) or {'axis': (x, y, z)}")  # fmt: skip
        if isinstance(spec, dict):
            unknown = set(spec) - {"axis", "quaternion"}
            if unknown or "axis" not in spec:
                raise ValueError(f"orientation = {spec!r} is out of range: a table needs 'axis' (and optionally "
                                 "'quaternion'), nothing else")  # fmt: skip
            axis = np.asarray(spec["axis"], dtype=float)
            if axis.shape != (3,) or not np.all(np.isfinite(axis)) or not np.any(axis):
                raise ValueError(f"orientation axis = {spec['axis']!r} is out of range: it must be 3 finite numbers, "
                                 "not all zero")  # fmt: skip
            q0 = cls.of(spec.get("quaternion", "identity")).quaternion
            return cls("axis", q0, axis / np.linalg.norm(axis))
        q = np.asarray(spec, dtype=float)
        if q.shape != (4,) or not np.all(np.isfinite(q)) or abs(float(np.linalg.norm(q)) - 1.0) > 1e-6:
            raise ValueError(f"orientation = {spec!r} is out of range: a quaternion must be 4 finite numbers of "
                             "norm 1 (within 1e-6)")  # fmt: skip
        return cls("fixed", q / np.linalg.norm(q))

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """(n, 4) orientations; only 'random' and 'axis' draw from ``rng``."""
        if self.kind == "random":
            return random_quaternions(n, rng)
        if self.kind == "fixed":
            return np.tile(self.quaternion, (n, 1))
        turn = axis_angle_to_quat(np.tile(self.axis, (n, 1)), rng.uniform(0.0, 2.0 * math.pi, n))
        return quat_multiply(turn, np.broadcast_to(self.quaternion, (n, 4)))

    def __repr__(self) -> str:
        if self.kind == "random":
            return "Orientation('random')"
        axis = None if self.axis is None else self.axis.tolist()
        return f"Orientation({self.kind!r}, {self.quaternion.tolist()}, axis={axis})"


def _empty(templates) -> Inserted:
    return Inserted(np.empty((0, 3)), np.empty((0, 4)), np.empty(0, dtype=np.int64), tuple(templates))


def _shape_rows(shapes: Sequence[Superquadric], name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(k, 5) rows (a, b, c, e1, e2), bounding radii (m) and inscribed radii (m)."""
    for i, s in enumerate(shapes):
        if not isinstance(s, Superquadric):
            raise ValueError(f"{name}[{i}] = {s!r} must be a sqdem.Superquadric")
    rows = np.array([[*s.semi_axes, *s.blockiness] for s in shapes], dtype=float).reshape(-1, 5)
    radius = np.array([s.bounding_radius for s in shapes], dtype=float)
    return rows, radius, rows[:, :3].min(axis=1)


def _existing_arrays(existing, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, ...]:
    """Normalise ``existing`` (see :func:`pack`) to x (k, 3), q (k, 4), rows (k, 5),
    bounding radius (k,), inscribed radius (k,) of the particles whose bounding spheres
    reach into the box [lo, hi] (m)."""
    if existing is None:
        return np.empty((0, 3)), np.empty((0, 4)), np.empty((0, 5)), np.empty(0), np.empty(0)
    if isinstance(existing, Inserted):
        x, q = existing.positions, existing.orientations
        rows_t, rad_t, inr_t = _shape_rows(existing.templates, "existing.templates")
        idx = np.asarray(existing.template, dtype=np.int64)
    elif all(hasattr(existing, a) for a in ("x", "q", "semi_axes", "blockiness")):  # e.g. a ParticleStore
        x, q = np.asarray(existing.x, float).reshape(-1, 3), np.asarray(existing.q, float).reshape(-1, 4)
        rows = np.concatenate([np.asarray(existing.semi_axes, float).reshape(-1, 3),
                               np.asarray(existing.blockiness, float).reshape(-1, 2)], axis=1)  # fmt: skip
        if len(rows) == len(x) == len(q):  # shapes only for the rows near the box (|r| <= |(a, b, c)|)
            reach = np.linalg.norm(rows[:, :3], axis=1)[:, None]
            near = np.all((x > lo - reach) & (x < hi + reach), axis=1)
            x, q, rows = x[near], q[near], rows[near]
        if len(rows) == 0:
            rows_t = np.empty((0, 5))
            idx = np.empty(0, dtype=np.int64)
        else:
            rows_t, idx = np.unique(rows, axis=0, return_inverse=True)
        shapes = [Superquadric(tuple(r[:3]), tuple(r[3:])) for r in rows_t]
        rows_t, rad_t, inr_t = _shape_rows(shapes, "existing shapes")
        idx = np.asarray(idx, dtype=np.int64).ravel()
    elif isinstance(existing, tuple | list) and len(existing) == 3:
        x, q, shapes = existing
        if (isinstance(shapes, tuple | list) and len(shapes) == 2 and not isinstance(shapes[0], Superquadric)
                and isinstance(shapes[0], Sequence)):  # fmt: skip
            templates, idx = shapes
            rows_t, rad_t, inr_t = _shape_rows(list(templates), "existing templates")
            idx = np.asarray(idx)
        else:
            shapes = list(shapes)
            rows_t, rad_t, inr_t = _shape_rows(shapes, "existing shapes")
            idx = np.arange(len(shapes))
    else:
        raise ValueError(f"existing = {type(existing).__name__} must be None, an Inserted, a (positions, "
                         "orientations, shapes) tuple or an object with x, q, semi_axes, blockiness (a "
                         "ParticleStore)")  # fmt: skip
    x = np.asarray(x, dtype=float).reshape(-1, 3)
    q = np.asarray(q, dtype=float).reshape(-1, 4)
    idx = np.asarray(idx).ravel()
    k = len(x)
    if len(q) != k or len(idx) != k:
        raise ValueError(f"existing has {k} positions, {len(q)} orientations and {len(idx)} shapes; they must match")
    if k and (not np.issubdtype(idx.dtype, np.integer) or idx.min() < 0 or idx.max() >= len(rows_t)):
        raise ValueError(f"existing template indices must be integers in [0, {len(rows_t) - 1}]")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(q))):
        raise ValueError("existing positions and orientations must be finite")
    idx = idx.astype(np.int64)
    rad = rad_t[idx]
    near = np.all((x > lo - rad[:, None]) & (x < hi + rad[:, None]), axis=1)
    idx = idx[near]
    return x[near], q[near], rows_t[idx], rad_t[idx], inr_t[idx]


def _reach_box(region: Region, templates) -> tuple[np.ndarray, np.ndarray]:
    """The region's bounding box grown by the largest bounding radius (m): a particle
    whose bounding sphere stays outside it cannot touch one placed in the region."""
    lo, hi = region.bounds()
    r = max(t.bounding_radius for t in templates)
    return lo - r, hi + r


def _check_templates(templates) -> tuple[Superquadric, ...]:
    if isinstance(templates, Superquadric):
        templates = [templates]
    templates = tuple(templates)
    if not templates:
        raise ValueError("templates = () is out of range: it must hold at least one sqdem.Superquadric")
    _shape_rows(templates, "templates")
    return templates


def _check_fractions(fractions, n_templates: int) -> np.ndarray:
    if fractions is None:
        return np.full(n_templates, 1.0 / n_templates)
    f = np.asarray(fractions, dtype=float)
    if f.shape != (n_templates,) or not np.all(np.isfinite(f)) or np.any(f < 0.0) or f.sum() <= 0.0:
        raise ValueError(f"fractions = {fractions!r} is out of range: it must hold {n_templates} finite values >= 0 "
                         "with a sum > 0 (number fractions, normalised here)")  # fmt: skip
    return f / f.sum()


def _check_fit(region: Region, templates, used) -> None:
    for t in np.flatnonzero(used):
        r = templates[t].bounding_radius
        if r > region.inradius:
            raise InsertionError(f"template {t} ({templates[t]!r}, bounding radius {r:.4g} m) cannot fit in "
                                 f"{region!r}: its bounding sphere needs a margin of {r:.4g} m but the region's "
                                 f"inradius is {region.inradius:.4g} m")  # fmt: skip


# ---------------------------------------------------------------------------------------
# The placement engine: random sequential insertion in batches
# ---------------------------------------------------------------------------------------
_BATCH_CANDIDATES = 4096  # most candidates tested per batch


_MAX_CANDIDATES_PER_PARTICLE = 64  # per batch


_TARGET_SURVIVORS = 2.0  # candidates per particle per batch aim at this many that fit


@njit(cache=True, error_model="numpy")
def _kill_cells(alive, lo, h, x, rho):
    """alive[i, j, k] = False for every cell whose centre is within rho[p] of x[p]."""
    nx, ny, nz = alive.shape
    for p in range(x.shape[0]):
        r = rho[p]
        i0 = max(int(math.floor((x[p, 0] - r - lo[0]) / h - 0.5)), 0)
        i1 = min(int(math.ceil((x[p, 0] + r - lo[0]) / h - 0.5)), nx - 1)
        j0 = max(int(math.floor((x[p, 1] - r - lo[1]) / h - 0.5)), 0)
        j1 = min(int(math.ceil((x[p, 1] + r - lo[1]) / h - 0.5)), ny - 1)
        k0 = max(int(math.floor((x[p, 2] - r - lo[2]) / h - 0.5)), 0)
        k1 = min(int(math.ceil((x[p, 2] + r - lo[2]) / h - 0.5)), nz - 1)
        for i in range(i0, i1 + 1):
            dx = lo[0] + (i + 0.5) * h - x[p, 0]
            for j in range(j0, j1 + 1):
                dy = lo[1] + (j + 0.5) * h - x[p, 1]
                for k in range(k0, k1 + 1):
                    dz = lo[2] + (k + 0.5) * h - x[p, 2]
                    if dx * dx + dy * dy + dz * dz < r * r:
                        alive[i, j, k] = False


_GRID_SWITCH = 0.5  # start the void grid once fewer candidates than this fit


_GRID_CELLS_PER_INRADIUS = 2.5  # cell size = smallest inscribed radius / this


_GRID_MAX_CELLS = 4_000_000


_GRID_DRAW_ROUNDS = 100  # rejection rounds for candidates of larger margins than the grid's


class _VoidGrid:
    """Cells (cubes of side h) over the centre domain; a cell is dead when every point of
    it is certain to be rejected: farther outside the region than any centre may be, or
    within inr_j + inr_min of a placed centre j (the inscribed balls of any two
    superquadrics at that distance overlap, whatever the orientations). Candidates drawn
    uniformly from the live cells are uniform on a superset of the free space, so
    rejecting them exactly keeps the insertion exact and wastes fewer attempts."""

    def __init__(self, region: Region, margin_min: float, inr_min: float) -> None:
        lo, hi = region.bounds()
        self.lo = lo + margin_min
        size = np.maximum(hi - lo - 2.0 * margin_min, 0.0)
        h = inr_min / _GRID_CELLS_PER_INRADIUS
        if np.prod(np.ceil(size / h) + 1.0) > _GRID_MAX_CELLS:
            h = float(np.prod(size + h) / _GRID_MAX_CELLS) ** (1.0 / 3.0)
        self.h = h
        self.dims = np.maximum(np.ceil(size / h).astype(np.int64), 1)
        self.alive = np.ones(tuple(self.dims), dtype=bool)
        self.inr_min = inr_min
        half_diag = 0.5 * math.sqrt(3.0) * h
        if not isinstance(region, Box):  # the box's centre domain is the grid itself
            nx, ny, nz = self.dims
            ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
            for k in range(nz):
                c = self.lo + (np.stack([ix, iy, np.full_like(ix, k)], axis=-1) + 0.5) * h
                self.alive[:, :, k] = region._contains(c, np.full(ix.shape, margin_min - half_diag))
        self._live = None

    def kill(self, x: np.ndarray, inr: np.ndarray) -> None:
        """Mark the cells certainly covered by particles at x (k, 3) with inscribed radii inr."""
        rho = inr + self.inr_min - 0.5 * math.sqrt(3.0) * self.h  # cell centre within rho: whole cell covered
        keep = rho > 0.0
        x, rho = x[keep], rho[keep]
        if len(x) == 0:
            return
        _kill_cells(self.alive, self.lo, self.h, np.ascontiguousarray(x), rho)
        self._live = None

    @property
    def useful(self) -> bool:
        """Whether a cell can be covered at all (not with cells as large as the particles)."""
        return 2.0 * self.inr_min > 0.5 * math.sqrt(3.0) * self.h

    def sample(self, region: Region, rng: np.random.Generator, margin: np.ndarray):
        """Points (n, 3) uniform on the live cells within the region shrunk by margin (one
        per entry) and a mask of those drawn (a few rounds of rejection; the rest count as
        failed attempts); None when no cell is alive."""
        if self._live is None:
            self._live = np.flatnonzero(self.alive)
        if len(self._live) == 0:
            return None
        n = len(margin)
        out = np.empty((n, 3))
        out[:] = self.lo
        todo = np.arange(n)
        for _ in range(_GRID_DRAW_ROUNDS):
            if not len(todo):
                break
            pick = self._live[rng.integers(0, len(self._live), len(todo))]
            cell = np.stack(np.unravel_index(pick, tuple(self.dims)), axis=1)
            p = self.lo + (cell + rng.random((len(todo), 3))) * self.h
            ok = region._contains(p, margin[todo])
            out[todo[ok]] = p[ok]
            todo = todo[~ok]
        drawn = np.ones(n, dtype=bool)
        drawn[todo] = False
        return out, drawn


class _Placer:
    """Placed particles (existing first) in flat arrays, with candidate scratch rows after
    them, a k-d tree over most of the placed centres and a small one over recent ones."""

    def __init__(self, ex, n_new, rows_t, rad_t, inr_t, orientation: Orientation):
        self.orientation = orientation
        ex_x, ex_q, ex_rows, ex_rad, ex_inr = ex  # already only those near the region
        k = len(ex_x)
        cap = k + n_new + _BATCH_CANDIDATES
        self.x = np.zeros((cap, 3))
        self.q = np.zeros((cap, 4))
        self.q[:, 0] = 1.0
        self.semi = np.ones((cap, 3))
        self.blk = np.full((cap, 2), 2.0)
        self.rad = np.zeros(cap)
        self.inr = np.zeros(cap)
        self.x[:k], self.q[:k] = ex_x, ex_q
        self.semi[:k], self.blk[:k] = ex_rows[:, :3], ex_rows[:, 3:]
        self.rad[:k], self.inr[:k] = ex_rad, ex_inr
        self.n = k  # placed rows [0, n)
        self.scratch = k + n_new  # candidate rows [scratch, scratch + C)
        self.rows_t, self.rad_t, self.inr_t = rows_t, rad_t, inr_t
        self.grid: _VoidGrid | None = None
        self.n_main = 0
        self.main = None
        self.recent = None
        self._rebuild()

    def _rebuild(self) -> None:
        if self.n - self.n_main > max(64, self.n_main // 4) or self.main is None:
            self.n_main = self.n
            self.main = cKDTree(self.x[: self.n]) if self.n else None
            self.recent = None
        elif self.n > self.n_main:
            self.recent = cKDTree(self.x[self.n_main : self.n])

    def detect(self, rows_i: np.ndarray, rows_j: np.ndarray) -> np.ndarray:
        """Exact contact test for pairs of rows: True where they overlap."""
        return overlapping(rows_i, rows_j, self.x, self.q, self.semi, self.blk, self.rad)

    def start_grid(self, region, queue_templates: np.ndarray) -> None:
        """Switch to drawing candidates from a void grid (see :class:`_VoidGrid`)."""
        used = np.unique(queue_templates)
        grid = _VoidGrid(region, float(self.rad_t[used].min()), float(self.inr_t[used].min()))
        if grid.useful:
            self.grid = grid
            grid.kill(self.x[: self.n], self.inr[: self.n])

    def candidates(self, region, rng, templ: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Draw candidates of the given templates into the scratch rows; returns their rows
        and a mask of those drawn (None: the void grid says nothing can fit)."""
        c = len(templ)
        rows = self.scratch + np.arange(c)
        drawn = np.ones(c, dtype=bool)
        if self.grid is None:
            self.x[rows] = region._sample(rng, c, self.rad_t[templ])
        else:
            got = self.grid.sample(region, rng, self.rad_t[templ])
            if got is None:
                return None
            self.x[rows], drawn = got
        self.q[rows] = self.orientation.draw(rng, c)
        self.semi[rows], self.blk[rows] = self.rows_t[templ, :3], self.rows_t[templ, 3:]
        self.rad[rows], self.inr[rows] = self.rad_t[templ], self.inr_t[templ]
        return rows, drawn

    def free(self, rows: np.ndarray) -> np.ndarray:
        """Mask: candidates (rows) that overlap no placed particle."""
        ok = np.ones(len(rows), dtype=bool)
        if self.n == 0 or len(rows) == 0:
            return ok
        tree_c = cKDTree(self.x[rows])
        reach = float(self.rad[rows].max() + self.rad[: self.n].max())
        ci, pj, dist = [], [], []
        for tree, offset in ((self.main, 0), (self.recent, self.n_main)):
            if tree is None:
                continue
            sdm = tree_c.sparse_distance_matrix(tree, reach, output_type="ndarray")
            i, j, d = sdm["i"].astype(np.int64), sdm["j"].astype(np.int64) + offset, sdm["v"]
            sum_r = self.rad[rows[i]] + self.rad[j]
            close = d < sum_r  # farther pairs cannot touch
            certain = d < self.inr[rows[i]] + self.inr[j]  # inscribed balls overlap: no need to ask
            ok[i[certain]] = False
            ask = close & ~certain
            ci.append(i[ask])
            pj.append(j[ask])
            dist.append(d[ask] / sum_r[ask])
        if ci:
            i, j, d = np.concatenate(ci), np.concatenate(pj), np.concatenate(dist)
            # closest neighbours first: most rejections need one exact test, not all of them
            order = np.lexsort((d, i))
            i, j = i[order], j[order]
            first = np.r_[0, np.flatnonzero(np.diff(i)) + 1]
            rank = np.arange(len(i)) - np.repeat(first, np.diff(np.r_[first, len(i)]))
            for stage in (rank == 0, rank == 1, rank > 1):
                sel = stage & ok[i]
                ok[i[sel][self.detect(rows[i[sel]], j[sel])]] = False
        return ok

    def conflicts(self, rows: np.ndarray, owner: np.ndarray) -> np.ndarray:
        """(m, 2) index pairs into ``rows`` of candidates of different particles that overlap."""
        if len(rows) < 2:
            return np.empty((0, 2), dtype=np.int64)
        tree = cKDTree(self.x[rows])
        pairs = tree.query_pairs(2.0 * float(self.rad[rows].max()), output_type="ndarray").astype(np.int64)
        a, b = pairs[:, 0], pairs[:, 1]
        ra, rb = rows[a], rows[b]
        d = np.linalg.norm(self.x[ra] - self.x[rb], axis=1)
        keep = (owner[a] != owner[b]) & (d < self.rad[ra] + self.rad[rb])
        a, b, ra, rb, d = a[keep], b[keep], ra[keep], rb[keep], d[keep]
        hit = d < self.inr[ra] + self.inr[rb]
        ask = ~hit
        hit[ask] = self.detect(ra[ask], rb[ask])
        out = np.stack([a[hit], b[hit]], axis=1)
        return out[np.lexsort((out[:, 1], out[:, 0]))]

    def accept(self, rows: np.ndarray) -> np.ndarray:
        """Move candidate rows into the placed set; returns their new rows."""
        new = self.n + np.arange(len(rows))
        for arr in (self.x, self.q, self.semi, self.blk, self.rad, self.inr):
            arr[new] = arr[rows]
        self.n += len(rows)
        self._rebuild()
        if self.grid is not None:
            self.grid.kill(self.x[new], self.inr[new])
        return new


def _place(region, templates, queue_templates, rng, existing, max_attempts,
           orientation: Orientation) -> tuple[np.ndarray, np.ndarray, int, int]:  # fmt: skip
    """Place particles in queue order (template index per queue position) by random
    sequential insertion. Returns (positions, orientations, count, fitted): the first
    ``count`` queue positions, all placed; count < len(queue) when the particle at
    position count ran out of attempts (later ones that happened to fit are dropped;
    ``fitted`` counts them all).

    Each batch takes the first P pending particles and draws c candidates for each (fewer
    when its attempts run out); candidates that overlap a placed particle are dropped
    (bounding spheres through k-d trees, then exact detection); of the rest, each particle
    in queue order takes its first candidate that overlaps no candidate taken before it in
    the batch. Earlier queue positions never have fewer attempts left than later ones, so
    the particle that runs out first in queue order ends the placed prefix.
    """
    n = len(queue_templates)
    rows_t, rad_t, inr_t = _shape_rows(templates, "templates")
    placer = _Placer(existing, n, rows_t, rad_t, inr_t, orientation)
    row_of = np.full(n, -1, dtype=np.int64)
    attempts = np.zeros(n, dtype=np.int64)
    pending = np.arange(n)
    free_fraction = 1.0  # estimated chance that a candidate overlaps no placed particle
    window = 32  # particles per batch, adapted to the conflicts within a batch
    failed = n
    grid_tried = False
    while len(pending):
        per = int(np.clip(math.ceil(_TARGET_SURVIVORS / free_fraction), 1, _MAX_CANDIDATES_PER_PARTICLE))
        p_count = int(max(1, min(len(pending), window, _BATCH_CANDIDATES // per)))
        batch = pending[:p_count]
        cp = np.minimum(per, max_attempts - attempts[batch])
        owner = np.repeat(batch, cp)
        got = placer.candidates(region, rng, queue_templates[owner])
        if got is None:  # no room left anywhere: every particle in the batch fails
            failed = int(batch[0])
            break
        rows, drawn = got
        ok = placer.free(rows) & drawn
        free_fraction = max((np.count_nonzero(ok) + 0.5) / (len(rows) + 1.0), 1e-3)
        surv = np.flatnonzero(ok)
        conflicts = placer.conflicts(rows[surv], owner[surv])
        # greedy choice in candidate order (= queue order, then draw order)
        partners: dict[int, list[int]] = {}
        for a, b in conflicts:
            partners.setdefault(int(b), []).append(int(a))
        taken = np.zeros(len(surv), dtype=bool)
        done = set()
        for k in range(len(surv)):
            o = int(owner[surv[k]])
            if o in done or any(taken[a] for a in partners.get(k, ())):
                continue
            taken[k] = True
            done.add(o)
        if len(surv) > 1:
            lost = 1.0 - np.count_nonzero(taken) / max(len({int(owner[s]) for s in surv}), 1)
            window = max(1, window // 2) if lost > 0.2 else min(2 * window, 1024) if lost < 0.05 else window
        chosen = surv[taken]
        new_rows = placer.accept(rows[chosen])
        row_of[owner[chosen]] = new_rows
        attempts[batch] += cp
        out = (row_of[batch] < 0) & (attempts[batch] >= max_attempts)
        if np.any(out):
            failed = int(batch[out].min())
            break
        pending = pending[row_of[pending] < 0]
        if not grid_tried and free_fraction < _GRID_SWITCH and len(pending):
            grid_tried = True
            placer.start_grid(region, queue_templates[pending])
            free_fraction = 1.0
    r = row_of[:failed]
    return placer.x[r].copy(), placer.q[r].copy(), failed, int(np.count_nonzero(row_of >= 0))


# ---------------------------------------------------------------------------------------
# Public packing
# ---------------------------------------------------------------------------------------
def _apportion(n: int, fractions: np.ndarray) -> np.ndarray:
    """Integer counts summing to n, each within 1 of n * fraction (largest remainders)."""
    exact = n * fractions
    counts = np.floor(exact).astype(np.int64)
    rest = n - int(counts.sum())
    order = np.argsort(-(exact - counts), kind="stable")
    counts[order[:rest]] += 1
    return counts


def pack(
    region: Region,
    templates: Sequence[Superquadric],
    n: int,
    rng: np.random.Generator,
    fractions=None,
    existing: Any = None,
    max_attempts_per_particle: int = 2000,
    orientation: Any = "random",
) -> Inserted:
    """Place ``n`` particles at random, without overlaps, entirely inside ``region``.

    templates : the shapes; fractions : number fractions per template (default equal;
        >= 0, sum > 0, normalised). The counts are fixed first (largest remainders, each
        within 1 of n * fraction), then the particles are placed largest volume first.
    rng : every draw (positions uniform in the region, orientations) comes from it; the
        same seed gives a bit-identical result.
    orientation : see :class:`Orientation` ("random": uniform on SO(3), the default;
        "identity" or a quaternion: all aligned; {"axis": ...}: random about an axis). The
        overlap test is done on the particles as oriented.
    existing : particles to avoid (they are not returned): None, an :class:`Inserted`, a
        tuple (positions (k, 3) m, orientations (k, 4), shapes) with shapes one
        Superquadric per particle or a pair (template list, index array (k,)), or an
        object with arrays ``x, q, semi_axes, blockiness`` (a ParticleStore).

    Inside means the particle's bounding sphere is inside (conservative). No overlaps:
    pairs whose bounding spheres overlap are tested exactly (contact detection); farther
    pairs cannot touch. Returns an :class:`Inserted` in placement order (zero velocities).
    Raises :class:`InsertionError` when a particle finds no room in
    ``max_attempts_per_particle`` random tries. Once the region gets crowded, tries are
    drawn only where no placed particle's inscribed ball rules them out (a void grid), so
    a try is a genuine chance; this is still exact random sequential insertion.
    Random sequential insertion saturates: 2000 rounded cubes (e = 4) in a cubic box reach
    a solid fraction of about 0.25 with 200 tries and 0.3 with 2e4; spheres about 0.30
    with 200 and 0.335 with 2000.
    """
    region = _check_region(region)
    templates = _check_templates(templates)
    n = _count("n", n)
    _check_rng(rng)
    max_attempts = _count("max_attempts_per_particle", max_attempts_per_particle)
    if max_attempts < 1:
        raise ValueError(f"max_attempts_per_particle = {max_attempts} is out of range: it must be an integer >= 1")
    f = _check_fractions(fractions, len(templates))
    orientation = Orientation.of(orientation)
    counts = _apportion(n, f)
    _check_fit(region, templates, counts > 0)
    ex = _existing_arrays(existing, *_reach_box(region, templates))
    if n == 0:
        return _empty(templates)
    volumes = np.array([t.volume for t in templates])
    radii = np.array([t.bounding_radius for t in templates])
    order = np.lexsort((np.arange(len(templates)), -radii, -volumes))  # largest volume first
    queue = np.repeat(order, counts[order])
    x, q, count, placed = _place(region, templates, queue, rng, ex, max_attempts, orientation)
    if count < n:
        phi = float(counts @ volumes) / region.volume
        inside = region.contains(ex[0]) if len(ex[0]) else np.zeros(0, dtype=bool)
        ex_phi = float(np.sum(4.0 / 3.0 * math.pi * ex[4][inside] ** 3)) / region.volume
        extra = f" (plus at least {ex_phi:.2g} from existing particles centred in it)" if ex_phi > 0 else ""
        raise InsertionError(
            f"cannot place {n} particles in {region!r} (volume {region.volume:.4g} m^3): placed {placed} after "
            f"{max_attempts} attempts each; the request needs a solid fraction of {phi:.2g}{extra}, random "
            "sequential insertion reaches about 0.2-0.3 with 200 attempts per particle and at most about 0.3-0.35 "
            "with many more (less for elongated shapes and small regions: each bounding sphere must fit inside); "
            "use a larger region, fewer particles, a larger max_attempts_per_particle or lattice()",
            requested=n, placed=placed, solid_fraction=phi,
        )  # fmt: skip
    return Inserted(x, q, queue.astype(np.int64), templates)


def insertion_rng(seed: int, *keys: int) -> np.random.Generator:
    """``np.random.default_rng([seed, *keys])``: an independent stream per (seed, keys),
    all non-negative integers. Independent of the process count: every process draws the
    same stream and keeps what it owns."""
    for i, v in enumerate((seed, *keys)):
        _count("seed" if i == 0 else f"keys[{i - 1}]", v)
    return np.random.default_rng([int(seed), *map(int, keys)])


# ---------------------------------------------------------------------------------------
# Pouring
# ---------------------------------------------------------------------------------------
_GOLDEN = 0.6180339887498949  # (sqrt 5 - 1) / 2


def _sequence_templates(m: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    """Template of the poured particle number m: frac(m * golden) binned by the cumulative
    fractions. Low discrepancy: every prefix of the sequence holds each template within
    a few particles of its fraction; and it depends on m alone (restart-safe)."""
    u = np.mod(np.asarray(m, dtype=np.float64) * _GOLDEN + 0.5 * _GOLDEN, 1.0)
    edges = np.cumsum(fractions)[:-1]
    return np.minimum(np.searchsorted(edges, u, side="right"), len(fractions) - 1).astype(np.int64)
