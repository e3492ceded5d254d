"""The patch contact model: flat faces in contact as a pressure over a patch
(``contact_model = "patch"``; the derivation is in docs/algorithms.md, "Patch contact").

The point model reduces a contact to its deepest point. Where two faces come parallel that
point jumps across the face, and the lever arm with it: a block on a floor rocks forever.
The patch model takes, for a contact of two *faces* (a body's face: its surface around a
body axis k, the contact normal in body coordinates within FACE_ANGLE of +-e_k, the face
flat: its profile's exponents, e1 for the z face and e1 and e2 for the x and y faces, at
least PATCH_MIN_BLOCKINESS), the elastic energy of the overlap's thickness field d,

    U = K_PATCH E* I2.5^2 / I2^(3/2),   I_m = integral of d^m dA over the patch,

a form exact for Hertz's paraboloids and the flat punch alike up to a constant: K_PATCH
puts its force within 5.4% of Sneddon's (1965) exact solution for every axisymmetric
power-law face z = A r^n with n >= 4 (the flat punch, n -> inf, included: -5.2%; 20:
0.0%; 8: +3.1%) and 6.7% of Hertz's (n = 2). The integral is a quadrature over a grid fixed
in the sampled body's frame (PATCH_GRID x PATCH_GRID points over its face, each weighted by
its cell's area), so U is a function of the two bodies' poses alone, and the wrench is its
exact gradient: each sample s inside the other body carries the force p_s g_s,
p_s = dU/dd_s = K_PATCH E* w_s (I2.5 / I2^(3/2)) (5 d_s^1.5 - 3 (I2.5 / I2) d_s), along
g_s = -grad d_s. Elastic contacts conserve energy, and the force and torque move
continuously with the poses: a sample entering the patch adds a force that grows from zero
as d_s (an energy of lower moments, d_s^1.5 at entry, measured a 20x larger energy error).
The depth of a sample in the other body is:

* a plane: its distance below the plane (exact);
* a drum (a cylinder wall with the particle inside; a post's face contact is a line, the
  point model's): its distance beyond the cylinder's surface (exact);
* a superquadric O: d = L (1 - G_O(s)), G_O = F_O^(1/e1) (F_O the inside-outside function
  of eq. 1, G_O homogeneous of degree 1) and L the semi-axis of O's facing face: exact
  distance below a flat face, and a smooth, exactly differentiable depth everywhere.

The sampled body is the one whose facing face is the smaller (on a tie the one with the
larger id, whatever the pair's listing; the particle for a wall): the patch cannot outgrow
the sampled face. A particle's face faces a drum where
the drum's normal at the particle's centre is within FACE_ANGLE of the face's (at the
deepest point it is not: a face in a drum touches near its two rims).

A contact decides its model when it starts and holds it (the two models' energies differ by
factors of 0.5-5 at the same poses, so a switch within a contact would create or destroy energy):
a patch stays one while its faces are within FACE_ANGLE_HELD, with no force while no sample
is inside (an empty patch: a tilted face's first and last micrometres, on its rounded rim
between two rows of samples); a point contact becomes a patch within FACE_ANGLE_JOIN, its
energy then scaled to the point model's there (contact.loops); other switches are counted
(stats["model_switches"]).

The result is a wrench, passed to the contact law as an equivalent point contact: the
elastic force F (its magnitude and direction the patch's normal force and normal) at the
patch's centre c (the centroid of d), the moment of the pressure about c, and the
equivalent overlap delta_eq = 1.5 (I2.5 / I2)^2 and radius a_eq = 3 |F| / (4 E* delta_eq),
so that Hertz's law with R = a_eq^2 / delta_eq returns |F|, and its damping and Mindlin's
tangential stiffness 8 G* a_eq see the patch's size (a flat punch: a_eq = a). Two more
terms make a block settle: the patch's rocking (tilting about c, where the rate of
approach is zero) and its twisting are damped at the normal restitution's damping ratio,
the rocking at the rate the patch is measured to rock (patch_damping, rocking_rate: a
tower's slow sway as a single block's fast rocking; the twist also has a spring, both
capped at torsional friction), and the tangential spring is incremental (its force kept
when a_eq changes, so that a breathing patch does not pump energy through a loaded
spring: contact.loops).

Every other contact (curved surfaces, edges, corners, spheres and ellipsoids) is the point
model's, so the curved limits are Hertz's unchanged.
"""

from __future__ import annotations

import math

from numba import njit

from ..rotation import rotate_inverse_scalar, rotate_scalar
from ..shape import _pow_or_identity, _root
from .laws.records import ROCKING_ACCELERATION, ROCKING_LAST, ROCKING_RATE
from .narrow import _power

