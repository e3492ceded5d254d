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
    "minimise_on_sphere",
    "moments_by_quadrature",
    "parametric_point",
    "quat_to_matrix_via_products",
    "rotation_angle_between",
    "support_gradient",
    "support_value",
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


# --- contact: penetration depth by support-function duality, generic optimiser ----------------
def support_value(semi_axes, blockiness, n_body):
    """h(n) = || (|| (a n_x, b n_y) ||_q2, c n_z) ||_q1, q = e/(e-1), for (k, 3) body-frame
    directions (DESIGN.md §6), written here with NumPy."""
    a, b, c = semi_axes
    e1, e2 = blockiness
    q1, q2 = e1 / (e1 - 1.0), e2 / (e2 - 1.0)
    n = np.atleast_2d(n_body)
    w = (np.abs(a * n[:, 0]) ** q2 + np.abs(b * n[:, 1]) ** q2) ** (1.0 / q2)
    return (w**q1 + np.abs(c * n[:, 2]) ** q1) ** (1.0 / q1)


def support_gradient(semi_axes, blockiness, n_body):
    """grad h(n), the support point (m, body frame), for (k, 3) body-frame directions: the
    chain rule through the nested norms of support_value, written here with NumPy. With
    A = |a n_x|, B = |b n_y|, C = |c n_z|, w = ||(A, B)||_q2 and h = ||(w, C)||_q1:
    p_x = a sign(n_x) (w/h)^(q1-1) (A/w)^(q2-1), p_y alike with B, p_z = c sign(n_z) (C/h)^(q1-1).
    Every factor is a ratio <= 1 raised to a positive power, so it stays accurate next to the
    near-kinks (n_k -> 0) of blocky shapes, where finite differences of h do not."""
    a, b, c = semi_axes
    e1, e2 = blockiness
    q1, q2 = e1 / (e1 - 1.0), e2 / (e2 - 1.0)
    n = np.atleast_2d(np.asarray(n_body, dtype=float))
    A, B, C = np.abs(a * n[:, 0]), np.abs(b * n[:, 1]), np.abs(c * n[:, 2])
    w = (A**q2 + B**q2) ** (1.0 / q2)
    h = (w**q1 + C**q1) ** (1.0 / q1)
    with np.errstate(invalid="ignore", divide="ignore"):
        dw = np.where(w > 0, (w / h) ** (q1 - 1.0), 0.0)
        px = a * np.sign(n[:, 0]) * dw * np.where(w > 0, (A / w) ** (q2 - 1.0), 0.0)
        py = b * np.sign(n[:, 1]) * dw * np.where(w > 0, (B / w) ** (q2 - 1.0), 0.0)
    pz = c * np.sign(n[:, 2]) * (C / h) ** (q1 - 1.0)
    return np.stack([px, py, pz], axis=1)


def _fibonacci_sphere(k):
    i = np.arange(k) + 0.5
    z = 1 - 2 * i / k
    r = np.sqrt(1 - z * z)
    phi = np.pi * (1 + 5**0.5) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def penetration_depth_reference(shape_i, x_i, q_i, shape_j, x_j, q_j, grid=6000, refine=3):
    """min over unit n of h_i(n) + h_j(-n) - n.(x_j - x_i): a dense Fibonacci grid, then
    Nelder-Mead (scipy) in tangent coordinates from the best grid points, restarted until
    it stops improving. Returns (depth (m), unit normal i -> j)."""

    ri, rj = quat_to_matrix_via_products(q_i), quat_to_matrix_via_products(q_j)
    d = np.asarray(x_j, float) - np.asarray(x_i, float)

    def g_many(n):
        return (support_value(shape_i.semi_axes, shape_i.blockiness, n @ ri)
                + support_value(shape_j.semi_axes, shape_j.blockiness, -n @ rj) - n @ d)  # fmt: skip

    dirs = _fibonacci_sphere(grid)
    values = g_many(dirs)
    return minimise_on_sphere(g_many, [dirs[k] for k in np.argsort(values)[:refine]], restarts=6, xatol=1e-13,
                              fatol=1e-17, moved=1e-12)  # fmt: skip


def minimise_on_sphere(g_many, starts, restarts, xatol, fatol, moved):
    """The least of g over unit vectors (g_many: (m, 3) -> (m,)) from each start: Nelder-Mead
    (scipy) in tangent coordinates, restarted (up to ``restarts`` times) from where it ended
    until it moves less than ``moved``. Returns (value, unit vector) of the best start."""
    from scipy import optimize

    best = None
    for n0 in starts:
        for _ in range(restarts):
            t1 = np.cross(n0, [1.0, 0, 0] if abs(n0[0]) < 0.6 else [0, 1.0, 0])
            t1 /= np.linalg.norm(t1)
            t2 = np.cross(n0, t1)

            def f(t, n0=n0, t1=t1, t2=t2):
                n = n0 + t[0] * t1 + t[1] * t2
                return g_many((n / np.linalg.norm(n))[None])[0]

            res = optimize.minimize(f, [0.0, 0.0], method="Nelder-Mead",
                                    options={"xatol": xatol, "fatol": fatol, "maxiter": 4000,
                                             "initial_simplex": [[0, 0], [0.02, 0], [0, 0.02]]})  # fmt: skip
            n1 = n0 + res.x[0] * t1 + res.x[1] * t2
            n1 /= np.linalg.norm(n1)
            step = np.linalg.norm(n1 - n0)
            n0 = n1
            if step < moved:
                break
        val = g_many(n0[None])[0]
        if best is None or val < best[0]:
            best = (val, n0)
    return best


def brute_force_pairs(x, radius, ids, n_local, skin):
    """O(N^2) neighbour search with sqdem's listing rules (no ghost-ghost pairs; a
    local-ghost pair only when the local id is smaller): the set of (id, id) pairs whose
    grown bounding spheres overlap."""
    n = len(x)
    i, j = np.triu_indices(n, k=1)
    li, lj = i < n_local, j < n_local
    local_id = np.where(li, ids[i], ids[j])
    other_id = np.where(li, ids[j], ids[i])
    keep = (li | lj) & ((li & lj) | (local_id < other_id))
    i, j = i[keep], j[keep]
    keep = np.linalg.norm(x[i] - x[j], axis=1) < radius[i] + radius[j] + skin
    pairs = zip(ids[i[keep]], ids[j[keep]], strict=True)
    return {(int(min(a, b)), int(max(a, b))) for a, b in pairs}
