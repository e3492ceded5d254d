"""Narrow and mid phase: superquadric-superquadric and superquadric-plane contacts.

Contact definition (DESIGN.md §3, §6). The overlap is the penetration depth, the
smallest translation that separates the two bodies. With support functions h_i, h_j
(world frame, about each centre) and d = x_j - x_i,

    g(n) = h_i(n) + h_j(-n) - n . d        (the overlap of the two bodies along n)

and the penetration depth is min over unit n of g(n): positive when the bodies overlap,
minus the distance when they are apart. The minimiser is the contact normal (unit,
i -> j); the support points P_i = x_i + grad h_i(n), P_j = x_j + grad h_j(-n) are the
deepest points of each body in the other, P_i - P_j = overlap * normal, and the contact
point is their midpoint.

Solver, per pair: Newton's method on the unit sphere with the analytic Hessian of the
support functions, a backtracking (Armijo) line search and a step limit, warm-started
from the previous step's normal of the same pair, or, on a cold start, from the best of
the centre line and the 15 separating axes of the two oriented bounding boxes. Any
direction with g < 0 is a certificate of separation and ends the search. Where Newton
does not converge within its budget, a fallback pattern search in the tangent plane
(8 directions, halving step; it needs no derivatives and so copes with the near-kinks
of g at the face normals of blocky shapes) finishes the job from the best point found;
both outcomes are counted (``STAT_*``).

Spheres take an exact path: overlap = r_i + r_j - |d|.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .._jit import kernel
from ..rotation import rotate_inverse_scalar, rotate_scalar
from ..shape import support_hessian_scalar, support_point_scalar

# status codes
APART = 0
TOUCHING = 1
SEPARATED = 2  # apart, and out[1:4] holds a direction that separates the two (g < 0)

# kinds of warm start
WARM_NONE = 0
WARM_NORMAL = 1  # last step's contact normal
WARM_SEPARATING = 2  # last step's separating direction

NEWTON_MAX_ITER = 50
FALLBACK_MIN_STEP = 1e-13  # rad
STEP_TOL = 1e-12  # rad: converged when a Newton step is this small
GRAD_TOL = 1e-13  # relative to the pair's size: tangential gradient |(P_i - P_j)_t|
MAX_STEP = 0.5  # rad, Newton step limit
VALUE_TOL = 1e-14  # relative to the pair's size: a predicted decrease of g this small is round-off
ANGLE_TOL = 1e-8  # rad: ... together with a Newton step this small means converged


@njit(cache=True, error_model="numpy", inline="always")
def _g_eval(nx, ny, nz, qi, si, qj, sj, dx, dy, dz):
    """g(n) and the world support points relative to x_i (m): P_i - x_i, P_j - x_i."""
    bx, by, bz = rotate_inverse_scalar(qi[0], qi[1], qi[2], qi[3], nx, ny, nz)
    sx, sy, sz, hi = support_point_scalar(bx, by, bz, si[0], si[1], si[2], si[3], si[4])
    pix, piy, piz = rotate_scalar(qi[0], qi[1], qi[2], qi[3], sx, sy, sz)
    bx, by, bz = rotate_inverse_scalar(qj[0], qj[1], qj[2], qj[3], -nx, -ny, -nz)
    sx, sy, sz, hj = support_point_scalar(bx, by, bz, sj[0], sj[1], sj[2], sj[3], sj[4])
    pjx, pjy, pjz = rotate_scalar(qj[0], qj[1], qj[2], qj[3], sx, sy, sz)
    g = hi + hj - (nx * dx + ny * dy + nz * dz)
    return g, pix, piy, piz, pjx + dx, pjy + dy, pjz + dz


@njit(cache=True, error_model="numpy", inline="always")
def _body_eval(q, s, nx, ny, nz, e1x, e1y, e1z, e2x, e2y, e2z, kink_scaled):
    """h(n) (m), the world support point relative to the centre (m) and the tangent
    Hessian forms (e1.H e1, e1.H e2, e2.H e2) (m) of one body at world direction n (of
    the kink-preconditioned Hessian with ``kink_scaled``, see shape._qnorm_parts)."""
    bx, by, bz = rotate_inverse_scalar(q[0], q[1], q[2], q[3], nx, ny, nz)
    u1x, u1y, u1z = rotate_inverse_scalar(q[0], q[1], q[2], q[3], e1x, e1y, e1z)
    u2x, u2y, u2z = rotate_inverse_scalar(q[0], q[1], q[2], q[3], e2x, e2y, e2z)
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
def _tangent_basis(nx, ny, nz):
    """Two unit vectors orthogonal to the unit n and to each other."""
    if abs(nx) < 0.57:
        ax, ay, az = 1.0, 0.0, 0.0
    elif abs(ny) < 0.57:
        ax, ay, az = 0.0, 1.0, 0.0
    else:
        ax, ay, az = 0.0, 0.0, 1.0
    # e1 = normalize(a - (a.n) n)
    an = ax * nx + ay * ny + az * nz
    e1x, e1y, e1z = ax - an * nx, ay - an * ny, az - an * nz
    s = 1.0 / math.sqrt(e1x * e1x + e1y * e1y + e1z * e1z)
    e1x, e1y, e1z = e1x * s, e1y * s, e1z * s
    e2x = ny * e1z - nz * e1y
    e2y = nz * e1x - nx * e1z
    e2z = nx * e1y - ny * e1x
    return e1x, e1y, e1z, e2x, e2y, e2z


@njit(cache=True, error_model="numpy", inline="always")
def _normalized(x, y, z):
    s = 1.0 / math.sqrt(x * x + y * y + z * z)
    return x * s, y * s, z * s


@njit(cache=True, error_model="numpy")
def _body_hessian_forms(q, s, nx, ny, nz, e1x, e1y, e1z, e2x, e2y, e2z, kink_scaled):
    """(e1.H e1, e1.H e2, e2.H e2) of the world-frame Hessian of h at world direction n
    (the tangent forms of _body_eval)."""
    r = _body_eval(q, s, nx, ny, nz, e1x, e1y, e1z, e2x, e2y, e2z, kink_scaled)
    return r[4], r[5], r[6]


@njit(cache=True, error_model="numpy")
def _obb_axes_overlap(qi, si, qj, sj, dx, dy, dz, axes_out):
    """Separating-axis test of the two oriented bounding boxes (half extents a, b, c).

    Fills axes_out[k] = (ax, ay, az, overlap along the axis) for the 15 SAT axes
    (degenerate cross products get overlap +inf) and returns True when some axis
    separates the boxes (then the superquadrics are apart too)."""
    # box axes in world: columns of R
    ri = (rotate_scalar(qi[0], qi[1], qi[2], qi[3], 1.0, 0.0, 0.0),
          rotate_scalar(qi[0], qi[1], qi[2], qi[3], 0.0, 1.0, 0.0),
          rotate_scalar(qi[0], qi[1], qi[2], qi[3], 0.0, 0.0, 1.0))  # fmt: skip
    rj = (rotate_scalar(qj[0], qj[1], qj[2], qj[3], 1.0, 0.0, 0.0),
          rotate_scalar(qj[0], qj[1], qj[2], qj[3], 0.0, 1.0, 0.0),
          rotate_scalar(qj[0], qj[1], qj[2], qj[3], 0.0, 0.0, 1.0))  # fmt: skip
    scale = max(si[0], si[1], si[2], sj[0], sj[1], sj[2])
    separated = False
    k = 0
    for kind in range(3):
        for m in range(3 if kind < 2 else 9):
            if kind == 0:
                ax, ay, az = ri[m]
            elif kind == 1:
                ax, ay, az = rj[m]
            else:
                u = ri[m // 3]
                v = rj[m % 3]
                ax = u[1] * v[2] - u[2] * v[1]
                ay = u[2] * v[0] - u[0] * v[2]
                az = u[0] * v[1] - u[1] * v[0]
                length = math.sqrt(ax * ax + ay * ay + az * az)
                if length < 1e-9:
                    axes_out[k, 0] = 0.0
                    axes_out[k, 1] = 0.0
                    axes_out[k, 2] = 0.0
                    axes_out[k, 3] = math.inf
                    k += 1
                    continue
                ax, ay, az = ax / length, ay / length, az / length
            dist = ax * dx + ay * dy + az * dz
            if dist < 0.0:
                ax, ay, az, dist = -ax, -ay, -az, -dist
            rad_i = 0.0
            rad_j = 0.0
            for t in range(3):
                rad_i += si[t] * abs(ri[t][0] * ax + ri[t][1] * ay + ri[t][2] * az)
                rad_j += sj[t] * abs(rj[t][0] * ax + rj[t][1] * ay + rj[t][2] * az)
            overlap = rad_i + rad_j - dist
            axes_out[k, 0] = ax
            axes_out[k, 1] = ay
            axes_out[k, 2] = az
            axes_out[k, 3] = overlap
            if overlap < -1e-12 * scale:
                separated = True
            k += 1
    return separated


@njit(cache=True, error_model="numpy")
def _probe(nx, ny, nz, g, qi, si, qj, sj, dx, dy, dz, scale):
    """Look for a lower g in 8 tangent directions at 1e-3, 1e-5 and 1e-7 rad around n.

    This certifies the minima where Newton stops on a tiny step: at the exact kinks of
    blocky shapes (face normals) the Hessian is huge and the step tiny even where g still
    falls, possibly only along a diagonal of the tangent plane. Returns (found, n', g',
    P_i', P_j') with the first lower point found (Newton resumes from it)."""
    e1x, e1y, e1z, e2x, e2y, e2z = _tangent_basis(nx, ny, nz)
    c = math.sqrt(0.5)
    eps = 1e-3
    for _ in range(3):
        for k in range(8):
            w1, w2 = _compass(k, c)
            tx, ty, tz = _normalized(nx + eps * (w1 * e1x + w2 * e2x), ny + eps * (w1 * e1y + w2 * e2y),
                                     nz + eps * (w1 * e1z + w2 * e2z))  # fmt: skip
            r = _g_eval(tx, ty, tz, qi, si, qj, sj, dx, dy, dz)
            if r[0] < g - 1e-14 * scale:
                return True, tx, ty, tz, r[0], r[1], r[2], r[3], r[4], r[5], r[6]
        eps *= 1e-2
    return False, nx, ny, nz, g, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0


@njit(cache=True, error_model="numpy", inline="always")
def _compass(k, c):
    """The k-th of 8 unit directions in the tangent plane (axes, then diagonals)."""
    if k < 4:
        u = 1.0 if k % 2 == 0 else -1.0
        return (u, 0.0) if k < 2 else (0.0, u)
    return (c if k % 2 == 0 else -c), (c if k < 6 else -c)


@njit(cache=True, error_model="numpy")
def _newton_step(qi, si, qj, sj, nx, ny, nz, e1x, e1y, e1z, e2x, e2y, e2z, G1, G2, g, scale, kink_scaled):
    """Newton step (tangent coordinates) for g on the sphere: the tangent Hessian is
    T (H_i + H_j) T - g I (the sphere's curvature, since n . grad g = g)."""
    a11, a12, a22 = _body_hessian_forms(qi, si, nx, ny, nz, e1x, e1y, e1z, e2x, e2y, e2z, kink_scaled)
    b11, b12, b22 = _body_hessian_forms(qj, sj, -nx, -ny, -nz, e1x, e1y, e1z, e2x, e2y, e2z, kink_scaled)
    H11 = a11 + b11 - g
    H12 = a12 + b12
    H22 = a22 + b22 - g
    det = H11 * H22 - H12 * H12
    if H11 > 0.0 and det > 1e-300:
        return -(H22 * G1 - H12 * G2) / det, -(-H12 * G1 + H11 * G2) / det
    # not positive definite: steepest descent scaled by the size
    return -G1 / scale, -G2 / scale


@njit(cache=True, error_model="numpy")
def _newton(nx, ny, nz, qi, si, qj, sj, dx, dy, dz, scale, max_iter):
    """Newton on the sphere from n. Returns (converged, iterations, g, n, P_i, P_j),
    with converged = 2 when a separating direction was found (g < 0)."""
    g, pix, piy, piz, pjx, pjy, pjz = _g_eval(nx, ny, nz, qi, si, qj, sj, dx, dy, dz)
    return _newton_from(nx, ny, nz, g, pix, piy, piz, pjx, pjy, pjz, qi, si, qj, sj, dx, dy, dz, scale, max_iter)


@njit(cache=True, error_model="numpy")
def _newton_from(nx, ny, nz, g, pix, piy, piz, pjx, pjy, pjz, qi, si, qj, sj, dx, dy, dz, scale, max_iter):
    """_newton with g and the support points at n already evaluated."""
    it = 0
    while it < max_iter:
        if g < 0.0:
            return 2, it, g, nx, ny, nz, pix, piy, piz, pjx, pjy, pjz
        it += 1
        gx, gy, gz = pix - pjx, piy - pjy, piz - pjz
        e1x, e1y, e1z, e2x, e2y, e2z = _tangent_basis(nx, ny, nz)
        G1 = e1x * gx + e1y * gy + e1z * gz
        G2 = e2x * gx + e2y * gy + e2z * gz
        if math.sqrt(G1 * G1 + G2 * G2) <= GRAD_TOL * scale:
            return 1, it, g, nx, ny, nz, pix, piy, piz, pjx, pjy, pjz
        # two candidate steps at full length: the true Newton step and the
        # kink-preconditioned one (exact at the face-normal kinks of blocky shapes); take
        # the lower if it decreases g enough, else backtrack along the true Newton step
        s1, s2 = _newton_step(qi, si, qj, sj, nx, ny, nz, e1x, e1y, e1z, e2x, e2y, e2z, G1, G2, g, scale, False)
        if -(G1 * s1 + G2 * s2) <= VALUE_TOL * scale and math.sqrt(s1 * s1 + s2 * s2) <= ANGLE_TOL:
            # the predicted decrease is at round-off level of g and the step below the
            # angle tolerance: converged (g itself can no longer confirm a decrease)
            tx, ty, tz = _normalized(nx + s1 * e1x + s2 * e2x, ny + s1 * e1y + s2 * e2y, nz + s1 * e1z + s2 * e2z)
            r = _g_eval(tx, ty, tz, qi, si, qj, sj, dx, dy, dz)
            if r[0] <= g + VALUE_TOL * scale:
                nx, ny, nz = tx, ty, tz
                g, pix, piy, piz, pjx, pjy, pjz = r
            return (2 if g < 0.0 else 1), it, g, nx, ny, nz, pix, piy, piz, pjx, pjy, pjz
        blocky = max(si[3], si[4], sj[3], sj[4]) > 2.0
        if blocky:
            k1, k2 = _newton_step(qi, si, qj, sj, nx, ny, nz, e1x, e1y, e1z, e2x, e2y, e2z, G1, G2, g, scale, True)
        else:  # ellipsoids: no kinks, the preconditioned step is the Newton step
            k1, k2 = s1, s2
        best_g = math.inf
        best_cand = -1
        for cand in range(2 if blocky else 1):
            c1, c2 = (s1, s2) if cand == 0 else (k1, k2)
            clen = math.sqrt(c1 * c1 + c2 * c2)
            if clen > MAX_STEP:
                continue
            tx, ty, tz = _normalized(nx + c1 * e1x + c2 * e2x, ny + c1 * e1y + c2 * e2y, nz + c1 * e1z + c2 * e2z)
            rc = _g_eval(tx, ty, tz, qi, si, qj, sj, dx, dy, dz)
            if (rc[0] <= g + 1e-4 * (G1 * c1 + G2 * c2) or rc[0] < 0.0) and rc[0] < best_g:
                best_g, best_len, r, bx, by, bz = rc[0], clen, rc, tx, ty, tz
                best_cand = cand
        if best_g < math.inf and best_cand == 1:
            # the preconditioned step undershoots where the minimum lies off the kink
            # (it converges like a secant through the kink): extend it while g falls
            c1, c2 = k1, k2
            for _ in range(4):
                c1 *= 2.0
                c2 *= 2.0
                clen = math.sqrt(c1 * c1 + c2 * c2)
                if clen > MAX_STEP:
                    break
                tx, ty, tz = _normalized(nx + c1 * e1x + c2 * e2x, ny + c1 * e1y + c2 * e2y, nz + c1 * e1z + c2 * e2z)
                rc = _g_eval(tx, ty, tz, qi, si, qj, sj, dx, dy, dz)
                if rc[0] >= best_g:
                    break
                best_g, best_len, r, bx, by, bz = rc[0], clen, rc, tx, ty, tz
        if best_g < math.inf:
            nx, ny, nz = bx, by, bz
            g, pix, piy, piz, pjx, pjy, pjz = r
            if best_len < STEP_TOL:
                if g < 0.0:
                    return 2, it, g, nx, ny, nz, pix, piy, piz, pjx, pjy, pjz
                p = _probe(nx, ny, nz, g, qi, si, qj, sj, dx, dy, dz, scale)
                if not p[0]:
                    return 1, it, g, nx, ny, nz, pix, piy, piz, pjx, pjy, pjz
                nx, ny, nz, g, pix, piy, piz, pjx, pjy, pjz = p[1:]
            continue
        slen = math.sqrt(s1 * s1 + s2 * s2)
        if slen > MAX_STEP:
            s1 *= MAX_STEP / slen
            s2 *= MAX_STEP / slen
            slen = MAX_STEP
        slope = G1 * s1 + G2 * s2  # directional derivative along the step (< 0)
        alpha = 1.0
        accepted = False
        for _ in range(60):
            tx = nx + alpha * (s1 * e1x + s2 * e2x)
            ty = ny + alpha * (s1 * e1y + s2 * e2y)
            tz = nz + alpha * (s1 * e1z + s2 * e2z)
            tx, ty, tz = _normalized(tx, ty, tz)
            r = _g_eval(tx, ty, tz, qi, si, qj, sj, dx, dy, dz)
            if r[0] <= g + 1e-4 * alpha * slope or r[0] < 0.0:
                accepted = True
                break
            alpha *= 0.5
            if alpha * slen < 1e-16:
                break
        if accepted:
            nx, ny, nz = tx, ty, tz
            g, pix, piy, piz, pjx, pjy, pjz = r
            if g < 0.0:
                return 2, it, g, nx, ny, nz, pix, piy, piz, pjx, pjy, pjz
            if alpha * slen >= STEP_TOL:
                continue
        # no decrease along the Newton direction, or a tiny step: a minimum at round-off
        # level, or a near-kink of g (blocky faces) that Newton cannot resolve; the probe
        # tells which, and Newton resumes from a lower point if it finds one
        p = _probe(nx, ny, nz, g, qi, si, qj, sj, dx, dy, dz, scale)
        if not p[0]:
            return 1, it, g, nx, ny, nz, pix, piy, piz, pjx, pjy, pjz
        nx, ny, nz, g, pix, piy, piz, pjx, pjy, pjz = p[1:]
    if g < 0.0:
        return 2, it, g, nx, ny, nz, pix, piy, piz, pjx, pjy, pjz
    return 0, it, g, nx, ny, nz, pix, piy, piz, pjx, pjy, pjz


@njit(cache=True, error_model="numpy")
def _pattern_search(nx, ny, nz, qi, si, qj, sj, dx, dy, dz, step, scale):
    """Derivative-free fallback: compass search with 8 tangent directions, a sufficient
    decrease of 1e-4 step^2 size per move, and halving steps down to FALLBACK_MIN_STEP
    rad (Kolda, Lewis & Torczon, SIAM Review 45, 385, 2003). Terminates at a local
    minimum of g to that step (and after at most 20 000 evaluations)."""
    g, pix, piy, piz, pjx, pjy, pjz = _g_eval(nx, ny, nz, qi, si, qj, sj, dx, dy, dz)
    evals = 1
    c = math.sqrt(0.5)
    while step > FALLBACK_MIN_STEP and g >= 0.0 and evals < 20000:
        e1x, e1y, e1z, e2x, e2y, e2z = _tangent_basis(nx, ny, nz)
        improved = False
        for k in range(8):
            w1, w2 = _compass(k, c)
            tx, ty, tz = _normalized(nx + step * (w1 * e1x + w2 * e2x), ny + step * (w1 * e1y + w2 * e2y),
                                     nz + step * (w1 * e1z + w2 * e2z))  # fmt: skip
            r = _g_eval(tx, ty, tz, qi, si, qj, sj, dx, dy, dz)
            evals += 1
            if r[0] < g - 1e-4 * step * step * scale:  # sufficient decrease
                nx, ny, nz = tx, ty, tz
                g, pix, piy, piz, pjx, pjy, pjz = r
                improved = True
                break
        if not improved:
            step *= 0.5
    return evals, g, nx, ny, nz, pix, piy, piz, pjx, pjy, pjz


#: a touching pair is updated by one Newton step from last step's normal n (its g, support
#: points and Hessians evaluated once, the values at the new normal predicted by the
#: quadratic model: g + G.s/2, P + H s) when that step is below PERSIST_STEP (rad) and the
#: decrease of g it predicts below PERSIST_VALUE_TOL x the pair's size. The prediction's
#: error is of higher order (below 1e-14 x size at these bounds); a pair whose pose
#: changed more gets the full solve.
PERSIST_STEP = 1e-4
PERSIST_VALUE_TOL = 1e-9
#: ... and, where the plain steps diverge at a kink, PERSIST_KINK_VALUE_TOL for the steps
#: with the kink-preconditioned Hessian (whose values are reported unextrapolated)
PERSIST_KINK_VALUE_TOL = 1e-12
#: ... taking up to this many plain Newton steps, each below PERSIST_MAX_STEP (rad)
PERSIST_ITERATIONS = 3
PERSIST_MAX_STEP = 1e-2
#: every this many steps (staggered over the pairs) a followed contact is also checked
#: against the boxes' axis of least overlap (_better_axis: the box test and one g); where
#: that axis gives a lower g (a switch of the deepest face or edge) the full solve runs
VERIFY_INTERVAL = 8


@njit(cache=True, error_model="numpy")
def _persist(nx, ny, nz, qi, si, qj, sj, dx, dy, dz, scale, kink_scaled):
    """Up to PERSIST_ITERATIONS plain Newton steps from the unit n (each from one fused
    evaluation of g, the support points and the Hessians). Returns (status, Newton
    evaluations, g, P_i, P_j relative to x_i, contact normal, next warm start): TOUCHING
    with the values predicted after the last step once a step is accepted (see
    PERSIST_STEP), SEPARATED (g(n) < 0: a certificate), else APART (the caller solves
    from scratch). With ``kink_scaled`` the steps use the kink-preconditioned Hessian
    (they converge where the true one overshoots, at the face normals of blocky shapes,
    but its quadratic model predicts less well): an accepted step then reports the values
    evaluated at the normal before it (exact there, above the minimum by about the
    predicted decrease) and that normal, with the stepped one as the next warm start."""
    last_step2 = math.inf
    it = 0
    for it in range(PERSIST_ITERATIONS):
        e1x, e1y, e1z, e2x, e2y, e2z = _tangent_basis(nx, ny, nz)
        hi, pix, piy, piz, a11, a12, a22 = _body_eval(qi, si, nx, ny, nz, e1x, e1y, e1z, e2x, e2y, e2z, kink_scaled)
        hj, pjx, pjy, pjz, b11, b12, b22 = _body_eval(qj, sj, -nx, -ny, -nz, e1x, e1y, e1z, e2x, e2y, e2z,
                                                      kink_scaled)  # fmt: skip
        g = hi + hj - (nx * dx + ny * dy + nz * dz)
        pjx, pjy, pjz = pjx + dx, pjy + dy, pjz + dz
        if g < 0.0:
            return SEPARATED, it + 1, g, pix, piy, piz, pjx, pjy, pjz, nx, ny, nz, nx, ny, nz
        gx, gy, gz = pix - pjx, piy - pjy, piz - pjz
        G1 = e1x * gx + e1y * gy + e1z * gz
        G2 = e2x * gx + e2y * gy + e2z * gz
        H11 = a11 + b11 - g
        H12 = a12 + b12
        H22 = a22 + b22 - g
        det = H11 * H22 - H12 * H12
        if not (H11 > 0.0 and det > 1e-300):
            break
        s1 = -(H22 * G1 - H12 * G2) / det
        s2 = -(-H12 * G1 + H11 * G2) / det
        step2 = s1 * s1 + s2 * s2
        mx, my, mz = _normalized(nx + s1 * e1x + s2 * e2x, ny + s1 * e1y + s2 * e2y, nz + s1 * e1z + s2 * e2z)
        decrease = -0.5 * (G1 * s1 + G2 * s2)
        # accepted when small, and not predicting a minimum at or below zero (a pair about
        # to part: the full solve decides, with a certificate)
        tol = (PERSIST_KINK_VALUE_TOL if kink_scaled else PERSIST_VALUE_TOL) * scale
        if step2 <= PERSIST_STEP * PERSIST_STEP and decrease <= tol and decrease < g:
            if kink_scaled:
                return TOUCHING, it + 1, g, pix, piy, piz, pjx, pjy, pjz, nx, ny, nz, mx, my, mz
            # dP_i = H_i dn and dP_j = -H_j dn, both in the tangent plane (H n = 0)
            ci1, ci2 = a11 * s1 + a12 * s2, a12 * s1 + a22 * s2
            cj1, cj2 = b11 * s1 + b12 * s2, b12 * s1 + b22 * s2
            return (TOUCHING, it + 1, g - decrease, pix + ci1 * e1x + ci2 * e2x, piy + ci1 * e1y + ci2 * e2y,
                    piz + ci1 * e1z + ci2 * e2z, pjx - cj1 * e1x - cj2 * e2x, pjy - cj1 * e1y - cj2 * e2y,
                    pjz - cj1 * e1z - cj2 * e2z, mx, my, mz, mx, my, mz)  # fmt: skip
        if step2 > PERSIST_MAX_STEP * PERSIST_MAX_STEP or step2 > last_step2:
            # far from the last solution, or diverging (the overshoot of the true Hessian at
            # the face-normal kinks of blocky shapes): the full solve
            break
        last_step2 = step2
        nx, ny, nz = mx, my, mz
    return APART, it + 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, nx, ny, nz, nx, ny, nz


@njit(cache=True, error_model="numpy")
def _better_axis(qi, si, qj, sj, dx, dy, dz, obb_axes, g, scale):
    """Whether the separating axis of least overlap of the two oriented boxes gives a g
    below ``g`` (m), or the boxes are apart: then the contact is solved afresh."""
    if _obb_axes_overlap(qi, si, qj, sj, dx, dy, dz, obb_axes):
        return True
    best = 0
    for k in range(15):
        if obb_axes[k, 3] < obb_axes[best, 3]:
            best = k
    r = _g_eval(obb_axes[best, 0], obb_axes[best, 1], obb_axes[best, 2], qi, si, qj, sj, dx, dy, dz)
    return r[0] < g - VALUE_TOL * scale


@njit(cache=True, error_model="numpy")
def superquadric_pair(xi, qi, si, ri, xj, qj, sj, rj, warm, warm_kind, obb_axes, out, verify=True):
    """Contact of superquadric i (centre xi (m), orientation qi, shape si = (a, b, c, e1,
    e2), bounding radius ri (m)) with superquadric j. ``warm`` (3,) is last step's
    normal (warm_kind WARM_NORMAL) or separating direction (WARM_SEPARATING: if it still
    separates, one evaluation of g proves the pair apart; else a cold start), or unused
    (WARM_NONE). With a normal, up to three Newton steps from it give the contact when
    they converge (PERSIST_STEP); with ``verify`` the boxes' axis of least overlap is
    tried too (_better_axis); else the full solve runs. ``obb_axes`` (15, 4) is scratch.
    Fills out = (overlap, nx, ny, nz, px, py, pz, Pix, Piy, Piz, Pjx, Pjy, Pjz) with world
    points when touching, out[1:4] = a separating direction when SEPARATED, and returns (status, newton iterations,
    fallback used, fallback still unconverged, rejected by bounding sphere, rejected by
    OBB, next step's warm start (3 floats))."""
    dx, dy, dz = xj[0] - xi[0], xj[1] - xi[1], xj[2] - xi[2]
    dist = math.sqrt(dx * dx + dy * dy + dz * dz)
    if dist >= ri + rj:
        return APART, 0, False, False, True, False, 0.0, 0.0, 0.0
    if is_sphere(si) and is_sphere(sj):
        hit, rejected = _sphere_contact(xi, xj, si[0], sj[0], out)
        return (TOUCHING if hit else APART), 0, False, False, rejected, False, out[1], out[2], out[3]
    scale = max(si[0], si[1], si[2], sj[0], sj[1], sj[2])
    persisted = 0  # Newton evaluations spent following the contact before a full solve
    if warm_kind == WARM_NORMAL:  # touching last step: most pairs have barely moved
        nx, ny, nz = _normalized(warm[0], warm[1], warm[2])
        p = _persist(nx, ny, nz, qi, si, qj, sj, dx, dy, dz, scale, False)
        if p[0] == APART and max(si[3], si[4], sj[3], sj[4]) > 2.0:  # diverging at a kink?
            k = _persist(nx, ny, nz, qi, si, qj, sj, dx, dy, dz, scale, True)
            p = (k[0], p[1] + k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8], k[9], k[10], k[11], k[12], k[13],
                 k[14])  # fmt: skip
        persisted = p[1]
        if p[0] == SEPARATED:
            return _separated(out, p[9], p[10], p[11]), p[1], False, False, False, False, p[9], p[10], p[11]
        # verification: the boxes' axis of least overlap must not give a lower g (a switch
        # of the deepest face or edge onto that axis, which following one minimum cannot see)
        if p[0] == TOUCHING and (not verify or not _better_axis(qi, si, qj, sj, dx, dy, dz, obb_axes, p[2], scale)):
            _fill(out, p[2], p[9], p[10], p[11], xi, p[3], p[4], p[5], p[6], p[7], p[8])
            return TOUCHING, p[1], False, False, False, False, p[12], p[13], p[14]
    if warm_kind == WARM_SEPARATING:  # apart last step: most pairs still are (before the box test: cheaper)
        nx, ny, nz = _normalized(warm[0], warm[1], warm[2])
        if _g_eval(nx, ny, nz, qi, si, qj, sj, dx, dy, dz)[0] < 0.0:
            return _separated(out, nx, ny, nz), 0, False, False, False, False, nx, ny, nz
    if _obb_axes_overlap(qi, si, qj, sj, dx, dy, dz, obb_axes):
        return APART, 0, False, False, False, True, 0.0, 0.0, 0.0
    use_warm = warm_kind == WARM_NORMAL
    # starting direction
    if use_warm:
        nx, ny, nz = _normalized(warm[0], warm[1], warm[2])
    elif dist > 0.0:
        nx, ny, nz = dx / dist, dy / dist, dz / dist
    else:
        nx, ny, nz = 0.0, 0.0, 1.0
    r0 = _g_eval(nx, ny, nz, qi, si, qj, sj, dx, dy, dz)
    g0 = r0[0]
    # alternative starts from the boxes' separating axes: all 15 on a cold start; when
    # warm, only the axis of least box overlap (catches a switch of the deepest face)
    best_axis = 0
    for k in range(15):
        if obb_axes[k, 3] < obb_axes[best_axis, 3]:
            best_axis = k
    for k in range(15):
        if obb_axes[k, 3] == math.inf or (use_warm and k != best_axis):
            continue
        r = _g_eval(obb_axes[k, 0], obb_axes[k, 1], obb_axes[k, 2], qi, si, qj, sj, dx, dy, dz)
        if r[0] < g0:
            g0, r0 = r[0], r
            nx, ny, nz = obb_axes[k, 0], obb_axes[k, 1], obb_axes[k, 2]
    if g0 < 0.0:
        return _separated(out, nx, ny, nz), persisted, False, False, False, False, nx, ny, nz
    conv, iters, g, nx, ny, nz, pix, piy, piz, pjx, pjy, pjz = _newton_from(
        nx, ny, nz, g0, r0[1], r0[2], r0[3], r0[4], r0[5], r0[6], qi, si, qj, sj, dx, dy, dz, scale, NEWTON_MAX_ITER
    )
    iters += persisted
    fallback = False
    unconverged = False
    if conv == 0:
        fallback = True
        evals, g, nx, ny, nz, pix, piy, piz, pjx, pjy, pjz = _pattern_search(
            nx, ny, nz, qi, si, qj, sj, dx, dy, dz, 0.05, scale
        )
        unconverged = evals >= 20000
        # polish with Newton from the pattern-search point
        conv, it2, g2, mx, my, mz, a0, a1, a2, b0, b1, b2 = _newton(
            nx, ny, nz, qi, si, qj, sj, dx, dy, dz, scale, NEWTON_MAX_ITER
        )
        iters += it2
        if g2 <= g:
            g, nx, ny, nz, pix, piy, piz, pjx, pjy, pjz = g2, mx, my, mz, a0, a1, a2, b0, b1, b2
    if g <= 0.0:
        return _separated(out, nx, ny, nz), iters, fallback, unconverged, False, False, nx, ny, nz
    _fill(out, g, nx, ny, nz, xi, pix, piy, piz, pjx, pjy, pjz)
    return TOUCHING, iters, fallback, unconverged, False, False, nx, ny, nz