#: the model's names (Simulation(contact_model=...), case files)
CONTACT_MODELS = ("point", "patch")
#: what pair_patch and wall_patch find: no patch (the point model's contact), an empty patch
#: (faces in contact, no sample of the grid inside: no force), a patch
NO_PATCH = 0
EMPTY_PATCH = 1
PATCH = 2
#: the walls a face meets as a patch (patch_wrench's ko for the other body; wall_patch's
#: surface): a plane and a cylinder with the particle inside (a drum), whose depths below
#: them are exact; a mesh wall's contacts are the point model's (NO_SURFACE)
NO_SURFACE = 0
PLANE_WALL = -1
CYLINDER_WALL = -2
#: U = K E* I2.5^2 / I2^(3/2) is the flat punch's energy E* a delta^2 for K = 1/sqrt(pi), and
#: then 1.111 (n = 4), 1.087 (8), 1.054 (20) times Sneddon's for a power-law face z = A r^n
#: (1.125 Hertz's, n = 2). K_PATCH centres the faces' range, 1/1.0544 of that: 1.054 (n = 4),
#: 1.031 (8), 1.000 (20), 0.948 (flat punch), 1.067 (Hertz) (docs/algorithms.md derives them)
K_PATCH = 1.0 / (1.0544 * math.sqrt(math.pi))
#: a body's face is in contact when the contact normal, in body coordinates, lies within this
#: angle (rad) of a body axis: a block tilted by more rests on an edge, whose rounded
#: surface the point model's curvature describes and the face grid would not resolve. It
#: decides a new contact's model; the model is then held for the contact's life (a switch
#: between the two, whose energies differ by factors of 0.5-5 at the same poses, would create
#: or destroy energy: docs/algorithms.md, "Held model") while the faces stay within
#: FACE_ANGLE_HELD, and a point contact becomes a patch only within FACE_ANGLE_JOIN
FACE_ANGLE = math.radians(3.0)
FACE_COSINE = math.cos(FACE_ANGLE)
#: a patch stays a patch while the faces are within this angle (rad): twice FACE_ANGLE, so
#: that a collision that started as a patch (its relative tilt changed by up to 2.2 degrees
#: in the random near-face trials of docs/validation.md) ends as one
FACE_ANGLE_HELD = 2.0 * FACE_ANGLE
#: a point contact becomes a patch (a block rolled onto its face) within this angle (rad):
#: FACE_ANGLE, as a new contact (the join is energy-continuous, contact.loops._patch_scale; a
#: join at a third of it, tried, left settled beds' contacts that had formed tilted as point
#: contacts rocking on faces 1-3 degrees apart: 8 x the fastest particle of the bed)
FACE_ANGLE_JOIN = FACE_ANGLE
#: the cosine of the widest of the three: a wall's detection, which decides whether a face
#: lies on a flat surface before the contact's held model is known (a mesh's flat faces:
#: walls.triangle.flat_under_face), looks for faces within it, and wall_patch then applies
#: the contact's own angle (model_cosine)
FACE_COSINE_WIDEST = math.cos(max(FACE_ANGLE, FACE_ANGLE_HELD, FACE_ANGLE_JOIN))
#: the model a contact holds (a contact-state column, STATE_MODEL): none yet (a new contact),
#: the point model, the patch
MODEL_NONE = 0.0
MODEL_POINT = 1.0
MODEL_PATCH = 2.0
#: a patch with no sample of the grid inside (a tilted face's first or last micrometres, on
#: its rounded rim between two rows of samples) has no force; it gives way to the point
#: model if the overlap grows past this fraction of the sampled face's semi-axis along its
#: normal: above the grid's deepest force-free overlap, measured within FACE_ANGLE_HELD for
#: e = 6-20 (8e-3 for e = 20 at 5-6 degrees; 5e-3 for e = 8)
EMPTY_PATCH_OVERLAP = 1e-2
#: the least blockiness (e1 and e2) of a body with faces: below it a face is curved enough
#: that the point model's Hertz contact is the right one
PATCH_MIN_BLOCKINESS = 6.0
#: the face grid: PATCH_GRID x PATCH_GRID cells over the face's bounding rectangle (a cube of
#: side 10 mm: 0.83 mm cells; an e = 8 cube's face has all 144 samples, a round one 112). The
#: cost per face contact goes as its square (docs/performance.md); 24 was within 0.5% of the
#: converged force down to contact radii of 0.23 a, and 12 keeps the tablets of
#: tests/test_patch.py within 4% of 24's (docs/algorithms.md, "Resolution"). Even: patch_wrench
#: takes the surface points of one quadrant and mirrors them
PATCH_GRID = 12
#: the equivalent overlap is this x (I2.5 / I2)^2: for a flat punch ((I2.5 / I2)^2 = delta) the
#: equivalent radius 3 F / (4 E* delta_eq) is then the punch's own radius a (F = 2 E* a delta)
DELTA_EQ_FACTOR = 1.5


@njit(cache=True, error_model="numpy", inline="always")
def model_cosine(held):
    """The cosine of the angle within which a contact holding model ``held`` (MODEL_*) is a
    patch: FACE_ANGLE for a new contact, FACE_ANGLE_HELD for a patch, FACE_ANGLE_JOIN for
    a point contact."""
    if held == MODEL_PATCH:
        return math.cos(FACE_ANGLE_HELD)
    if held == MODEL_POINT:
        return math.cos(FACE_ANGLE_JOIN)
    return FACE_COSINE


