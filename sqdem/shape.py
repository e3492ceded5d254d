"""Superquadric particle shape: surface, size, mass properties (seed eqs. 1, 5-9, 15-17).

The surface, in the body frame (metres), is eq. 1 of the source note::

    F(x, y, z) = ((|x|/a)^e2 + (|y|/b)^e2)^(e1/e2) + (|z|/c)^e1 = 1

with semi-axes ``a, b, c`` along body x, y, z and blockiness ``e1`` (shapes the z
profile) and ``e2`` (shapes the xy cross-section), both in [2, 100]. ``e = 2`` is an
ellipsoid; equal axes and ``e = 2`` a sphere.

Every formula here was checked independently (DESIGN.md §2, errata): the volume is the
*corrected* eq. 6, the bounding radius is the true circumscribed radius (not eq. 5's
``max(a, b, c)``), and the default surface area is a quadrature of eq. 16, not eq. 17.
The tests compare each against independent quadrature or Monte Carlo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import numpy as np
from numba import njit
from scipy.special import gammaln

__all__ = [
    "BLOCKINESS_RANGE",
    "Superquadric",
    "inside_outside_scalar",
    "support_point_scalar",
]

#: Allowed blockiness exponents, inclusive. Below 2 a superquadric is not convex (the
#: contact methods need convexity); above 100 the shape differs from a box by under 1% in
#: volume while powers like (|x|/a)^e overflow or underflow in double precision.
BLOCKINESS_RANGE: tuple[float, float] = (2.0, 100.0)


def _check_positive_finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} = {value!r} is out of range: it must be finite and > 0")
    return value


def _check_blockiness(name: str, value: float) -> float:
    value = float(value)
    lo, hi = BLOCKINESS_RANGE
    if not math.isfinite(value) or not (lo <= value <= hi):
        raise ValueError(f"{name} = {value!r} is out of range: it must be finite and in [{lo:g}, {hi:g}]")
    return value


# ---------------------------------------------------------------------------------------
# Moments: a Dirichlet-type integral, closed form in Gamma functions.
# ---------------------------------------------------------------------------------------
def _octant_moment(a: float, b: float, c: float, e1: float, e2: float, p: int, q: int, r: int) -> float:
    """Integral of x^p y^q z^r over the body in the positive octant (m^(3+p+q+r)).

    In the xy cross-section at height z the body is the superellipse
    (x/a)^e2 + (y/b)^e2 <= s^e2 with s = (1 - (z/c)^e1)^(1/e1). The Dirichlet integral
    over that superellipse gives a^(p+1) b^(q+1) s^(p+q+2) G(p+1)G(q+1)/(e2^2 G(p+q+2 + e2))
    (G(k) = Gamma(k/e2)), and the remaining integral in z is a Beta function.
    """
    n, m = e2, e1
    k = p + q + 2
    log_xy = gammaln((p + 1) / n) + gammaln((q + 1) / n) - gammaln(k / n + 1.0) - 2.0 * math.log(n)
    log_z = gammaln((r + 1) / m) + gammaln(k / m + 1.0) - gammaln((r + 1) / m + k / m + 1.0) - math.log(m)
    scale = a ** (p + 1) * b ** (q + 1) * c ** (r + 1)
    return scale * math.exp(log_xy + log_z)


# ---------------------------------------------------------------------------------------
# Circumscribed radius: nested 2D problems, each in closed form.
# ---------------------------------------------------------------------------------------
def _superellipse_max_radius(A: float, B: float, n: float) -> float:
    """Largest distance from the centre of the superellipse |X/A|^n + |Y/B|^n = 1 (n >= 2).

    With u = (X/A)^n the squared radius is f(u) = A^2 u^(2/n) + B^2 (1-u)^(2/n), concave
    in u for n >= 2, so its stationary point (or an end point for n = 2) is the maximum:
    u/(1-u) = (A/B)^(2n/(n-2)).
    """
    if n <= 2.0 + 1e-12:
        return max(A, B)
    log_ratio = (2.0 * n / (n - 2.0)) * math.log(A / B)  # log(u / (1 - u))
    # u = 1/(1+exp(-L)), 1-u = 1/(1+exp(L)); evaluate through logs to avoid overflow
    log_u = -np.logaddexp(0.0, -log_ratio)
    log_1mu = -np.logaddexp(0.0, log_ratio)
    f = A * A * math.exp(2.0 / n * log_u) + B * B * math.exp(2.0 / n * log_1mu)
    return max(math.sqrt(f), A, B)


# ---------------------------------------------------------------------------------------
# Surface area: quadrature of |dr/dt1 x dr/dt2| (eq. 16) in a smooth parametrisation.
# ---------------------------------------------------------------------------------------
def _unit_superellipse(theta: np.ndarray, n: float) -> tuple[np.ndarray, ...]:
    """Point (u, v) of u^n + v^n = 1 at polar angle theta in [0, pi/2], and d(u, v)/dtheta.

    The polar-angle parametrisation has bounded derivatives everywhere (the usual
    cos^(2/n) parametrisation has infinite slopes at the axes); scaled by the semi-axes
    it stays smooth for any aspect ratio. Overflow-safe for large n.
    """
    cs, sn = np.cos(theta), np.sin(theta)
    big = np.maximum(cs, sn)
    tc, ts = cs / big, sn / big  # <= 1, so tc**n never overflows
    g = tc**n + ts**n  # in [1, 2]
    rho = 1.0 / (big * g ** (1.0 / n))
    # d rho / d theta = -rho * (1/g) * (tc^(n-1) (-sn) + ts^(n-1) cs) / big
    drho = -rho * (-(tc ** (n - 1.0)) * sn + ts ** (n - 1.0) * cs) / (g * big)
    u, v = rho * cs, rho * sn
    du = drho * cs - rho * sn
    dv = drho * sn + rho * cs
    return u, v, du, dv


def _graded_nodes(lo: float, hi: float, corner: float, n_nodes: int, n_levels: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [lo, hi], in panels graded geometrically
    (ratio 1/4) towards the three places where the integrand varies fastest: both ends
    and the corner direction."""
    xg, wg = np.polynomial.legendre.leggauss(n_nodes)
    breaks = {lo, hi, corner}
    for k in range(1, n_levels + 1):
        for edge, other in ((lo, corner), (corner, lo), (corner, hi), (hi, corner)):
            breaks.add(edge + (other - edge) * 0.25**k)
    bounds = np.array(sorted(breaks))
    left, right = bounds[:-1, None], bounds[1:, None]
    half = 0.5 * (right - left)
    nodes = (left + half * (xg + 1.0)).ravel()
    weights = (half * wg).ravel()
    return nodes, weights