@njit(cache=True, error_model="numpy", inline="always")
def _separated(out, nx, ny, nz):
    out[1] = nx
    out[2] = ny
    out[3] = nz
    return SEPARATED


@njit(cache=True, error_model="numpy", inline="always")
def _fill(out, overlap, nx, ny, nz, xi, pix, piy, piz, pjx, pjy, pjz):
    out[0] = overlap
    out[1] = nx
    out[2] = ny
    out[3] = nz
    out[4] = xi[0] + 0.5 * (pix + pjx)
    out[5] = xi[1] + 0.5 * (piy + pjy)
    out[6] = xi[2] + 0.5 * (piz + pjz)
    out[7] = xi[0] + pix
    out[8] = xi[1] + piy
    out[9] = xi[2] + piz
    out[10] = xi[0] + pjx
    out[11] = xi[1] + pjy
    out[12] = xi[2] + pjz


@njit(cache=True, error_model="numpy", inline="always")
def plane_contact(x, q, s, px, py, pz, nx, ny, nz, out):
    """Contact of a superquadric (centre x (m), orientation q, shape s) with the plane
    through p with unit normal n pointing to the side where particles live.

    Exact: the deepest point is the support point along -n. Fills out = (overlap,
    normal (particle -> wall, = -n), contact point, deepest point P_i, its projection on
    the plane) and returns TOUCHING or APART."""
    dist = (x[0] - px) * nx + (x[1] - py) * ny + (x[2] - pz) * nz
    if dist > 0.0 and dist * dist > s[0] * s[0] + s[1] * s[1] + s[2] * s[2]:
        return APART  # farther than the corner of the bounding box: no support point needed
    if is_sphere(s):
        overlap = s[0] - dist
        dix, diy, diz = -s[0] * nx, -s[0] * ny, -s[0] * nz
    else:
        bx, by, bz = rotate_inverse_scalar(q[0], q[1], q[2], q[3], -nx, -ny, -nz)
        sx, sy, sz, h = support_point_scalar(bx, by, bz, s[0], s[1], s[2], s[3], s[4])
        dix, diy, diz = rotate_scalar(q[0], q[1], q[2], q[3], sx, sy, sz)
        overlap = h - dist
    if overlap <= 0.0:
        return APART
    # deepest point P_i = x + di; its projection on the plane is P_i + overlap n
    _fill(out, overlap, -nx, -ny, -nz, x, dix, diy, diz, dix + overlap * nx, diy + overlap * ny,
          diz + overlap * nz)  # fmt: skip
    return TOUCHING