@njit(cache=True, error_model="numpy", inline="always")
def facing_axis_within(q, s, nx, ny, nz, cosine):
    """The body axis k (0, 1, 2) and side sign (+-1) of the face of body (orientation q,
    shape s) whose outward normal is the world unit n, within the angle of that cosine of
    the axis (model_cosine: FACE_ANGLE for a new contact), or (-1, 0.0) where the body has
    no face there (not blocky enough, or n off every axis by more)."""
    bx, by, bz = rotate_inverse_scalar(q[0], q[1], q[2], q[3], nx, ny, nz)
    k, c = 0, bx
    if abs(by) > abs(c):
        k, c = 1, by
    if abs(bz) > abs(c):
        k, c = 2, bz
    if abs(c) < cosine:
        return -1, 0.0
    # the z face's profile goes as r^e1 (r the e2-norm of (x/a, y/b)), the x and y faces' as
    # e1 along z and e2 across: a tablet (e1 >= 6, e2 = 2) has faces at its ends only
    if s[3] < PATCH_MIN_BLOCKINESS or (k != 2 and s[4] < PATCH_MIN_BLOCKINESS):
        return -1, 0.0
    return k, (1.0 if c > 0.0 else -1.0)


@njit(cache=True, error_model="numpy", inline="always")
def face_area(s, k):
    """The face grid's rectangle area (m^2) of face axis k of shape s (its comparison
    between the two bodies picks the sampled one)."""
    if k == 0:
        return s[1] * s[2]
    if k == 1:
        return s[0] * s[2]
    return s[0] * s[1]


@njit(cache=True, error_model="numpy", inline="always")
def face_point(s, k, side, u, v):
    """The body-frame surface point over (u, v) in [-1, 1]^2 of face k (side +-1) of shape
    s = (a, b, c, e1, e2), and whether there is one (u, v inside the face's outline). The
    face's tangential axes: (y, z) for x, (x, z) for y, (x, y) for z, scaled by the
    semi-axes; the surface is eq. 1 solved for the normal coordinate."""
    a, b, c, e1, e2 = s
    if k == 2:
        w = _pow_or_identity(_power(abs(u), e2) + _power(abs(v), e2), e1 / e2)
        if w >= 1.0:
            return False, 0.0, 0.0, 0.0
        return True, a * u, b * v, side * c * _root(1.0 - w, e1)
    r = 1.0 - _power(abs(v), e1)
    if r <= 0.0:
        return False, 0.0, 0.0, 0.0
    t = _pow_or_identity(r, e2 / e1) - _power(abs(u), e2)
    if t <= 0.0:
        return False, 0.0, 0.0, 0.0
    h = _root(t, e2)
    if k == 0:
        return True, side * a * h, b * u, c * v
    return True, a * u, side * b * h, c * v


@njit(cache=True, error_model="numpy", inline="always")
def face_outline(s, k, side, u, v):
    """The body-frame point (m) over (u, v) in [-1, 1]^2 of the rectangle bounding face k
    (side +-1) of shape s, in the plane of the face's tip (its normal coordinate: side times
    the semi-axis): the face's footprint, which holds every sample of face_point."""
    if k == 2:
        return s[0] * u, s[1] * v, side * s[2]
    if k == 0:
        return side * s[0], s[1] * u, s[2] * v
    return s[0] * u, side * s[1], s[2] * v


@njit(cache=True, error_model="numpy", inline="always")
def degree_one_gauge(s, x, y, z):
    """G = F^(1/e1) (F: eq. 1's inside-outside function) at the body point (x, y, z) (m) and
    its body-frame gradient (1/m); G < 1 inside, homogeneous of degree 1 (G = z / c on the
    z axis). Returns (G, gx, gy, gz), or G >= 1 with a zero gradient outside."""
    a, b, c, e1, e2 = s
    ux, uy, uz = abs(x) / a, abs(y) / b, abs(z) / c
    px = _power(ux, e2)
    py = _power(uy, e2)
    w = px + py
    pz = _power(uz, e1)
    wp = _pow_or_identity(w, e1 / e2) if w > 0.0 else 0.0
    f = wp + pz
    if f >= 1.0:
        return 2.0, 0.0, 0.0, 0.0
    if f <= 0.0:  # the centre: G = 0, no gradient (never reached by a face's sample)
        return 0.0, 0.0, 0.0, 0.0
    g = _root(f, e1)
    scale = g / f  # dG/dF = G / (e1 F); times dF/dx = e1 (...): the e1 cancels
    wq = wp / w if w > 0.0 else 0.0  # w^(e1/e2 - 1)
    gx = scale * wq * (px / ux if ux > 0.0 else 0.0) / a
    gy = scale * wq * (py / uy if uy > 0.0 else 0.0) / b
    gz = scale * (pz / uz if uz > 0.0 else 0.0) / c
    return g, math.copysign(gx, x), math.copysign(gy, y), math.copysign(gz, z)


@njit(cache=True, error_model="numpy", inline="always")
def _semi_axis(s, k):
    return s[0] if k == 0 else (s[1] if k == 1 else s[2])