def _area_by_quadrature(a: float, b: float, c: float, e1: float, e2: float, n_nodes: int, n_levels: int) -> float:
    """Surface area (m^2) of the superquadric by tensor-product quadrature of eq. 16.

    The surface is r = (s P(t2), z) with (s, z) on s^e1 + (z/c)^e1 = 1 and P on the xy
    superellipse (a, b, e2); |r_t1 x r_t2| = s sqrt(z'^2 |P'|^2 + s'^2 (P x P')^2).
    """
    t1, w1 = _graded_nodes(0.0, 0.5 * math.pi, 0.25 * math.pi, n_nodes, n_levels)
    t2, w2 = t1, w1
    s, _, ds, dzu = _unit_superellipse(t1, e1)
    dz = c * dzu
    pu, pv, dpu, dpv = _unit_superellipse(t2, e2)
    px, py, dpx, dpy = a * pu, b * pv, a * dpu, b * dpv
    dp2 = dpx * dpx + dpy * dpy
    cross = px * dpy - py * dpx
    integrand = s[:, None] * np.sqrt(np.outer(dz * dz, dp2) + np.outer(ds * ds, cross * cross))
    return 8.0 * float(w1 @ integrand @ w2)


# Quadrature orders, chosen by measurement against a much finer rule (tests/test_shape.py):
# the default is within 0.3% of the exact area over e in [2, 100]; "exact" within 1e-9.
_AREA_FAST = (6, 2)
_AREA_EXACT = (16, 6)


def _seed_area(a: float, b: float, c: float, e1: float, e2: float) -> float:
    """Eq. 17 of the source note, exactly as written (blind to blockiness for a=b=c)."""
    p = 1.6075 - 0.0004 * (e1 + e2 - 4.0)
    return 4.0 * math.pi * (((a * b) ** p + (a * c) ** p + (b * c) ** p) / 3.0) ** (1.0 / p)