# --- cylinders ------------------------------------------------------------------------------
#: directions sampled across the window of radial directions a particle can reach (odd:
#: the centre's direction is one), before the golden-section refinement of the best two
#: local maxima (cylinder_contact); around the whole circle when the particle reaches the axis
CYLINDER_SAMPLES = 13
CYLINDER_SAMPLES_AROUND = 73
#: the refinement stops when the bracket is this narrow (rad): the extent's error is then
#: below 1e-16 of the particle's size
CYLINDER_ANGLE_TOL = 1e-9


@njit(cache=True, error_model="numpy", inline="always")
def _radial_extent(x, q, s, ax, ay, az, dx, dy, dz, e1, e2, theta, inside):
    """For the radial direction n(theta) = cos(theta) e1 + sin(theta) e2 (unit, normal to
    the axis d through a): the body's extent c.n + h(n) along n (inside) or its least
    extent c.n - h(-n) (outside), c = x - a, h the support function; and the support point
    offset (world, from the centre)."""
    ct, st = math.cos(theta), math.sin(theta)
    nx, ny, nz = ct * e1[0] + st * e2[0], ct * e1[1] + st * e2[1], ct * e1[2] + st * e2[2]
    sign = 1.0 if inside else -1.0
    bx, by, bz = rotate_inverse_scalar(q[0], q[1], q[2], q[3], sign * nx, sign * ny, sign * nz)
    sx, sy, sz, h = support_point_scalar(bx, by, bz, s[0], s[1], s[2], s[3], s[4])
    px, py, pz = rotate_scalar(q[0], q[1], q[2], q[3], sx, sy, sz)
    value = (x[0] - ax) * nx + (x[1] - ay) * ny + (x[2] - az) * nz + sign * h
    return value, px, py, pz, nx, ny, nz


