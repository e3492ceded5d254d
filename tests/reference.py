"""Independent reference computations for the tests (never the algebra under test)."""

from __future__ import annotations

import json
import pathlib

import numpy as np
from scipy import integrate

DATA = pathlib.Path(__file__).parent / "data"


def moments_by_quadrature(a, b, c, e1, e2, tol=1e-11):
    """(V, int x^2, int y^2, int z^2) over the superquadric by adaptive 2D quadrature of
    the height function z_max(x, y) = c (1 - ((x/a)^e2 + (y/b)^e2)^(e1/e2))^(1/e1)
    over the quarter superellipse of the xy footprint (QUADPACK through scipy)."""

    def ymax(x):
        return b * max(0.0, 1.0 - (x / a) ** e2) ** (1.0 / e2)

    def zmax(y, x):
        g = ((x / a) ** e2 + (y / b) ** e2) ** (e1 / e2)
        return c * max(0.0, 1.0 - g) ** (1.0 / e1)

    integrands = (
        lambda y, x: zmax(y, x),
        lambda y, x: x * x * zmax(y, x),
        lambda y, x: y * y * zmax(y, x),
        lambda y, x: zmax(y, x) ** 3 / 3.0,
    )
    return tuple(8.0 * integrate.dblquad(f, 0.0, a, 0.0, ymax, epsabs=0.0, epsrel=tol)[0] for f in integrands)


def area_reference():
    """Stored areas from tests/data/make_area_reference.py (QUADPACK, classical
    parametrisation): list of (semi_axes, blockiness, area)."""
    rows = json.loads((DATA / "area_reference.json").read_text())
    return [(tuple(r["semi_axes"]), tuple(r["blockiness"]), r["area"]) for r in rows]


def parametric_point(a, b, c, e1, e2, eta, omega):
    """Surface point in the classical spherical-product parametrisation (any octant)."""

    def spow(t, p):
        return np.sign(t) * np.abs(t) ** p

    E1, E2 = 2.0 / e1, 2.0 / e2
    ce, se = spow(np.cos(eta), E1), spow(np.sin(eta), E1)
    return np.stack([a * ce * spow(np.cos(omega), E2), b * ce * spow(np.sin(omega), E2), c * se], axis=-1)


def quat_to_matrix_via_products(q):
    """R(q) by rotating the unit vectors with quaternion products q (0, v) q*, written out
    here independently of sqdem."""
    q = np.asarray(q, dtype=float)

    def mul(p, r):
        p0, pv = p[0], p[1:]
        r0, rv = r[0], r[1:]
        return np.concatenate([[p0 * r0 - pv @ rv], p0 * rv + r0 * pv + np.cross(pv, rv)])

    qc = q * np.array([1, -1, -1, -1])
    cols = [mul(mul(q, np.concatenate([[0.0], e])), qc)[1:] for e in np.eye(3)]
    return np.stack(cols, axis=1)


__all__ = [
    "area_reference",
    "free_rigid_body_reference",
    "moments_by_quadrature",
    "parametric_point",
    "quat_to_matrix_via_products",
    "rotation_angle_between",
]


def _qmul(p, r):
    p0, pv = p[0], p[1:]
    r0, rv = r[0], r[1:]
    return np.concatenate([[p0 * r0 - pv @ rv], p0 * rv + r0 * pv + np.cross(pv, rv)])


def free_rigid_body_reference(inertia, q_initial, omega_body_initial, times, rtol=1e-13, atol=1e-14):
    """Torque-free rigid body solved tightly: Euler's equations I w' = (I w) x w in the
    body frame with the kinematics q' = 1/2 q (0, w), by scipy's DOP853. Returns the
    orientations (len(times), 4) and body angular velocities (len(times), 3)."""
    inertia = np.asarray(inertia, dtype=float)

    def rhs(_t, y):
        q, w = y[:4], y[4:]
        dw = np.cross(inertia * w, w) / inertia
        dq = 0.5 * _qmul(q, np.concatenate([[0.0], w]))
        return np.concatenate([dq, dw])

    y0 = np.concatenate([q_initial, omega_body_initial])
    sol = integrate.solve_ivp(rhs, (0.0, float(times[-1])), y0, method="DOP853", t_eval=times, rtol=rtol, atol=atol)
    q = sol.y[:4].T
    return q / np.linalg.norm(q, axis=1, keepdims=True), sol.y[4:].T


def rotation_angle_between(q_a, q_b):
    """Angle (rad) of the rotation taking orientation q_a to q_b, for (n, 4) arrays."""
    dots = np.abs(np.sum(np.asarray(q_a) * np.asarray(q_b), axis=-1))
    return 2.0 * np.arccos(np.clip(dots, -1.0, 1.0))