# ---------------------------------------------------------------------------------------
# Scalar kernels, callable from Numba code (contact detection, walls).
# ---------------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def inside_outside_scalar(x: float, y: float, z: float, a: float, b: float, c: float, e1: float, e2: float) -> float:
    """F of eq. 1 at a body-frame point (m): < 1 inside, 1 on the surface, > 1 outside."""
    xy = (abs(x) / a) ** e2 + (abs(y) / b) ** e2
    return xy ** (e1 / e2) + (abs(z) / c) ** e1


@njit(cache=True, error_model="numpy", inline="always")
def _qnorm(x, y, q):
    """||(x, y)||_q for x, y >= 0, overflow-safe; exact sqrt path for q = 2 (no pow)."""
    if q == 2.0:
        return math.sqrt(x * x + y * y)
    m = max(x, y)
    if m == 0.0:
        return 0.0
    return m * ((x / m) ** q + (y / m) ** q) ** (1.0 / q)


@njit(cache=True, error_model="numpy", inline="always")
def _pow_or_identity(t, p):
    """t^p, without pow when p = 1 (ellipsoidal exponents)."""
    return t if p == 1.0 else t**p


@njit(cache=True, error_model="numpy", inline="always")
def _root(s, e):
    """s^(1/e) for s >= 0, by square roots for e = 2, 4 and 8 (no pow)."""
    if e == 2.0:
        return math.sqrt(s)
    if e == 4.0:
        return math.sqrt(math.sqrt(s))
    if e == 8.0:
        return math.sqrt(math.sqrt(math.sqrt(s)))
    return s ** (1.0 / e)


@njit(cache=True, error_model="numpy", inline="always")
def _single_parts(mx, my, mz, e):
    """For e1 = e2 = e, where h = ||m||_q, q = e/(e-1), m = (a nx, b ny, c nz): returns
    (h, (|m_k|/h)^(q-1) for k = x, y, z, h/max|m_k|). Three pow calls (none for e = 2;
    a fourth for S^(1/e) unless e is 2, 4 or 8) instead of the nested norms' ten: with
    r_k = |m_k|/max|m|, t_k = r_k^(1/(e-1)) and S = sum r_k t_k (= sum r_k^q, in [1, 3]),
    h = max|m| S^(1-1/e) and (|m_k|/h)^(q-1) = t_k / S^(1/e)."""
    ax, ay, az = abs(mx), abs(my), abs(mz)
    big = max(ax, ay, az)
    if big == 0.0:
        return 0.0, 0.0, 0.0, 0.0, 1.0
    inv = 1.0 / big
    rx, ry, rz = ax * inv, ay * inv, az * inv
    if e == 2.0:
        tx, ty, tz = rx, ry, rz
    else:
        p = 1.0 / (e - 1.0)
        tx, ty, tz = rx**p, ry**p, rz**p
    total = rx * tx + ry * ty + rz * tz
    inv_root = 1.0 / _root(total, e)
    return big * total * inv_root, tx * inv_root, ty * inv_root, tz * inv_root, total * inv_root


@njit(cache=True, error_model="numpy")
def support_point_scalar(nx: float, ny: float, nz: float, a: float, b: float, c: float, e1: float, e2: float):
    """Support point (m, body frame) of the superquadric in body direction n, and h(n).

    h(n) = || (|| (a nx, b ny) ||_q2, c nz) ||_q1 with q = e/(e-1) (the dual norm of the
    shape's gauge); the support point is the gradient of h. n need not be unit; h is
    then scaled by |n| and the point is unchanged. For e1 = e2 the single q-norm
    (:func:`_single_parts`) is used.
    """
    if e1 == e2:
        h, ux, uy, uz, _ = _single_parts(a * nx, b * ny, c * nz, e1)
        return a * math.copysign(ux, nx), b * math.copysign(uy, ny), c * math.copysign(uz, nz), h
    q1 = e1 / (e1 - 1.0)
    q2 = e2 / (e2 - 1.0)
    ax, by, cz = abs(a * nx), abs(b * ny), abs(c * nz)
    w = _qnorm(ax, by, q2)  # inner norm ||(a nx, b ny)||_q2
    h = _qnorm(w, cz, q1)
    if h == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    dh_dw = _pow_or_identity(w / h, q1 - 1.0)
    pz = c * math.copysign(_pow_or_identity(cz / h, q1 - 1.0), nz)
    if w > 0.0:
        px = a * math.copysign(dh_dw * _pow_or_identity(ax / w, q2 - 1.0), nx)
        py = b * math.copysign(dh_dw * _pow_or_identity(by / w, q2 - 1.0), ny)
    else:
        px = 0.0
        py = 0.0
    return px, py, pz, h