@njit(cache=True, error_model="numpy")
def _golden_max(x, q, s, ax, ay, az, dx, dy, dz, e1, e2, a_t, b_t, inside):
    """Golden-section search for the largest _radial_extent on [a_t, b_t] (rad), to
    CYLINDER_ANGLE_TOL; returns (value, angle)."""
    golden = 0.5 * (math.sqrt(5.0) - 1.0)
    c_t, d_t = b_t - golden * (b_t - a_t), a_t + golden * (b_t - a_t)
    fc = _radial_extent(x, q, s, ax, ay, az, dx, dy, dz, e1, e2, c_t, inside)[0]
    fd = _radial_extent(x, q, s, ax, ay, az, dx, dy, dz, e1, e2, d_t, inside)[0]
    while b_t - a_t > CYLINDER_ANGLE_TOL:
        if fc >= fd:
            b_t, d_t, fd = d_t, c_t, fc
            c_t = b_t - golden * (b_t - a_t)
            fc = _radial_extent(x, q, s, ax, ay, az, dx, dy, dz, e1, e2, c_t, inside)[0]
        else:
            a_t, c_t, fc = c_t, d_t, fd
            d_t = a_t + golden * (b_t - a_t)
            fd = _radial_extent(x, q, s, ax, ay, az, dx, dy, dz, e1, e2, d_t, inside)[0]
    mid = 0.5 * (a_t + b_t)
    return _radial_extent(x, q, s, ax, ay, az, dx, dy, dz, e1, e2, mid, inside)[0], mid