@njit(cache=True, error_model="numpy")
def patch_wrench(xs, qs, ss, ks, side_s, xo, qo, so, ko, wall_point, wall_normal, wall_curvature, rx, ry, rz,
                 e_star):  # fmt: skip
    """The patch's elastic wrench on the *other* body O of the sampled body S's face (ks,
    side_s) against O: a superquadric (centre xo, orientation qo, shape so, facing axis ko);
    with ko = PLANE_WALL, the plane through wall_point with unit normal wall_normal
    (pointing to S's side); with ko = CYLINDER_WALL, the cylinder about the axis through
    wall_point along the unit wall_normal, of curvature wall_curvature (1/m: -1/R with S
    inside it, +1/R outside). (rx, ry, rz): a reference point near the contact (m;
    round-off). E* (Pa).

    Returns (samples in contact, F on O (N, 3), centre c (m, 3: the centroid of d), moment
    about c on O (N m, 3), delta_eq (m), the elastic energy U (J)); no sample in contact:
    (0, zeros, r, zeros, 0, 0).

    The sums run in O's frame (the world's for a wall), the samples taken there from S's
    body frame by one affine map, and are turned back once: per sample, one 3 x 3 product,
    O's gauge (or the wall's distance: exact for a plane and a cylinder) and the sums."""
    a_s = ss[0] if ks != 0 else ss[1]  # the face's tangential semi-axes, as face_point maps (u, v)
    b_s = ss[2] if ks != 2 else ss[1]
    cell = (2.0 * a_s / PATCH_GRID) * (2.0 * b_s / PATCH_GRID)
    wall = ko < 0
    # the frame of the sums: O's body frame, or the world's; p = M b + t is a sample's place
    # (from the reference) in it, b the sample in S's body frame (M's columns: S's axes)
    s0 = rotate_scalar(qs[0], qs[1], qs[2], qs[3], 1.0, 0.0, 0.0)
    s1 = rotate_scalar(qs[0], qs[1], qs[2], qs[3], 0.0, 1.0, 0.0)
    s2 = rotate_scalar(qs[0], qs[1], qs[2], qs[3], 0.0, 0.0, 1.0)
    if wall:
        c0, c1, c2 = s0, s1, s2
        tx, ty, tz = xs[0] - rx, xs[1] - ry, xs[2] - rz
        # a cylinder: a sample's place from its axis point is p + o
        ox0, oy0, oz0 = rx - wall_point[0], ry - wall_point[1], rz - wall_point[2]
        nx, ny, nz = wall_normal[0], wall_normal[1], wall_normal[2]
        d0 = (wall_point[0] - rx) * nx + (wall_point[1] - ry) * ny + (wall_point[2] - rz) * nz
        length = 1.0 / wall_curvature if ko == CYLINDER_WALL else 1.0  # -R inside, +R outside
    else:
        c0 = rotate_inverse_scalar(qo[0], qo[1], qo[2], qo[3], s0[0], s0[1], s0[2])
        c1 = rotate_inverse_scalar(qo[0], qo[1], qo[2], qo[3], s1[0], s1[1], s1[2])
        c2 = rotate_inverse_scalar(qo[0], qo[1], qo[2], qo[3], s2[0], s2[1], s2[2])
        tx, ty, tz = rotate_inverse_scalar(qo[0], qo[1], qo[2], qo[3], xs[0] - rx, xs[1] - ry, xs[2] - rz)
        ox0, oy0, oz0 = rotate_inverse_scalar(qo[0], qo[1], qo[2], qo[3], rx - xo[0], ry - xo[1], rz - xo[2])
        nx = ny = nz = d0 = 0.0  # (unused for a superquadric)
        length = _semi_axis(so, ko)
    i2 = i25 = 0.0
    a1x = a1y = a1z = ahx = ahy = ahz = 0.0  # sum w d g, sum w d^1.5 g
    b1x = b1y = b1z = bhx = bhy = bhz = 0.0  # sum w d (p x g), sum w d^1.5 (p x g)
    i1 = cx = cy = cz = 0.0  # sum w d, sum w d p
    count = 0
    # the grid is symmetric about the face's tangential axes, and so is the face: each
    # surface point of the quadrant u, v > 0 serves its four mirror images, p = +-A +-B + W
    # (A, B: its tangential coordinates times M's columns, W its normal one's plus t)
    if ks == 2:  # (face_point's tangential axes: (x, y), (y, z) or (x, z))
        col_a, col_b, col_n = c0, c1, c2
    elif ks == 0:
        col_a, col_b, col_n = c1, c2, c0
    else:
        col_a, col_b, col_n = c0, c2, c1
    for iu in range(PATCH_GRID // 2):
        u = (2.0 * iu + 1.0) / PATCH_GRID
        for iv in range(PATCH_GRID // 2):
            v = (2.0 * iv + 1.0) / PATCH_GRID
            ok, qx, qy, qz = face_point(ss, ks, side_s, u, v)
            if not ok:
                continue
            qa, qb, qn = (qx, qy, qz) if ks == 2 else ((qy, qz, qx) if ks == 0 else (qx, qz, qy))
            ax, ay, az = col_a[0] * qa, col_a[1] * qa, col_a[2] * qa
            bx, by, bz = col_b[0] * qb, col_b[1] * qb, col_b[2] * qb
            wx, wy, wz = col_n[0] * qn + tx, col_n[1] * qn + ty, col_n[2] * qn + tz
            for mirror in range(4):
                su = 1.0 if mirror & 1 == 0 else -1.0
                sv = 1.0 if mirror & 2 == 0 else -1.0
                px = su * ax + sv * bx + wx
                py = su * ay + sv * by + wy
                pz = su * az + sv * bz + wz
                if ko == PLANE_WALL:
                    d = d0 - (px * nx + py * ny + pz * nz)
                    gx, gy, gz = -nx, -ny, -nz  # the force on S is along +n, on O (the wall) along -n
                elif wall:  # the cylinder: d = rho - R inside, R - rho outside (rho: the distance from the axis)
                    ox, oy, oz = px + ox0, py + oy0, pz + oz0
                    along = ox * nx + oy * ny + oz * nz
                    ox, oy, oz = ox - along * nx, oy - along * ny, oz - along * nz
                    rho = math.sqrt(ox * ox + oy * oy + oz * oz)
                    if not rho > 0.0:
                        continue
                    d = abs(length) - rho if length > 0.0 else rho + length
                    sign = -1.0 / rho if length > 0.0 else 1.0 / rho  # grad d: -radial outside, +radial inside
                    gx, gy, gz = sign * ox, sign * oy, sign * oz
                else:
                    ox, oy, oz = px + ox0, py + oy0, pz + oz0
                    if abs(ox) >= so[0] or abs(oy) >= so[1] or abs(oz) >= so[2]:
                        continue  # outside O's bounding box: G >= max(|x|/a, |y|/b, |z|/c) >= 1, d <= 0
                    g, hx, hy, hz = degree_one_gauge(so, ox, oy, oz)
                    d = length * (1.0 - g)
                    # -grad_s d = L grad G pushes S out of O; on O the opposite
                    gx, gy, gz = -length * hx, -length * hy, -length * hz
                if not d > 0.0:
                    continue
                count += 1
                wd = cell * d
                wh = wd * math.sqrt(d)
                i2 += wd * d
                i25 += wh * d
                mx, my, mz = py * gz - pz * gy, pz * gx - px * gz, px * gy - py * gx
                a1x += wd * gx
                a1y += wd * gy
                a1z += wd * gz
                ahx += wh * gx
                ahy += wh * gy
                ahz += wh * gz
                b1x += wd * mx
                b1y += wd * my
                b1z += wd * mz
                bhx += wh * mx
                bhy += wh * my
                bhz += wh * mz
                i1 += wd
                cx += wd * px
                cy += wd * py
                cz += wd * pz
    if count == 0:
        return 0, 0.0, 0.0, 0.0, rx, ry, rz, 0.0, 0.0, 0.0, 0.0, 0.0
    # U = K E* I2.5^2 / I2^(3/2): p_s = dU/dd_s = w_s (alpha d_s^1.5 + beta d_s)
    ratio = i25 / i2
    scale = K_PATCH * e_star * ratio / math.sqrt(i2)  # K E* I2.5 / I2^(3/2)
    alpha = 5.0 * scale
    beta = -3.0 * scale * ratio
    fx, fy, fz = alpha * ahx + beta * a1x, alpha * ahy + beta * a1y, alpha * ahz + beta * a1z
    cx, cy, cz = cx / i1, cy / i1, cz / i1
    # the moment about the reference, then about c: M_c = M_r - (c - r) x F
    mx = alpha * bhx + beta * b1x - (cy * fz - cz * fy)
    my = alpha * bhy + beta * b1y - (cz * fx - cx * fz)
    mz = alpha * bhz + beta * b1z - (cx * fy - cy * fx)
    if not wall:  # back from O's frame to the world's
        fx, fy, fz = rotate_scalar(qo[0], qo[1], qo[2], qo[3], fx, fy, fz)
        cx, cy, cz = rotate_scalar(qo[0], qo[1], qo[2], qo[3], cx, cy, cz)
        mx, my, mz = rotate_scalar(qo[0], qo[1], qo[2], qo[3], mx, my, mz)
    energy = scale * i25  # U = K E* I2.5^2 / I2^(3/2)
    return count, fx, fy, fz, cx + rx, cy + ry, cz + rz, mx, my, mz, DELTA_EQ_FACTOR * ratio * ratio, energy


@njit(cache=True, error_model="numpy", inline="always")
def equivalent_contact(fx, fy, fz, delta_eq, e_star):
    """The point contact Hertz's law sees for a patch's elastic force F (N, on O): (unit
    normal, |F| (N), delta_eq (m), R_eq (m)) with 4/3 E* sqrt(R_eq delta_eq) delta_eq = |F|
    and sqrt(R_eq delta_eq) = a_eq = 3 |F| / (4 E* delta_eq)."""
    f = math.sqrt(fx * fx + fy * fy + fz * fz)
    a_eq = 0.75 * f / (e_star * delta_eq)
    return fx / f, fy / f, fz / f, f, a_eq * a_eq / delta_eq


@njit(cache=True, error_model="numpy", inline="always")
def patch_inertia(q, inertia, mass, nx, ny, nz, rx, ry, rz):
    """A body's moments of inertia (kg m^2) about its patch's centre, r (m) from its centre:
    for tilting (about an axis in the patch's plane, of unit normal n, averaged over the
    plane's directions) and for twisting (about n); q its orientation, inertia its
    principal moments (body frame)."""
    bx, by, bz = rotate_inverse_scalar(q[0], q[1], q[2], q[3], nx, ny, nz)
    about_normal = inertia[0] * bx * bx + inertia[1] * by * by + inertia[2] * bz * bz
    rn = rx * nx + ry * ny + rz * nz
    r2 = rx * rx + ry * ry + rz * rz
    tilt = 0.5 * (inertia[0] + inertia[1] + inertia[2] - about_normal) + mass * (r2 - 0.5 * (r2 - rn * rn))
    return tilt, about_normal + mass * (r2 - rn * rn)


#: the patch's torsional stiffness, in G* a^3: a flat punch's is 16/3 G a^3 (Johnson 1985, 7.4),
#: and the shear modulus G of a pair (1/G = 1/G_1 + 1/G_2) is about 1.7 G* (Mindlin's G*:
#: 1/G* = (2 - nu_1)/G_1 + (2 - nu_2)/G_2; 2 (2 - nu) = 3.4 for two bodies of nu = 0.3)
TWIST_STIFFNESS = 16.0 / 3.0 * 1.7
#: the torsional friction's limit, in mu F a: uniform pressure over a disc of radius a
TWIST_FRICTION = 2.0 / 3.0


#: the rocking rate a patch's record tracks (rocking_rate) lies between this fraction of the
#: pair's own rocking rate omega_p = sqrt(k_tilt / I) and omega_p: a tower of ten e = 8
#: cubes sways at omega_p / 80 (docs/validation.md), and a mode slower than omega_p / 100
#: would take seconds per period
ROCKING_RATE_FLOOR = 1e-2
#: the most of the pair's relative rocking rate one step's rocking damping may take away
#: (gamma_r dt / I): a body pressed by six faces, each damping at this limit, stays inside
#: the explicit step's stability limit (2)
ROCKING_STEP_DECAY = 0.25


@njit(cache=True, error_model="numpy", inline="always")
def rocking_rate(record, tx, ty, tz, own, dt):
    """The angular frequency (rad/s) at which a patch rocks: sqrt(<|dw/dt|^2> / <|w|^2>)
    over its last period (exact for a rocking of constant size about a turning axis, and
    on average for w = W sin(Omega t) about a fixed one), w = (tx, ty, tz) being omega_i -
    omega_j in the patch's plane (rad/s), held within [ROCKING_RATE_FLOOR, 1] x the pair's
    own rocking rate own (rad/s). The record (contact.laws.records' ROCKING_* columns) is
    advanced by dt (s; not at all for dt = 0, forces evaluated again at the same instant);
    a new record (zeros: a fresh patch) starts at own."""
    acceleration2, rate2 = record[ROCKING_ACCELERATION], record[ROCKING_RATE]
    frequency = own
    if rate2 > 0.0:
        frequency = min(max(math.sqrt(acceleration2 / rate2), ROCKING_RATE_FLOOR * own), own)
    if not dt > 0.0:
        return frequency
    w2 = tx * tx + ty * ty + tz * tz
    if rate2 > 0.0:
        ax = (tx - record[ROCKING_LAST]) / dt
        ay = (ty - record[ROCKING_LAST + 1]) / dt
        az = (tz - record[ROCKING_LAST + 2]) / dt
        blend = min(1.0, dt * frequency / (2.0 * math.pi))  # the means' memory: one period
        acceleration2 += blend * (ax * ax + ay * ay + az * az - acceleration2)
        rate2 += blend * (w2 - rate2)
    else:
        rate2, acceleration2 = w2, own * own * w2
    record[ROCKING_LAST], record[ROCKING_LAST + 1], record[ROCKING_LAST + 2] = tx, ty, tz
    record[ROCKING_ACCELERATION], record[ROCKING_RATE] = acceleration2, rate2
    return frequency


@njit(cache=True, error_model="numpy", inline="always")
def patch_damping(gamma_factor, a_eq, e_star, g_star, friction, normal_force, tilt_inertia, twist_inertia,
                  twist_spring, rocking, dt, nx, ny, nz, wx, wy, wz):  # fmt: skip
    """The moment on j (N m) resisting the patch's rocking and twisting, w = omega_i -
    omega_j (rad/s) being its part in the patch's plane (unit normal n) and along n, and the
    twist spring's new moment (N m, about n, on j; twist_spring: its moment before this
    step of dt (s)). rocking: the patch's rocking record (rocking_rate), advanced in place.

    Rocking is damped at the normal law's damping ratio whatever its rate: a dashpot
    gamma_r = gamma_factor k / Omega (Hertz's gamma_factor: 2 sqrt(5/6) |beta|), with the flat
    punch's tilting stiffness k = 4/3 E* a^3 (Johnson 1985, 5.2; its elastic moment is the
    pressure's, from patch_wrench) and Omega the rate at which the patch rocks (rocking_rate),
    gives a rocking at Omega the ratio gamma_factor / 2, a loss per cycle independent of
    Omega (a hysteretic damping). For the pair's own rocking, Omega = sqrt(k / I) (I: the
    pair's tilting inertia about the patch), it is gamma_factor sqrt(k I); a slow collective
    mode (a tower's sway) has the same ratio, where a dashpot fixed at the pair's rate would
    give it Omega / omega_p of it. gamma_r dt / I stays below ROCKING_STEP_DECAY (not applied
    where dt = 0, the forces evaluated again at the same instant, which know no step). Twisting
    has a spring, incremental as the tangential one (its moment grows by k_t (w . n) dt, k_t
    = TWIST_STIFFNESS G* a^3, and is kept when a changes), damped by the pair's rule
    gamma_factor sqrt(k_t I_t), the sum capped at the torsional friction TWIST_FRICTION mu F
    a (a spring past the cap slips: it is held at the cap). Without the damping a block
    rocking about its patch's centre, where the rate of approach is zero, would see almost
    none; without the spring one resting on its face would turn under the smallest twisting
    moment."""
    k_tilt = 4.0 / 3.0 * e_star * a_eq**3
    wn = wx * nx + wy * ny + wz * nz
    tx, ty, tz = wx - wn * nx, wy - wn * ny, wz - wn * nz
    frequency = rocking_rate(rocking, tx, ty, tz, math.sqrt(k_tilt / tilt_inertia), dt)
    gamma_r = gamma_factor * k_tilt / frequency
    if dt > 0.0:
        gamma_r = min(gamma_r, ROCKING_STEP_DECAY * tilt_inertia / dt)
    k_twist = TWIST_STIFFNESS * g_star * a_eq**3
    gamma_t = gamma_factor * math.sqrt(k_twist * twist_inertia)
    limit = TWIST_FRICTION * friction * normal_force * a_eq
    spring = max(min(twist_spring + k_twist * wn * dt, limit), -limit)
    twist = max(min(spring + gamma_t * wn, limit), -limit)
    return gamma_r * tx + twist * nx, gamma_r * ty + twist * ny, gamma_r * tz + twist * nz, spring


@njit(cache=True, error_model="numpy", inline="always")
def _shape(semi_axes, blockiness, i):
    return (semi_axes[i, 0], semi_axes[i, 1], semi_axes[i, 2], blockiness[i, 0], blockiness[i, 1])


@njit(cache=True, error_model="numpy", inline="always")
def _found(n_in, fx, fy, fz, nx, ny, nz, overlap, sampled_semi_axis, held):
    """What a face contact is from its wrench (n_in samples inside, force F on the other
    body, point-model normal n and overlap (m)): PATCH; EMPTY_PATCH where no sample is in
    (a patch without force, unless the contact holds the point model or the overlap has
    grown past EMPTY_PATCH_OVERLAP of the sampled face's semi-axis: then NO_PATCH, the
    point model)."""
    if n_in > 0 and (fx * nx + fy * ny + fz * nz) > 0.0:
        return PATCH
    if held == MODEL_POINT or overlap > EMPTY_PATCH_OVERLAP * sampled_semi_axis:
        return NO_PATCH
    return EMPTY_PATCH


@njit(cache=True, error_model="numpy", inline="always")
def pair_patch(x, q, semi_axes, blockiness, ids, i, j, nx, ny, nz, rx, ry, rz, overlap, e_star, held):
    """The patch of pair (i, j) (rows of the per-row arrays; ids: the rows' particle ids)
    with contact normal n (i -> j), point r (m) and overlap (m) (the point model's), holding
    model ``held`` (MODEL_*): (PATCH,
    force on j (N, 3), centre (m, 3), moment on j about it (N m, 3), delta_eq (m), elastic
    energy (J)) where both
    bodies touch with a face (within the held model's angle, model_cosine), EMPTY_PATCH (no
    force) or NO_PATCH (the point model's contact; see _found)."""
    # (tuples built here, not unpacked from a helper's: the threaded compiler rejects that)
    xi, qi, si = (x[i, 0], x[i, 1], x[i, 2]), (q[i, 0], q[i, 1], q[i, 2], q[i, 3]), _shape(semi_axes, blockiness, i)
    xj, qj, sj = (x[j, 0], x[j, 1], x[j, 2]), (q[j, 0], q[j, 1], q[j, 2], q[j, 3]), _shape(semi_axes, blockiness, j)
    cosine = model_cosine(held)
    ki, side_i = facing_axis_within(qi, si, nx, ny, nz, cosine)
    kj, side_j = facing_axis_within(qj, sj, -nx, -ny, -nz, cosine) if ki >= 0 else (-1, 0.0)
    if kj < 0:
        return NO_PATCH, 0.0, 0.0, 0.0, rx, ry, rz, 0.0, 0.0, 0.0, 0.0, 0.0
    # the smaller face is sampled; on a tie (equal bodies) the one with the larger id, so that the
    # choice does not depend on the listing (i, j), which differs between ranks and rebuilds: the
    # two choices are two quadratures, whose forces differ at the grid's error
    area_i, area_j = face_area(si, ki), face_area(sj, kj)
    sample_i = area_i < area_j or (area_i == area_j and ids[i] > ids[j])
    if sample_i:
        n_in, fx, fy, fz, cx, cy, cz, mx, my, mz, delta_eq, energy = patch_wrench(
            xi, qi, si, ki, side_i, xj, qj, sj, kj, xi, xi, 0.0, rx, ry, rz, e_star)  # fmt: skip
        sampled_semi_axis = _semi_axis(si, ki)
    else:  # the wrench on O = i: on j its opposite
        n_in, fx, fy, fz, cx, cy, cz, mx, my, mz, delta_eq, energy = patch_wrench(
            xj, qj, sj, kj, side_j, xi, qi, si, ki, xi, xi, 0.0, rx, ry, rz, e_star)  # fmt: skip
        fx, fy, fz, mx, my, mz = -fx, -fy, -fz, -mx, -my, -mz
        sampled_semi_axis = _semi_axis(sj, kj)
    found = _found(n_in, fx, fy, fz, nx, ny, nz, overlap, sampled_semi_axis, held)
    if found != PATCH:
        return found, 0.0, 0.0, 0.0, rx, ry, rz, 0.0, 0.0, 0.0, 0.0, 0.0
    return PATCH, fx, fy, fz, cx, cy, cz, mx, my, mz, delta_eq, energy


@njit(cache=True, error_model="numpy", inline="always")
def wall_patch(x, q, semi_axes, blockiness, i, nx, ny, nz, rx, ry, rz, overlap, e_star, held, surface, centre, axis,
               curvature):  # fmt: skip
    """The patch of row i on a wall, from the point model's contact (normal n particle ->
    wall, point r (m) midway between the deepest point and the wall, overlap (m)), holding
    model ``held``: as pair_patch, the force and moment those on the wall. surface:
    PLANE_WALL, or CYLINDER_WALL (the cylinder about the axis through centre (m) along the
    unit axis, of curvature (1/m) -1/R with the particle inside, a drum: a patch; +1/R
    outside, a post: no patch), or NO_SURFACE (no patch)."""
    if not (surface == PLANE_WALL or (surface == CYLINDER_WALL and curvature < 0.0)):
        # (a face on a post, a convex cylinder, is a line contact, narrower than a cell of the
        # face grid: the point model's curvature describes it)
        return NO_PATCH, 0.0, 0.0, 0.0, rx, ry, rz, 0.0, 0.0, 0.0, 0.0, 0.0
    xi, qi, si = (x[i, 0], x[i, 1], x[i, 2]), (q[i, 0], q[i, 1], q[i, 2], q[i, 3]), _shape(semi_axes, blockiness, i)
    fx, fy, fz = nx, ny, nz  # the direction the face must face: the wall's normal
    if surface == CYLINDER_WALL:
        # ... at the particle's centre, not at the deepest point: a face in a drum rests on
        # its two rims, where the normal is off the face's by asin(a / R)
        ox, oy, oz = xi[0] - centre[0], xi[1] - centre[1], xi[2] - centre[2]
        along = ox * axis[0] + oy * axis[1] + oz * axis[2]
        ox, oy, oz = ox - along * axis[0], oy - along * axis[1], oz - along * axis[2]
        rho = math.sqrt(ox * ox + oy * oy + oz * oz)
        if not rho > 0.0:
            return NO_PATCH, 0.0, 0.0, 0.0, rx, ry, rz, 0.0, 0.0, 0.0, 0.0, 0.0
        outward = 1.0 / rho if curvature < 0.0 else -1.0 / rho  # particle -> wall
        fx, fy, fz = outward * ox, outward * oy, outward * oz
    ki, side_i = facing_axis_within(qi, si, fx, fy, fz, model_cosine(held))
    if ki < 0:
        return NO_PATCH, 0.0, 0.0, 0.0, rx, ry, rz, 0.0, 0.0, 0.0, 0.0, 0.0
    if surface == PLANE_WALL:
        # the plane: through r - overlap/2 n (r is midway from the deepest point to it), its
        # normal -n (to the particle's side)
        point = (rx - 0.5 * overlap * nx, ry - 0.5 * overlap * ny, rz - 0.5 * overlap * nz)
        normal = (-nx, -ny, -nz)
    else:
        point, normal = centre, axis
    n_in, fx, fy, fz, cx, cy, cz, mx, my, mz, delta_eq, energy = patch_wrench(
        xi, qi, si, ki, side_i, xi, qi, si, surface, point, normal, curvature, rx, ry, rz, e_star)  # fmt: skip
    found = _found(n_in, fx, fy, fz, nx, ny, nz, overlap, _semi_axis(si, ki), held)
    if found != PATCH:
        return found, 0.0, 0.0, 0.0, rx, ry, rz, 0.0, 0.0, 0.0, 0.0, 0.0
    return PATCH, fx, fy, fz, cx, cy, cz, mx, my, mz, delta_eq, energy


@njit(cache=True, error_model="numpy", inline="always")
def no_pair_patch(x, q, semi_axes, blockiness, ids, i, j, nx, ny, nz, rx, ry, rz, overlap, e_star, held):
    """The point model's stand-in for pair_patch: never a patch (compiled away)."""
    return NO_PATCH, 0.0, 0.0, 0.0, rx, ry, rz, 0.0, 0.0, 0.0, 0.0, 0.0


@njit(cache=True, error_model="numpy", inline="always")
def no_wall_patch(x, q, semi_axes, blockiness, i, nx, ny, nz, rx, ry, rz, overlap, e_star, held, surface, centre,
                  axis, curvature):  # fmt: skip
    """The point model's stand-in for wall_patch."""
    return NO_PATCH, 0.0, 0.0, 0.0, rx, ry, rz, 0.0, 0.0, 0.0, 0.0, 0.0
