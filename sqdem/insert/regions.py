"""Insertion regions (box, cylinder, sphere: containment with a margin, exact uniform
sampling) and simple-cubic lattices inside them."""

from __future__ import annotations

import math

import numpy as np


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

    def excludes(self, points, margin=0.0) -> np.ndarray:
        """Boolean mask: which points (..., 3) (m) lie further than ``margin`` (m; scalar or
        one per point, >= 0) outside the region (the ball of radius margin about them
        misses it)."""
        p = _points(points)
        return self._distance_outside(p) > self._margin(margin, p.shape[:-1], None)

    def _distance_outside(self, p: np.ndarray) -> np.ndarray:
        raise NotImplementedError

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

    def _distance_outside(self, p):
        gap = np.maximum(np.maximum(self.lo - p, p - self.hi), 0.0)
        return np.sqrt(np.einsum("...i,...i->...", gap, gap))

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

    def _distance_outside(self, p):
        d = p - self.center
        s = d @ self.axis
        radial = np.sqrt(np.maximum(np.einsum("...i,...i->...", d, d) - s * s, 0.0))
        gap_r, gap_s = np.maximum(radial - self.radius, 0.0), np.maximum(np.abs(s) - 0.5 * self.length, 0.0)
        return np.sqrt(gap_r * gap_r + gap_s * gap_s)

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

    def _distance_outside(self, p):
        d = p - self.center
        return np.maximum(np.sqrt(np.einsum("...i,...i->...", d, d)) - self.radius, 0.0)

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


def _check_rng(rng) -> None:
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng = {rng!r} must be a numpy.random.Generator (e.g. sqdem.insert.insertion_rng(seed))")