@njit(cache=True, error_model="numpy")
def cylinder_contact(x, q, s, ax, ay, az, dx, dy, dz, radius, inside, out):
    """Contact of a superquadric with the infinite cylinder of ``radius`` (m) about the
    axis through a with unit direction d, the particles ``inside`` it (a drum) or outside
    (a post). Returns TOUCHING or APART and fills out as plane_contact (normal particle ->
    wall).

    Inside, the overlap is the body's largest distance from the axis less the radius: the
    largest distance is max over radial directions n of c.n + h(n) (a convex body's
    farthest point from a line is a support point); outside it is the radius less the
    least distance, max over n of c.n - h(-n) (the distance from a line to a convex body
    not crossing it). Both are maximised over the angle of n: CYLINDER_SAMPLES directions
    across the window the body can reach (half-angle asin(reach / distance of the centre),
    reach = the corner radius of its box; CYLINDER_SAMPLES_AROUND around the circle when
    the body reaches the axis), then golden-section search around the best two sampled
    local maxima (spheres: closed form). A body that encloses a post's axis has no positive
    extent: it is reported as touching with an overlap larger than the radius."""
    cx, cy, cz = x[0] - ax, x[1] - ay, x[2] - az
    t = cx * dx + cy * dy + cz * dz
    rx, ry, rz = cx - t * dx, cy - t * dy, cz - t * dz  # the centre's radial offset
    rho = math.sqrt(rx * rx + ry * ry + rz * rz)
    reach = math.sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2])
    if (inside and rho + reach <= radius) or (not inside and rho - reach >= radius):
        return APART
    # e1 along the centre's radial offset, e2 = d x e1
    if rho > 1e-300:
        e1 = (rx / rho, ry / rho, rz / rho)
    else:  # centre on the axis: any radial direction
        px_, py_, pz_ = (1.0, 0.0, 0.0) if abs(dx) < 0.9 else (0.0, 1.0, 0.0)
        k = px_ * dx + py_ * dy + pz_ * dz
        ex, ey, ez = px_ - k * dx, py_ - k * dy, pz_ - k * dz
        norm = math.sqrt(ex * ex + ey * ey + ez * ez)
        e1 = (ex / norm, ey / norm, ez / norm)
    e2 = (dy * e1[2] - dz * e1[1], dz * e1[0] - dx * e1[2], dx * e1[1] - dy * e1[0])
    if is_sphere(s):
        nx, ny, nz = e1
        r = s[0]
        best = rho + r if inside else rho - r
        sign = 1.0 if inside else -1.0
        px, py, pz = sign * r * nx, sign * r * ny, sign * r * nz
    else:
        # the directions the body can reach; an odd count samples theta = 0, the centre's direction
        full = rho <= reach
        half = math.pi if full else math.asin(reach / rho)
        count = CYLINDER_SAMPLES_AROUND if full else CYLINDER_SAMPLES
        step = 2.0 * half / (count - 1)
        values = np.empty(count)
        for k in range(count):
            values[k] = _radial_extent(x, q, s, ax, ay, az, dx, dy, dz, e1, e2, -half + k * step, inside)[0]
        # refine the two best sampled local maxima (an elongated body has one per end) and keep the larger
        first, second = -1, -1
        for k in range(count - 1 if full else count):  # (around the circle the last is the first again)
            left = values[k - 1] if k > 0 else (values[count - 2] if full else -1e300)
            right = values[k + 1] if k < count - 1 else (values[1] if full else -1e300)
            if values[k] >= left and values[k] >= right:
                if first < 0 or values[k] > values[first]:
                    first, second = k, first
                elif second < 0 or values[k] > values[second]:
                    second = k
        best, theta = -1e300, 0.0
        for k in (first, second):
            if k < 0:
                continue
            value, at = _golden_max(x, q, s, ax, ay, az, dx, dy, dz, e1, e2, -half + (k - 1) * step,
                                    -half + (k + 1) * step, inside)  # fmt: skip
            if value > best:
                best, theta = value, at
        best, px, py, pz, nx, ny, nz = _radial_extent(x, q, s, ax, ay, az, dx, dy, dz, e1, e2, theta, inside)
    overlap = best - radius if inside else radius - best
    if overlap <= 0.0:
        return APART
    wx, wy, wz = (nx, ny, nz) if inside else (-nx, -ny, -nz)  # particle -> wall
    _fill(out, overlap, wx, wy, wz, x, px, py, pz, px - overlap * wx, py - overlap * wy, pz - overlap * wz)
    return TOUCHING