# ---------------------------------------------------------------------------------------
# The value object.
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Superquadric:
    """An immutable superquadric shape.

    Parameters
    ----------
    semi_axes : (a, b, c), metres, along body x, y, z; finite and > 0.
    blockiness : (e1, e2), dimensionless, each in [2, 100]; e1 shapes the z profile,
        e2 the xy cross-section (DESIGN.md §3).
    """

    semi_axes: tuple[float, float, float]
    blockiness: tuple[float, float] = (2.0, 2.0)
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        axes = tuple(self.semi_axes)
        if len(axes) != 3:
            raise ValueError(f"semi_axes = {self.semi_axes!r} must have 3 entries (a, b, c)")
        blk = tuple(self.blockiness)
        if len(blk) != 2:
            raise ValueError(f"blockiness = {self.blockiness!r} must have 2 entries (e1, e2)")
        axes = tuple(_check_positive_finite(f"semi_axes[{i}] ({'abc'[i]})", v) for i, v in enumerate(axes))
        blk = tuple(_check_blockiness(f"blockiness[{i}] (e{i + 1})", v) for i, v in enumerate(blk))
        object.__setattr__(self, "semi_axes", axes)
        object.__setattr__(self, "blockiness", blk)

    # -- convenience ---------------------------------------------------------------
    @classmethod
    def sphere(cls, radius: float) -> Superquadric:
        """A sphere of the given radius (m)."""
        return cls((radius, radius, radius), (2.0, 2.0))

    @property
    def is_sphere(self) -> bool:
        a, b, c = self.semi_axes
        return a == b == c and self.blockiness == (2.0, 2.0)

    # -- size ------------------------------------------------------------------------
    @cached_property
    def volume(self) -> float:
        """Volume (m^3): the corrected eq. 6,
        8abc G(1+1/e1) G(1+2/e1) G(1+1/e2)^2 / (G(1+3/e1) G(1+2/e2))."""
        return 8.0 * _octant_moment(*self.semi_axes, *self.blockiness, 0, 0, 0)

    @cached_property
    def bounding_radius(self) -> float:
        """Circumscribed radius (m): the largest centre-to-surface distance (not eq. 5)."""
        a, b, c = self.semi_axes
        e1, e2 = self.blockiness
        return _superellipse_max_radius(_superellipse_max_radius(a, b, e2), c, e1)

    def mass(self, density: float) -> float:
        """Mass (kg) for a density (kg/m^3), eq. 7."""
        return _check_positive_finite("density", density) * self.volume

    @cached_property
    def _second_moments(self) -> np.ndarray:
        """(int x^2 dV, int y^2 dV, int z^2 dV) over the whole body, m^5. Axes the body's
        symmetry makes equivalent get the same value, bit for bit (x and y where a = b; any
        two of equal semi-axes where e1 = e2): the three Gamma-function forms round
        differently, and a sphere or a cube whose moments differ in the last bit would miss
        the integrator's exact rotation of isotropic bodies (integrate.advance_orientation)."""
        args = (*self.semi_axes, *self.blockiness)
        moments = [_octant_moment(*args, 2, 0, 0), _octant_moment(*args, 0, 2, 0), _octant_moment(*args, 0, 0, 2)]
        a, b, c = self.semi_axes
        e1, e2 = self.blockiness
        if a == b:
            moments[1] = moments[0]
        if e1 == e2 and c in (a, b):
            moments[2] = moments[0] if c == a else moments[1]
        return 8.0 * np.array(moments)

    def inertia(self, density: float) -> np.ndarray:
        """Principal moments of inertia (Ixx, Iyy, Izz) in the body frame, kg m^2 (eq. 8).

        Closed form via Gamma functions; for ellipsoids it equals eq. 9, m/5 (b^2+c^2)...
        """
        rho = _check_positive_finite("density", density)
        sx, sy, sz = self._second_moments
        return rho * np.array([sy + sz, sx + sz, sx + sy])

    # -- surface -----------------------------------------------------------------------
    def surface_area(self, method: Literal["default", "exact", "seed"] = "default") -> float:
        """Surface area (m^2).

        ``"default"``: a low-order quadrature of eq. 16, within 0.3% for every allowed
        shape, tens of microseconds; ``"exact"``: a high-order quadrature of eq. 16,
        within 1e-9 relative; ``"seed"``: eq. 17 of the note as written (it ignores
        blockiness: -28.6% for the superball e=4).
        """
        if method == "seed":
            return _seed_area(*self.semi_axes, *self.blockiness)
        if method == "default":
            order = _AREA_FAST
        elif method == "exact":
            order = _AREA_EXACT
        else:
            raise ValueError(f"method = {method!r} is not one of 'default', 'exact', 'seed'")
        key = ("area", method)
        if key not in self._cache:
            self._cache[key] = _area_by_quadrature(*self.semi_axes, *self.blockiness, *order)
        return self._cache[key]

    def inside_outside(self, points: np.ndarray) -> np.ndarray:
        """F of eq. 1 for (n, 3) body-frame points (m): < 1 inside, 1 on, > 1 outside."""
        p = np.asarray(points, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points has shape {p.shape}; expected (n, 3)")
        a, b, c = self.semi_axes
        e1, e2 = self.blockiness
        with np.errstate(over="ignore"):
            xy = (np.abs(p[:, 0]) / a) ** e2 + (np.abs(p[:, 1]) / b) ** e2
            return xy ** (e1 / e2) + (np.abs(p[:, 2]) / c) ** e1

    def support(self, direction) -> tuple[np.ndarray, float]:
        """Support point (m, body frame) in a body-frame direction, and the support value
        h(n) = max over the body of n . r (m, for a unit n)."""
        n = np.asarray(direction, dtype=float)
        if n.shape != (3,) or not np.all(np.isfinite(n)) or not np.any(n):
            raise ValueError(f"direction = {direction!r} must be a finite, non-zero 3-vector")
        n = n / np.linalg.norm(n)
        px, py, pz, h = support_point_scalar(n[0], n[1], n[2], *self.semi_axes, *self.blockiness)
        return np.array([px, py, pz]), float(h)

    def mesh(self, resolution: int = 16) -> tuple[np.ndarray, np.ndarray]:
        """A watertight, outward-oriented triangulation of the surface (body frame, m).

        The faces of a cube, each cut into ``resolution`` x ``resolution`` squares, are
        stretched by (a, b, c) and projected radially onto the surface; vertices on cube
        edges are shared, so the mesh is closed. Returns (vertices (V, 3), triangles (T, 3)),
        with V = 6 r^2 + 2 and T = 12 r^2.
        """
        return _superquadric_mesh(self, int(resolution))

    def __repr__(self) -> str:
        return f"Superquadric(semi_axes={self.semi_axes}, blockiness={self.blockiness})"


def _superquadric_mesh(shape: Superquadric, res: int) -> tuple[np.ndarray, np.ndarray]:
    if res < 1:
        raise ValueError(f"resolution = {res!r} is out of range: it must be an integer >= 1")
    # integer lattice points on the surface of the cube [0, res]^3, each index unique
    grid = np.arange(res + 1)
    ii, jj, kk = np.meshgrid(grid, grid, grid, indexing="ij")
    on_surface = (ii == 0) | (ii == res) | (jj == 0) | (jj == res) | (kk == 0) | (kk == res)
    lattice = np.stack([ii[on_surface], jj[on_surface], kk[on_surface]], axis=1)
    index = -np.ones((res + 1,) * 3, dtype=np.int64)
    index[lattice[:, 0], lattice[:, 1], lattice[:, 2]] = np.arange(len(lattice))

    triangles = []
    s = np.arange(res)
    u, v = np.meshgrid(s, s, indexing="ij")
    u, v = u.ravel(), v.ravel()
    for axis in range(3):
        ax1, ax2 = (axis + 1) % 3, (axis + 2) % 3  # right-handed (axis, ax1, ax2)
        for side, flip in ((0, True), (res, False)):

            def idx(du, dv, axis=axis, ax1=ax1, ax2=ax2, side=side):
                coords = [None, None, None]
                coords[axis] = np.full_like(u, side)
                coords[ax1], coords[ax2] = u + du, v + dv
                return index[coords[0], coords[1], coords[2]]

            c00, c10, c11, c01 = idx(0, 0), idx(1, 0), idx(1, 1), idx(0, 1)
            t1 = np.stack([c00, c10, c11], axis=1)
            t2 = np.stack([c00, c11, c01], axis=1)
            tri = np.concatenate([t1, t2])
            triangles.append(tri[:, ::-1] if flip else tri)
    tris = np.concatenate(triangles)

    cube = 2.0 * lattice / res - 1.0  # on the surface of [-1, 1]^3
    p = cube * np.array(shape.semi_axes)
    f = shape.inside_outside(p)
    verts = p / f[:, None] ** (1.0 / shape.blockiness[0])  # F is homogeneous of degree e1
    return verts, tris


# ---------------------------------------------------------------------------------------
# Support function with gradient and Hessian (for the narrow phase's Newton iteration).
# ---------------------------------------------------------------------------------------
HESSIAN_RATIO_FLOOR = 1e-12  # |v_k|/f below this is clamped in the Hessian's |v_k/f|^(q-2) factor


@njit(cache=True, error_model="numpy", inline="always")
def _qnorm_parts(v0, v1, q, kink_scaled):
    """f = ||(v0, v1)||_q, its gradient (u0, u1) and Hessian terms (d0, d1): the Hessian is
    (q-1)/f (diag(d0, d1) - u u^T), d_k = (|v_k|/f)^(q-2) (clamped near 0).

    With ``KINK_SCALED`` the diagonal terms of small components are scaled towards
    d_k/(q-1): near a face normal of a blocky shape h behaves like |t|^q, where the true
    Hessian makes Newton overshoot by 1/(q-1); the scaled one makes the step exact."""
    a0, a1 = abs(v0), abs(v1)
    f = _qnorm(a0, a1, q)
    if f == 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    t0, t1 = max(a0 / f, HESSIAN_RATIO_FLOOR), max(a1 / f, HESSIAN_RATIO_FLOOR)
    if q == 2.0:
        p0 = 1.0
        p1 = 1.0
    else:
        p0 = t0 ** (q - 2.0)
        p1 = t1 ** (q - 2.0)
    u0 = math.copysign(p0 * t0 if a0 > 0.0 else 0.0, v0)  # (|v|/f)^(q-1)
    u1 = math.copysign(p1 * t1 if a1 > 0.0 else 0.0, v1)
    if kink_scaled and q < 2.0:
        boost = 1.0 / (q - 1.0) - 1.0
        p0 *= 1.0 + boost * (1.0 - t0) ** 8
        p1 *= 1.0 + boost * (1.0 - t1) ** 8
    return f, u0, u1, p0, p1


@njit(cache=True, error_model="numpy")
def support_hessian_scalar(nx, ny, nz, a, b, c, e1, e2, kink_scaled=False):
    """Support value h(n) (m), support point grad h (m) and Hessian of h (m, symmetric,
    as hxx, hyy, hzz, hxy, hxz, hyz), all in the body frame, for any non-zero n.

    h = f1(w, c nz), w = f2(a nx, b ny), f_k the q_k-norm, q = e/(e-1). The Hessian's
    eigenvalues are the principal radii of curvature of the surface at the support point
    (times 1/|n|); it is singular along n (h is 1-homogeneous). ``kink_scaled`` returns
    the preconditioned Hessian of :func:`_qnorm_parts` instead (for Newton steps)."""
    if e1 == e2:
        return _single_hessian(nx, ny, nz, a, b, c, e1, kink_scaled)
    q1 = e1 / (e1 - 1.0)
    q2 = e2 / (e2 - 1.0)
    w, ux, uy, px, py = _qnorm_parts(a * nx, b * ny, q2, kink_scaled)
    h, uw, uz, pw, pz = _qnorm_parts(w, c * nz, q1, kink_scaled)
    # gradient
    gx = uw * a * ux
    gy = uw * b * uy
    gz = uz * c
    # Hessian of h: f1_ww dw dw^T + f1_w d2w + f1_wz (dw ez^T + ez dw^T) c + f1_zz c^2 ez ez^T
    k1 = (q1 - 1.0) / h
    f1_ww = k1 * (pw - uw * uw)
    f1_wz = -k1 * uw * uz
    f1_zz = k1 * (pz - uz * uz)
    dwx, dwy = a * ux, b * uy
    if w > 0.0:
        k2 = (q2 - 1.0) / w
        w_xx = k2 * (px - ux * ux) * a * a
        w_yy = k2 * (py - uy * uy) * b * b
        w_xy = -k2 * ux * uy * a * b
        hxx = f1_ww * dwx * dwx + uw * w_xx
        hyy = f1_ww * dwy * dwy + uw * w_yy
        hxy = f1_ww * dwx * dwy + uw * w_xy
    elif q1 == 2.0:  # n along body z, round z profile: the pole's radii a^2/h, b^2/h
        hxx = a * a / h
        hyy = b * b / h
        hxy = 0.0
    else:  # n along body z, blocky z profile (flat there): the largest finite value
        big = (1.0 if kink_scaled else q1 - 1.0) * HESSIAN_RATIO_FLOOR ** (q1 - 2.0) / max(h, 1e-300)
        hxx = big * a * a
        hyy = big * b * b
        hxy = 0.0
    hxz = f1_wz * dwx * c
    hyz = f1_wz * dwy * c
    hzz = f1_zz * c * c
    return h, gx, gy, gz, hxx, hyy, hzz, hxy, hxz, hyz


@njit(cache=True, error_model="numpy", inline="always")
def _single_hessian(nx, ny, nz, a, b, c, e, kink_scaled):
    """support_hessian_scalar for e1 = e2 = e: h = ||m||_q, m = (a nx, b ny, c nz), whose
    Hessian in m is (q-1)/h (diag(d) - u u^T), u_k = sign(m_k) (|m_k|/h)^(q-1),
    d_k = (|m_k|/h)^(q-2) (ratios clamped at HESSIAN_RATIO_FLOOR, and scaled towards
    d_k/(q-1) for ``kink_scaled`` as in :func:`_qnorm_parts`); H = A Hm A, A = diag(a, b, c)."""
    h, ux, uy, uz, _ = _single_parts(a * nx, b * ny, c * nz, e)
    if h == 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    ux, uy, uz = math.copysign(ux, nx), math.copysign(uy, ny), math.copysign(uz, nz)
    q = e / (e - 1.0)
    k = (q - 1.0) / h
    if q == 2.0:
        dx = dy = dz = 1.0
    else:
        # (|m_k|/h)^(q-2) = |u_k| / (|m_k|/h), the ratio floored like the nested form's
        inv_h = 1.0 / h
        rho_x, rho_y, rho_z = abs(a * nx) * inv_h, abs(b * ny) * inv_h, abs(c * nz) * inv_h
        dx = abs(ux) / rho_x if rho_x >= HESSIAN_RATIO_FLOOR else HESSIAN_RATIO_FLOOR ** (q - 2.0)
        dy = abs(uy) / rho_y if rho_y >= HESSIAN_RATIO_FLOOR else HESSIAN_RATIO_FLOOR ** (q - 2.0)
        dz = abs(uz) / rho_z if rho_z >= HESSIAN_RATIO_FLOOR else HESSIAN_RATIO_FLOOR ** (q - 2.0)
        if kink_scaled and q < 2.0:
            boost = 1.0 / (q - 1.0) - 1.0
            dx *= 1.0 + boost * (1.0 - max(rho_x, HESSIAN_RATIO_FLOOR)) ** 8
            dy *= 1.0 + boost * (1.0 - max(rho_y, HESSIAN_RATIO_FLOOR)) ** 8
            dz *= 1.0 + boost * (1.0 - max(rho_z, HESSIAN_RATIO_FLOOR)) ** 8
    return (h, a * ux, b * uy, c * uz, k * (dx - ux * ux) * a * a, k * (dy - uy * uy) * b * b,
            k * (dz - uz * uz) * c * c, -k * ux * uy * a * b, -k * ux * uz * a * c, -k * uy * uz * b * c)  # fmt: skip
