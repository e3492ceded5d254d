"""World-frame support functions of superquadrics, shared by every body-body and
body-wall test (DESIGN.md §4: contact/support).

A body of orientation q (body -> world) and shape s = (a, b, c, e1, e2) has the support
function h(n) = max over its points p of n . (p - centre); its gradient is the support
point, its Hessian the curvature radii (sqdem.shape computes both in the body frame).
Here they are evaluated at world directions: rotate n into the body, evaluate, rotate
back. ``gap`` is the overlap along n of two bodies, g(n) = h_i(n) + h_j(-n) - n . d,
whose minimum over unit n is their penetration depth (sqdem.contact.narrow)."""

from __future__ import annotations

import math

from numba import njit

from ..rotation import rotate_inverse_scalar, rotate_scalar
from ..shape import support_hessian_scalar, support_point_scalar

#: tangent_basis builds its first vector from the coordinate axis least aligned with n: an
#: axis is used when |n_k| is below this (any bound under 1/sqrt(3) = 0.577 finds one; the
#: margin keeps the cross product well away from zero)
BASIS_AXIS_COSINE = 0.57
#: a 2 x 2 tangent Hessian whose determinant is below this (m^2) is not positive definite
#: (only an underflow guard: true Hessians are >= (1e-6 m)^2 for any particle size in use)
MIN_DETERMINANT = 1e-300


@njit(cache=True, error_model="numpy", inline="always")
def support_world(q, s, mx, my, mz):
    """The support point of body (orientation q, shape s) along the world direction m, as
    an offset from its centre (world, m), and h(m) (m)."""
    bx, by, bz = rotate_inverse_scalar(q[0], q[1], q[2], q[3], mx, my, mz)
    sx, sy, sz, h = support_point_scalar(bx, by, bz, s[0], s[1], s[2], s[3], s[4])
    px, py, pz = rotate_scalar(q[0], q[1], q[2], q[3], sx, sy, sz)
    return px, py, pz, h


@njit(cache=True, error_model="numpy", inline="always")
def gap(nx, ny, nz, qi, si, qj, sj, dx, dy, dz):
    """g(n) and the world support points relative to x_i (m): P_i - x_i, P_j - x_i."""
    pix, piy, piz, hi = support_world(qi, si, nx, ny, nz)
    pjx, pjy, pjz, hj = support_world(qj, sj, -nx, -ny, -nz)
    g = hi + hj - (nx * dx + ny * dy + nz * dz)
    return g, pix, piy, piz, pjx + dx, pjy + dy, pjz + dz


@njit(cache=True, error_model="numpy", inline="always")
def body_eval(q, s, nx, ny, nz, t1x, t1y, t1z, t2x, t2y, t2z, kink_scaled):
    """h(n) (m), the world support point relative to the centre (m) and the tangent
    Hessian forms (t1.H t1, t1.H t2, t2.H t2) (m) of one body at world direction n (of
    the kink-preconditioned Hessian with ``kink_scaled``, see shape._qnorm_parts)."""
    bx, by, bz = rotate_inverse_scalar(q[0], q[1], q[2], q[3], nx, ny, nz)
    u1x, u1y, u1z = rotate_inverse_scalar(q[0], q[1], q[2], q[3], t1x, t1y, t1z)
    u2x, u2y, u2z = rotate_inverse_scalar(q[0], q[1], q[2], q[3], t2x, t2y, t2z)
    h, sx, sy, sz, hxx, hyy, hzz, hxy, hxz, hyz = support_hessian_scalar(bx, by, bz, s[0], s[1], s[2], s[3], s[4],
                                                                         kink_scaled)  # fmt: skip
    px, py, pz = rotate_scalar(q[0], q[1], q[2], q[3], sx, sy, sz)
    h1x = hxx * u1x + hxy * u1y + hxz * u1z
    h1y = hxy * u1x + hyy * u1y + hyz * u1z
    h1z = hxz * u1x + hyz * u1y + hzz * u1z
    h2x = hxx * u2x + hxy * u2y + hxz * u2z
    h2y = hxy * u2x + hyy * u2y + hyz * u2z
    h2z = hxz * u2x + hyz * u2y + hzz * u2z
    return (h, px, py, pz, u1x * h1x + u1y * h1y + u1z * h1z, u1x * h2x + u1y * h2y + u1z * h2z,
            u2x * h2x + u2y * h2y + u2z * h2z)  # fmt: skip


@njit(cache=True, error_model="numpy", inline="always")
def is_sphere(s):
    """Whether shape s = (a, b, c, e1, e2) is a sphere (equal axes, e1 = e2 = 2)."""
    return s[0] == s[1] == s[2] and s[3] == 2.0 and s[4] == 2.0


@njit(cache=True, error_model="numpy", inline="always")
def tangent_basis(nx, ny, nz):
    """Two unit vectors orthogonal to the unit n and to each other."""
    if abs(nx) < BASIS_AXIS_COSINE:
        ax, ay, az = 1.0, 0.0, 0.0
    elif abs(ny) < BASIS_AXIS_COSINE:
        ax, ay, az = 0.0, 1.0, 0.0
    else:
        ax, ay, az = 0.0, 0.0, 1.0
    # t1 = normalize(a - (a.n) n)
    an = ax * nx + ay * ny + az * nz
    t1x, t1y, t1z = ax - an * nx, ay - an * ny, az - an * nz
    s = 1.0 / math.sqrt(t1x * t1x + t1y * t1y + t1z * t1z)
    t1x, t1y, t1z = t1x * s, t1y * s, t1z * s
    t2x = ny * t1z - nz * t1y
    t2y = nz * t1x - nx * t1z
    t2z = nx * t1y - ny * t1x
    return t1x, t1y, t1z, t2x, t2y, t2z


@njit(cache=True, error_model="numpy", inline="always")
def normalized(x, y, z):
    s = 1.0 / math.sqrt(x * x + y * y + z * z)
    return x * s, y * s, z * s


@njit(cache=True, error_model="numpy")
def body_hessian_forms(q, s, nx, ny, nz, t1x, t1y, t1z, t2x, t2y, t2z, kink_scaled):
    """(t1.H t1, t1.H t2, t2.H t2) of the world-frame Hessian of h at world direction n
    (the tangent forms of body_eval)."""
    r = body_eval(q, s, nx, ny, nz, t1x, t1y, t1z, t2x, t2y, t2z, kink_scaled)
    return r[4], r[5], r[6]


@njit(cache=True, error_model="numpy", inline="always")
def solve_tangent(h11, h12, h22, g1, g2):
    """The Newton step -H^-1 G of the 2 x 2 tangent system, and whether H is positive
    definite (else the step is (0, 0))."""
    det = h11 * h22 - h12 * h12
    if h11 > 0.0 and det > MIN_DETERMINANT:
        return True, -(h22 * g1 - h12 * g2) / det, -(-h12 * g1 + h11 * g2) / det
    return False, 0.0, 0.0


@njit(cache=True, error_model="numpy", inline="always")
def compass(k, c):
    """The k-th of 8 unit directions in the tangent plane (axes, then diagonals)."""
    if k < 4:
        u = 1.0 if k % 2 == 0 else -1.0
        return (u, 0.0) if k < 2 else (0.0, u)
    return (c if k % 2 == 0 else -c), (c if k < 6 else -c)