@njit(cache=True, error_model="numpy")
def detect_cylinders(n, x, q, semi_axes, blockiness, cylinders, first_wall, rows, walls, records, start):
    """Rows 0..n-1 against every cylinder (cylinders: (m, 8) axis point, unit direction,
    radius, 1.0 inside / 0.0 outside), appending contacts after the first ``start`` of
    rows/walls/records (wall index first_wall + k for cylinder k), as detect_planes.
    Returns the new total count."""
    cap = rows.shape[0]
    scratch = np.empty(13)
    c = start
    for i in range(n):
        s = (semi_axes[i, 0], semi_axes[i, 1], semi_axes[i, 2], blockiness[i, 0], blockiness[i, 1])
        qi = (q[i, 0], q[i, 1], q[i, 2], q[i, 3])
        for w in range(cylinders.shape[0]):
            cy = cylinders[w]
            if cylinder_contact((x[i, 0], x[i, 1], x[i, 2]), qi, s, cy[0], cy[1], cy[2], cy[3], cy[4], cy[5], cy[6],
                                cy[7] > 0.5, scratch) == TOUCHING:  # fmt: skip
                if c < cap:
                    rows[c], walls[c] = i, first_wall + w
                    for col in range(7):
                        records[c, col] = scratch[col]
                c += 1
    return c


