"""Particle insertion: regions, lattices, random non-overlapping packings, pouring.

Everything here is independent of :class:`~sqdem.Simulation`: functions return arrays
(positions m, unit quaternions scalar first, template indices, velocities m/s) that the
caller adds to its particle store.

* Regions :class:`Box`, :class:`Cylinder`, :class:`Sphere`: ``volume`` (m^3),
  ``bounds()``, ``contains(points, margin)``, exact uniform ``sample(rng, n, margin)``.
* :func:`lattice`: simple-cubic sites inside a region.
* :func:`pack`: random sequential insertion without overlaps. A particle is inside the
  region when its *bounding sphere* is (conservative: a blocky or elongated particle
  could sit closer to the boundary). Overlaps are exact: pairs whose bounding spheres
  overlap go to the superquadric contact detection.
* :class:`Pour`: rate-based insertion for a simulation loop, restart-safe.

Reproducibility: every random draw comes from the ``numpy.random.Generator`` passed in
(or, for :class:`Pour`, from :func:`insertion_rng`), so one seed gives bit-identical
results.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from .contact.pairloop import overlapping
from .rotation import random_quaternions
from .shape import Superquadric

__all__ = [
    "Box",
    "Cylinder",
    "InsertionError",
    "Inserted",
    "Pour",
    "Region",
    "Sphere",
    "insertion_rng",
    "lattice",
    "pack",
]


class InsertionError(ValueError):
    """The requested particles do not fit (see :func:`pack`). Attributes: ``requested``,
    ``placed``, ``solid_fraction`` (sum of requested particle volumes / region volume)."""

    def __init__(self, message: str, requested: int = 0, placed: int = 0, solid_fraction: float = float("nan")):
        super().__init__(message)
        self.requested = requested
        self.placed = placed
        self.solid_fraction = solid_fraction


# ---------------------------------------------------------------------------------------
# Validation helpers
# ---------------------------------------------------------------------------------------
def _vector(name: str, value, n: int = 3) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} = {value!r} is out of range: it must be a finite {n}-vector")
    return arr


def _positive(name: str, value, unit: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} is out of range: it must be finite and > 0 ({unit})") from None
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} = {v!r} is out of range: it must be finite and > 0 ({unit})")
    return v


def _count(name: str, value) -> int:
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer) or value < 0:
        raise ValueError(f"{name} = {value!r} is out of range: it must be an integer >= 0")
    return int(value)


def _fmt(v) -> str:
    return "(" + ", ".join(f"{float(x):g}" for x in np.atleast_1d(v)) + ")"


def _points(points) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim == 0 or p.shape[-1] != 3:
        raise ValueError(f"points has shape {p.shape}; expected (..., 3) (m)")
    return p


# ---------------------------------------------------------------------------------------
# Regions
# ---------------------------------------------------------------------------------------
class Region:
    """A closed region of space (base class). Margins (m) shrink it: a point is inside
    with margin m when the ball of radius m about it is inside the region."""

    volume: float

    @property
    def inradius(self) -> float:
        """The largest margin (m) that leaves a non-empty region."""
        raise NotImplementedError

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box (lo, hi), m."""
        raise NotImplementedError

    def inner_volume(self, margin: float = 0.0) -> float:
        """Volume (m^3) of the region shrunk by ``margin`` (m)."""
        raise NotImplementedError

    def _contains(self, p: np.ndarray, m: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _sample(self, rng: np.random.Generator, n: int, m: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _margin(self, margin, shape: tuple[int, ...], limit: float | None) -> np.ndarray:
        m = np.asarray(margin, dtype=float)
        try:
            m = np.broadcast_to(m, shape)
        except ValueError:
            raise ValueError(f"margin has shape {np.shape(margin)}; expected a scalar or one value per point "
                             f"{shape}") from None  # fmt: skip
        if m.size:
            bad = ~np.isfinite(m) | (m < 0.0) | ((m > limit) if limit is not None else False)
            if np.any(bad):
                v = float(m[bad].flat[0])
                hi = f"{limit:g}]" if limit is not None else "inf)"
                raise ValueError(f"margin = {v!r} is out of range for {self!r}: it must be finite and in [0, {hi} (m)")
        return m

    def contains(self, points, margin=0.0) -> np.ndarray:
        """Boolean mask: which points (..., 3) (m) lie at least ``margin`` (m; scalar or
        one per point, >= 0) inside the region (boundary included)."""
        p = _points(points)
        return self._contains(p, self._margin(margin, p.shape[:-1], None))

    def sample(self, rng: np.random.Generator, n: int, margin=0.0) -> np.ndarray:
        """(n, 3) points (m), independent and uniform in the region shrunk by ``margin``
        (m; scalar or one per point, in [0, inradius]). Exact (direct formulas)."""
        _check_rng(rng)
        n = _count("n", n)
        return self._sample(rng, n, self._margin(margin, (n,), self.inradius))


class Box(Region):
    """Axis-aligned box [lo, hi] (m)."""

    def __init__(self, lo, hi) -> None:
        self.lo = _vector("Box lo", lo)
        hi_arr = np.asarray(hi, dtype=float)
        if hi_arr.shape != (3,) or not np.all(np.isfinite(hi_arr)) or np.any(hi_arr <= self.lo):
            raise ValueError(f"Box hi = {hi!r} is out of range: it must be a finite 3-vector with every entry "
                             f"> lo = {_fmt(self.lo)} (m)")  # fmt: skip
        self.hi = hi_arr
        self.volume = float(np.prod(self.hi - self.lo))

    @property
    def inradius(self) -> float:
        return float(0.5 * np.min(self.hi - self.lo))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.lo.copy(), self.hi.copy()

    def inner_volume(self, margin: float = 0.0) -> float:
        return float(np.prod(np.maximum(self.hi - self.lo - 2.0 * margin, 0.0)))

    def _contains(self, p, m):
        m = m[..., None]
        return np.all((p >= self.lo + m) & (p <= self.hi - m), axis=-1)

    def _sample(self, rng, n, m):
        u = rng.random((n, 3))
        m = m[:, None]
        return self.lo + m + u * (self.hi - self.lo - 2.0 * m)

    def __repr__(self) -> str:
        return f"Box({_fmt(self.lo)}, {_fmt(self.hi)})"


class Cylinder(Region):
    """Solid circular cylinder: ``center`` (m, the middle of the axis), unit ``axis`` (any
    direction; normalised here), ``radius`` (m) and ``length`` along the axis (m)."""

    def __init__(self, center, axis, radius: float, length: float) -> None:
        self.center = _vector("Cylinder center", center)
        ax = np.asarray(axis, dtype=float)
        norm = float(np.linalg.norm(ax)) if ax.shape == (3,) and np.all(np.isfinite(ax)) else 0.0
        if norm == 0.0 or not math.isfinite(norm):
            raise ValueError(f"Cylinder axis = {axis!r} is out of range: it must be a finite, non-zero 3-vector")
        self.axis = ax / norm
        self.radius = _positive("Cylinder radius", radius, "m")
        self.length = _positive("Cylinder length", length, "m")
        self.volume = math.pi * self.radius**2 * self.length
        # an orthonormal basis (e1, e2) of the cross-section
        helper = np.eye(3)[int(np.argmin(np.abs(self.axis)))]
        e1 = helper - (helper @ self.axis) * self.axis
        self._e1 = e1 / np.linalg.norm(e1)
        self._e2 = np.cross(self.axis, self._e1)

    @property
    def inradius(self) -> float:
        return min(self.radius, 0.5 * self.length)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        u = self.axis
        half = 0.5 * self.length * np.abs(u) + self.radius * np.sqrt(np.maximum(1.0 - u * u, 0.0))
        return self.center - half, self.center + half

    def inner_volume(self, margin: float = 0.0) -> float:
        return math.pi * max(self.radius - margin, 0.0) ** 2 * max(self.length - 2.0 * margin, 0.0)

    def _contains(self, p, m):
        d = p - self.center
        s = d @ self.axis
        radial2 = np.maximum(np.einsum("...i,...i->...", d, d) - s * s, 0.0)
        r_in = self.radius - m
        return (np.abs(s) <= 0.5 * self.length - m) & (r_in >= 0.0) & (radial2 <= r_in * r_in)

    def _sample(self, rng, n, m):
        u = rng.random((n, 3))
        s = (u[:, 0] - 0.5) * (self.length - 2.0 * m)
        r = (self.radius - m) * np.sqrt(u[:, 1])
        phi = 2.0 * math.pi * u[:, 2]
        return (self.center + s[:, None] * self.axis + (r * np.cos(phi))[:, None] * self._e1
                + (r * np.sin(phi))[:, None] * self._e2)  # fmt: skip

    def __repr__(self) -> str:
        return (f"Cylinder(center={_fmt(self.center)}, axis={_fmt(self.axis)}, radius={self.radius:g}, "
                f"length={self.length:g})")  # fmt: skip


class Sphere(Region):
    """Solid ball: ``center`` (m), ``radius`` (m)."""

    def __init__(self, center, radius: float) -> None:
        self.center = _vector("Sphere center", center)
        self.radius = _positive("Sphere radius", radius, "m")
        self.volume = 4.0 / 3.0 * math.pi * self.radius**3

    @property
    def inradius(self) -> float:
        return self.radius

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.center - self.radius, self.center + self.radius

    def inner_volume(self, margin: float = 0.0) -> float:
        return 4.0 / 3.0 * math.pi * max(self.radius - margin, 0.0) ** 3

    def _contains(self, p, m):
        d = p - self.center
        r_in = self.radius - m
        return (r_in >= 0.0) & (np.einsum("...i,...i->...", d, d) <= r_in * r_in)

    def _sample(self, rng, n, m):
        g = rng.standard_normal((n, 3))
        u = rng.random(n)
        norm = np.linalg.norm(g, axis=1)
        norm[norm == 0.0] = 1.0  # probability zero; keeps the point at the centre
        return self.center + g * ((self.radius - m) * np.cbrt(u) / norm)[:, None]

    def __repr__(self) -> str:
        return f"Sphere(center={_fmt(self.center)}, radius={self.radius:g})"


def _check_region(region) -> Region:
    if not isinstance(region, Region):
        raise ValueError(f"region = {region!r} must be a sqdem.insert Box, Cylinder or Sphere")
    return region


def _check_rng(rng) -> None:
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng = {rng!r} must be a numpy.random.Generator (e.g. sqdem.insert.insertion_rng(seed))")


# ---------------------------------------------------------------------------------------
# Lattice
# ---------------------------------------------------------------------------------------
_MAX_LATTICE_SITES = 10**8


def lattice(region: Region, spacing, margin: float = 0.0) -> np.ndarray:
    """Simple-cubic lattice sites (m, 3) inside ``region`` shrunk by ``margin`` (m).

    ``spacing`` (m): scalar or per-axis 3-vector, > 0. Sites are lo + margin + k * spacing
    (lo: the region's bounding-box corner), in the order z slowest, then y, then x.
    A site within 1e-9 spacings of the shrunk boundary counts as inside (round-off).
    """
    region = _check_region(region)
    sp = np.asarray(spacing, dtype=float)
    if sp.ndim == 0:
        sp = np.full(3, float(sp))
    if sp.shape != (3,) or not np.all(np.isfinite(sp)) or np.any(sp <= 0.0):
        raise ValueError(
            f"spacing = {spacing!r} is out of range: it must be finite and > 0 (m), a scalar or a 3-vector"
        )
    m = float(region._margin(margin, (), region.inradius))
    lo, hi = region.bounds()
    tol = 1e-9 * sp
    counts = np.floor((hi - lo - 2.0 * m + tol) / sp).astype(np.int64) + 1
    counts = np.maximum(counts, 0)
    total = int(np.prod(counts))
    if total > _MAX_LATTICE_SITES:
        raise ValueError(f"spacing = {spacing!r} is out of range: it gives {total} lattice sites in {region!r}, more "
                         f"than {_MAX_LATTICE_SITES}")  # fmt: skip
    axes = [lo[k] + m + sp[k] * np.arange(counts[k]) for k in range(3)]
    z, y, x = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    sites = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    keep = region._contains(sites, np.full(len(sites), m - float(np.min(tol))))
    return sites[keep]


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

    def __init__(self, ex, n_new, rows_t, rad_t, inr_t):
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
        self.q[rows] = random_quaternions(c, rng)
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


def _place(region, templates, queue_templates, rng, existing, max_attempts) -> tuple[np.ndarray, np.ndarray, int, int]:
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
    placer = _Placer(existing, n, rows_t, rad_t, inr_t)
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
) -> Inserted:
    """Place ``n`` particles at random, without overlaps, entirely inside ``region``.

    templates : the shapes; fractions : number fractions per template (default equal;
        >= 0, sum > 0, normalised). The counts are fixed first (largest remainders, each
        within 1 of n * fraction), then the particles are placed largest volume first.
    rng : every draw (positions uniform in the region, orientations uniform on SO(3))
        comes from it; the same seed gives a bit-identical result.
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
    counts = _apportion(n, f)
    _check_fit(region, templates, counts > 0)
    ex = _existing_arrays(existing, *_reach_box(region, templates))
    if n == 0:
        return _empty(templates)
    volumes = np.array([t.volume for t in templates])
    radii = np.array([t.bounding_radius for t in templates])
    order = np.lexsort((np.arange(len(templates)), -radii, -volumes))  # largest volume first
    queue = np.repeat(order, counts[order])
    x, q, count, placed = _place(region, templates, queue, rng, ex, max_attempts)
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


#: times within this fraction of an interval (or of a particle, or of a step) past a boundary
#: count as on it: t = start + k interval and k dt carry round-off, and an event or a
#: particle due exactly at a boundary must not slip to the next
TIME_ROUNDING = 1e-9


class Pour:
    """Rate-based insertion into ``region``, called from a simulation loop.

    rate : particles/s (``by="number"``) or kg/s (``by="mass"``, needs ``densities``
        (kg/m^3) per template; the particle rate is rate / mean template mass under the
        number ``fractions``). Insertion events happen every ``interval`` s from ``start``
        (interval 0: at every call); the event at t_k inserts the particles due up to
        min(t_k + interval, stop), so ``count(t)`` = floor(particle rate * (that time - start)).
    velocity : m/s, given to every inserted particle. seed, index : the stream keys.

    The only state is :attr:`inserted` (settable, for checkpoints). The batch inserted
    when ``inserted`` = k draws from ``insertion_rng(seed, index, k)``, and the template of
    poured particle number m is a function of m (low-discrepancy sequence under the
    fractions), so a restarted Pour continues exactly as an uninterrupted one. When the
    region is too full, the due particles are placed in sequence order up to the first
    that finds no room in ``max_attempts_per_particle`` tries (so the template mix stays
    exact); the rest stay owed (:attr:`deficit`) for later events; no error is raised.
    """

    def __init__(
        self,
        region: Region,
        templates: Sequence[Superquadric],
        rate: float,
        fractions=None,
        by: Literal["number", "mass"] = "number",
        densities=None,
        start: float = 0.0,
        stop: float = math.inf,
        interval: float = 0.0,
        velocity=(0.0, 0.0, 0.0),
        seed: int = 0,
        index: int = 0,
        max_attempts_per_particle: int = 2000,
    ) -> None:
        self.region = _check_region(region)
        self.templates = _check_templates(templates)
        self.fractions = _check_fractions(fractions, len(self.templates))
        _check_fit(self.region, self.templates, self.fractions > 0)
        if by not in ("number", "mass"):
            raise ValueError(f"by = {by!r} is out of range: it must be 'number' or 'mass'")
        self.by = by
        self.rate = _positive("rate", rate, "particles/s" if by == "number" else "kg/s")
        self.densities = None
        if densities is not None:
            d = np.asarray(densities, dtype=float)
            if d.shape != (len(self.templates),) or not np.all(np.isfinite(d)) or np.any(d <= 0.0):
                raise ValueError(f"densities = {densities!r} is out of range: it must hold {len(self.templates)} "
                                 "finite values > 0 (kg/m^3), one per template")  # fmt: skip
            self.densities = d
        if by == "mass":
            if self.densities is None:
                raise ValueError("densities = None is out of range: by='mass' needs one density > 0 (kg/m^3) per "
                                 "template")  # fmt: skip
            self.mean_mass = float(self.fractions @ (self.densities * [t.volume for t in self.templates]))
            self.particle_rate = self.rate / self.mean_mass
        else:
            self.mean_mass = (float(self.fractions @ (self.densities * [t.volume for t in self.templates]))
                              if self.densities is not None else math.nan)  # fmt: skip
            self.particle_rate = self.rate
        self.start = float(start)
        if not math.isfinite(self.start):
            raise ValueError(f"start = {start!r} is out of range: it must be finite (s)")
        self.stop = float(stop)
        if math.isnan(self.stop) or self.stop <= self.start:
            raise ValueError(f"stop = {stop!r} is out of range: it must be > start = {self.start!r} (s), or inf")
        self.interval = float(interval)
        if not math.isfinite(self.interval) or self.interval < 0.0:
            raise ValueError(f"interval = {interval!r} is out of range: it must be finite and >= 0 (s)")
        self.velocity = _vector("velocity", velocity)
        self.seed = _count("seed", seed)
        self.index = _count("index", index)
        self.max_attempts = _count("max_attempts_per_particle", max_attempts_per_particle)
        if self.max_attempts < 1:
            raise ValueError(f"max_attempts_per_particle = {self.max_attempts} is out of range: it must be >= 1")
        self._reach = _reach_box(self.region, self.templates)
        self._inserted = 0
        self._due = 0

    @property
    def inserted(self) -> int:
        """Particles inserted so far (the whole state; set it when restarting)."""
        return self._inserted

    @inserted.setter
    def inserted(self, value: int) -> None:
        self._inserted = _count("inserted", value)

    @property
    def deficit(self) -> int:
        """Particles due at the last :meth:`insert` call that did not fit (owed)."""
        return max(self._due - self._inserted, 0)

    def count(self, t: float) -> int:
        """Particles that should have been inserted in total by time t (s)."""
        t = float(t)
        if not t >= self.start:
            return 0
        if self.interval > 0.0 and t < self.stop:
            k = math.floor((t - self.start) / self.interval + TIME_ROUNDING)
            t_due = min(self.start + (k + 1) * self.interval, self.stop)
        else:
            t_due = min(t, self.stop)
        return int(math.floor(self.particle_rate * (t_due - self.start) + TIME_ROUNDING))

    # -- the schedule of a simulation's steps --------------------------------------------------
    def event_step(self, k: int, dt: float) -> int:
        """The step (of length dt, s) of event k: the first whole step at or after its time."""
        return math.ceil((self.start + k * self.interval) / dt - TIME_ROUNDING)

    def next_event(self, step: int, dt: float) -> int | None:
        """The step of the first event at or after ``step`` (steps of dt s), or None after the
        pour's stop. With interval 0 every step from the start is an event."""
        if self.interval == 0.0:
            first = max(step, math.ceil(self.start / dt - TIME_ROUNDING))
            return first if first * dt <= self.stop else None
        k = max(0, math.floor((step * dt - self.start) / self.interval) - 1)
        while self.event_step(k, dt) < step:
            k += 1
        return self.event_step(k, dt) if self.start + k * self.interval <= self.stop else None

    def due(self, t: float) -> bool:
        """Whether :meth:`insert` at time t (s) has particles to insert."""
        return self.count(t) > self._inserted

    def insert(self, t: float, existing: Any = None) -> Inserted:
        """The particles missing up to ``count(t)``, avoiding ``existing`` (as in
        :func:`pack`: pass every particle present, those poured before included). Advances
        :attr:`inserted` by the number returned; velocities = ``velocity``."""
        self._due = self.count(t)
        start = self._inserted
        missing = self._due - start
        if missing <= 0:
            return _empty(self.templates)
        queue = _sequence_templates(np.arange(start, start + missing), self.fractions)
        rng = insertion_rng(self.seed, self.index, start)
        x, q, placed, _ = _place(self.region, self.templates, queue, rng, _existing_arrays(existing, *self._reach),
                                 self.max_attempts)  # fmt: skip
        self._inserted = start + placed
        return Inserted(x, q, queue[:placed], self.templates, np.tile(self.velocity, (placed, 1)))

    def __repr__(self) -> str:
        unit = "particles/s" if self.by == "number" else "kg/s"
        return (f"Pour({self.region!r}, {len(self.templates)} templates, rate={self.rate:g} {unit}, "
                f"inserted={self._inserted})")  # fmt: skip