# --- the per-step pair loop ---------------------------------------------------------------
# per-pair flag bits
FLAG_FALLBACK = 1
FLAG_REJECTED_SPHERE = 2
FLAG_REJECTED_OBB = 4
FLAG_UNCONVERGED = 8  # even the fallback hit its evaluation cap (never seen in tests)


@njit(cache=True, error_model="numpy", inline="always")
def _sphere_contact(xi, xj, ri, rj, out):
    """Spheres of radii ri, rj (m) centred at xi, xj: fills out as superquadric_pair does
    when they touch; returns (touching, rejected by the bounding sphere)."""
    dx, dy, dz = xj[0] - xi[0], xj[1] - xi[1], xj[2] - xi[2]
    d2 = dx * dx + dy * dy + dz * dz
    reach = ri + rj
    if d2 >= reach * reach:
        return False, True
    dist = math.sqrt(d2)
    nx, ny, nz = (dx / dist, dy / dist, dz / dist) if dist > 0.0 else (0.0, 0.0, 1.0)
    # deepest points x_i + ri n and x_j - rj n (relative to x_i), the contact point their midpoint
    _fill(out, reach - dist, nx, ny, nz, xi, ri * nx, ri * ny, ri * nz, dx - rj * nx, dy - rj * ny, dz - rj * nz)
    return True, False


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


# columns of detect_pairs' counts: contacts, Newton iterations, rejected by the bounding
# sphere, rejected by the boxes, fallbacks, unconverged
N_COUNTS = 6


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
                it, fallback, unconverged, rej_obb = 0, False, False, False
                hit, rej_sphere = _sphere_contact((x[i, 0], x[i, 1], x[i, 2]), (x[j, 0], x[j, 1], x[j, 2]), si[0],
                                                  sj[0], record)  # fmt: skip
                status = TOUCHING if hit else APART
                if hit:
                    history[k, 0] = record[1]
                    history[k, 1] = record[2]
                    history[k, 2] = record[3]
            else:
                # positions, orientations and the warm start as tuples, not array views: the
                # support functions are called many times per pair, and a view argument costs
                # reference counting at every call (measured: 725 vs 411 ns per g evaluation)
                status, it, fallback, unconverged, rej_sphere, rej_obb, wx, wy, wz = superquadric_pair(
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
            touching[k] = hit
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


detect_pairs = kernel(_detect_pairs)


@njit(cache=True, error_model="numpy")
def detect_planes(n, x, q, semi_axes, blockiness, planes, rows, walls, records):
    """Rows 0..n-1 against every plane (planes: (m, 6) point, unit normal), one serial
    pass that writes only the contacts: contact c is row rows[c] on plane walls[c] with
    records[c] = (overlap, normal, point) as plane_contact's out[:7]. Returns the number
    of contacts; where it exceeds len(rows), only that many were written (call again
    with larger arrays). Most particles are rejected by plane_contact's first test, so
    a serial pass with no per-pair storage beats a parallel one over all pairs."""
    m = planes.shape[0]
    cap = rows.shape[0]
    scratch = np.empty(13)
    c = 0
    for i in range(n):
        x0, x1, x2 = x[i, 0], x[i, 1], x[i, 2]
        reach2 = semi_axes[i, 0] ** 2 + semi_axes[i, 1] ** 2 + semi_axes[i, 2] ** 2
        for w in range(m):
            # plane_contact's first test, hoisted: most particles are far from most planes
            # (3x faster than entering plane_contact, measured)
            px, py, pz, nx, ny, nz = planes[w, 0], planes[w, 1], planes[w, 2], planes[w, 3], planes[w, 4], planes[w, 5]
            dist = (x0 - px) * nx + (x1 - py) * ny + (x2 - pz) * nz
            if dist > 0.0 and dist * dist > reach2:
                continue
            s = (semi_axes[i, 0], semi_axes[i, 1], semi_axes[i, 2], blockiness[i, 0], blockiness[i, 1])
            qi = (q[i, 0], q[i, 1], q[i, 2], q[i, 3])
            if plane_contact((x0, x1, x2), qi, s, px, py, pz, nx, ny, nz, scratch) == TOUCHING:
                if c < cap:
                    rows[c], walls[c] = i, w
                    for col in range(7):
                        records[c, col] = scratch[col]
                c += 1
    return c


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
